"""The suite's plan (tests/fixtures/suite_plan.py, called from tests/conftest.py): a test
that reads an expensive session fixture is slow, and under pytest-xdist the tests that share
one run in one group (on one worker), so that it is built once. The groups must be made in
xdist's workers too: the scheduler groups the workers' collection, and a worker has no
``-n`` (before, no group was made there, so every test was its own group and both workers
built the reduced scene and its SfM)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from fixtures.suite_plan import plan_items


class _Item:
    def __init__(self, module: str, *fixtures: str) -> None:
        self.fixturenames = list(fixtures)
        self.module = SimpleNamespace(__name__=module)
        self.markers: list[pytest.Mark] = []

    def add_marker(self, marker: pytest.MarkDecorator) -> None:
        self.markers.append(marker.mark)

    def get_closest_marker(self, name: str) -> pytest.Mark | None:
        return next((m for m in self.markers if m.name == name), None)

    def group(self) -> str | None:
        mark = self.get_closest_marker("xdist_group")
        return mark.args[0] if mark else None


def _plan(config: SimpleNamespace) -> list[_Item]:
    items = [_Item("test_a", "tmp_path"), _Item("test_b", "tiny", "tmp_path"),
             _Item("test_c", "small_synthetic"), _Item("test_d", "small_sparse")]  # fmt: skip
    plan_items(config, items)
    return items


CONTROLLER = {"option": SimpleNamespace(numprocesses=2)}  # -n 2
WORKER = {"option": SimpleNamespace(numprocesses=None), "workerinput": {"workerid": "gw0"}}


@pytest.mark.parametrize("where", [CONTROLLER, WORKER], ids=["controller", "worker"])
def test_tests_sharing_a_fixture_share_a_group_under_xdist(where: dict) -> None:
    items = _plan(SimpleNamespace(**where))
    # "small" is the longest group (LONGEST), then the others with slow tests, then the rest
    assert [i.group() for i in items] == ["small", "small", "tiny", "test_a"]
    assert [bool(i.get_closest_marker("slow")) for i in items] == [True, True, True, False]


def test_one_process_marks_slow_tests_and_makes_no_groups() -> None:
    items = _plan(SimpleNamespace(option=SimpleNamespace(numprocesses=None)))
    assert [i.group() for i in items] == [None] * 4
    assert [bool(i.get_closest_marker("slow")) for i in items] == [False, True, True, True]


def test_this_test_runs_in_its_modules_group(request: pytest.FixtureRequest) -> None:
    if not hasattr(request.config, "workerinput"):
        pytest.skip("one process (not under pytest-xdist): the suite makes no groups")
    mark = request.node.get_closest_marker("xdist_group")
    assert mark is not None and mark.args[0] == "test_suite_plan", request.node.nodeid
