"""Shared test fixtures: repository paths and the real data beside the project."""

from __future__ import annotations

import functools
import os
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from fixtures.dataset_files import dataset_inputs, normalized_outputs, sparse_outputs
from fixtures.options import split_config, step_options
from fixtures.suite_plan import plan_items

REPO = Path(__file__).resolve().parents[1]


def shared_data_root() -> Path:
    """The real datasets: $DESCLOC_DATA_ROOT, or ../shared/data beside the repository."""
    env = os.environ.get("DESCLOC_DATA_ROOT")
    return Path(env) if env else (REPO.parent / "shared" / "data")


def shared_root() -> Path:
    """The project's shared folder (paper, SPEC.md, data): $DESCLOC_SHARED, or ../shared
    beside the repository."""
    env = os.environ.get("DESCLOC_SHARED")
    return Path(env) if env else (REPO.parent / "shared")


@pytest.fixture(scope="session")
def shared() -> Path:
    return shared_root()


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = shared_data_root()
    if not root.is_dir():
        pytest.skip(f"real data not found at {root}: the real datasets live in ../shared/data")
    return root


class _Handler(SimpleHTTPRequestHandler):
    """Static file handler that is quiet and can simulate truncated responses."""

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        """Silence per-request logging."""

    def do_GET(self) -> None:  # noqa: N802
        """Serve files; '/truncated' promises 1000 bytes but sends 10 and closes;
        '/cut/NAME' sends the first half of file NAME with no Content-Length and closes."""
        if self.path.startswith("/cut/"):
            data = (Path(self.directory) / self.path[len("/cut/") :]).read_bytes()
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.end_headers()
            self.wfile.write(data[: len(data) // 2])
            self.wfile.flush()
            self.close_connection = True
            return
        if self.path == "/truncated":
            self.send_response(200)
            self.send_header("Content-Length", "1000")
            self.end_headers()
            self.wfile.write(b"0123456789")
            self.wfile.flush()
            self.close_connection = True
            return
        super().do_GET()


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[Path, str]]:
    """Serve ``tmp_path/srv`` on an ephemeral 127.0.0.1 port; yield (root, base_url)."""
    root = tmp_path / "srv"
    root.mkdir()
    handler = functools.partial(_Handler, directory=str(root))
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.daemon_threads = True
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05})
    thread.daemon = True
    thread.start()
    try:
        yield root, f"http://127.0.0.1:{httpd.server_address[1]}"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


OFFICIAL_SPLIT = split_config("official")


def _reduced_scene(root: Path, **changed: float) -> Path:
    """The reduced synthetic scene (24 train + 4 query images, a 200,000-point scan), with the
    SceneOptions ``changed``, rendered into ``root/scene`` and ingested into ``root/dataset``,
    which is returned."""
    from descloc.steps import ingest
    from descloc.synthetic.scene import SceneOptions, generate_scene

    options = SceneOptions(**{"n_train": 24, "n_query": 4, "scanner_points": 200_000, **changed})
    scene = generate_scene(root / "scene", options, threads=2)
    ingest_options = {"format": "synthetic", "split": OFFICIAL_SPLIT, "link_images": False}
    return ingest.main(
        {"dataset": "small", "seed": 0, "scanner": None, **ingest_options},
        source=scene,
        root=scene,
        **normalized_outputs(root / "dataset"),
    ).parent


@pytest.fixture(scope="session")
def small_synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A reduced synthetic scene (24 train + 4 query images at 640x480), ingested; its scene
    folder is the sibling ``scene``. The accuracy checks of the chain run on it."""
    return _reduced_scene(tmp_path_factory.mktemp("small_synthetic"))


@pytest.fixture(scope="session")
def small_synthetic_320(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same reduced scene at 320x240 (and a 20,000-point scan), ingested: for the sparse
    stage's own behaviour, where it registers every image as at 640x480, in a third of the
    time (docs/development.md, the suite's timings)."""
    size = {"width": 320, "height": 240, "focal": 262.5, "scanner_points": 20_000}
    return _reduced_scene(tmp_path_factory.mktemp("small_synthetic_320"), **size)


@pytest.fixture(scope="session")
def small_sparse(small_synthetic: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sparse stage run once on the reduced synthetic scene (4096 SIFT features per image);
    returns its output folder (model/, database.db, alignment.json)."""
    from descloc.steps import sparse

    out = tmp_path_factory.mktemp("small_sparse") / "sparse"
    sparse.main(
        step_options("small", sparse={"max_num_features": 4096}),
        **dataset_inputs(small_synthetic),
        **sparse_outputs(out),
        threads=2,
    )
    return out


# the dense runs that several test modules read (fixtures/mvs_scene.py builds them)


@pytest.fixture(scope="session")
def street_mvs(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The dense stage itself (COLMAP's undistortion, the CPU stereo, COLMAP's fusion) on the
    street corner at 480x360 with its exact sparse model: the stereo's and the fusion's tests
    read the same run."""
    from fixtures.mvs_scene import street_dense

    return street_dense(tmp_path_factory.mktemp("mvs"))


@pytest.fixture(scope="session")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The tiny scene (8 views at 160x120) with its exact sparse model, for the dense stage's
    and the map stage's tests."""
    from fixtures.mvs_scene import tiny_scene

    return tiny_scene(tmp_path_factory.mktemp("tiny_dense"))


@pytest.fixture(scope="session")
def paper_run(tiny: dict, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One paper-mode dense run of :func:`tiny` (its folder and report)."""
    from fixtures.mvs_scene import tiny_paper_run

    return tiny_paper_run(tiny, tmp_path_factory.mktemp("paper_run"))


@pytest.fixture(scope="session")
def scan_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The synthetic scene at its default resolution and 1,000,000-point scan, with 6 train and
    3 query images: what the refinement's tests render and match against (the train photos'
    SIFT are the SfM points of :func:`scan_index`; 2 overlapped some queries too little)."""
    from descloc.synthetic.scene import SceneOptions, generate_scene

    root = tmp_path_factory.mktemp("scan_scene") / "scene"
    return generate_scene(root, SceneOptions(n_train=6, n_query=3), threads=2)


@pytest.fixture(scope="session")
def scan_index(scan_scene: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A baseline index of the scan scene's train photos, their SIFT lifted by the scan's
    rendered depth (fixtures/scan_index.py): the SfM points the refinement fits to."""
    from fixtures.scan_index import lifted_index

    return lifted_index(scan_scene, tmp_path_factory.mktemp("scan_index") / "index.npz")


@pytest.hookimpl(tryfirst=True)  # before -m selects on the markers
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    plan_items(config, items)  # fixtures/suite_plan.py: the slow marker, xdist's groups


# the slow marker plans the quick loop (-m "not slow") and the order above: a test that takes
# longer than this without it is listed at the end of the run, to be marked
UNMARKED_SLOW_S = 5.0
_seconds: dict[str, float] = {}
_unmarked: set[str] = set()


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when in ("setup", "call"):
        _seconds[report.nodeid] = _seconds.get(report.nodeid, 0.0) + report.duration
        if "slow" not in report.keywords:
            _unmarked.add(report.nodeid)


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    late = sorted(((s, n) for n, s in _seconds.items() if n in _unmarked and s > UNMARKED_SLOW_S),
                  reverse=True)  # fmt: skip
    if late:
        terminalreporter.write_line(
            f"tests that took over {UNMARKED_SLOW_S:g} s without the slow marker (mark them):"
        )
        for seconds, nodeid in late:
            terminalreporter.write_line(f"  {seconds:6.1f} s  {nodeid}")
