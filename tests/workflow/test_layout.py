"""The layout: every rule's script calls ``descloc.steps.<rule>.main`` and nothing else, with
every named input and output of the rule; each step module has that one public function;
``descloc.paths`` agrees with the rules' literal paths. The rules and scripts are parsed from
the workflow's files, not from a hand-kept list."""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

import descloc
import descloc.steps
from descloc.paths import DatasetPaths, offline_tables, paper_table, paper_tables

REPO = Path(__file__).resolve().parents[2]
RULE_FILES = [REPO / "Snakefile", *sorted((REPO / "workflow" / "rules").glob("*.smk"))]
SECTION = re.compile(r"^    (\w+):\s*(.*)$")
NAMED = re.compile(r"^        (\w+)=")
QUOTED = re.compile(r'"([^"]*\{[^"]*)"')


@dataclass
class Rule:
    name: str
    source: Path
    sections: dict[str, list[str]] = field(default_factory=dict)

    @property
    def script(self) -> Path | None:
        lines = self.sections.get("script", [])
        text = " ".join(lines).strip().strip('"')
        return (self.source.parent / text).resolve() if text else None

    def names(self, section: str) -> list[str]:
        return [m.group(1) for ln in self.sections.get(section, []) if (m := NAMED.match(ln))]

    def unpacks(self, section: str) -> bool:
        return any("unpack(" in ln for ln in self.sections.get(section, []))

    def literals(self, section: str) -> set[str]:
        return {s for ln in self.sections.get(section, []) for s in QUOTED.findall(ln)}


def parse_rules() -> dict[str, Rule]:
    """Every ``rule NAME:`` of the Snakefile and workflow/rules/*.smk, by section."""
    rules: dict[str, Rule] = {}
    for path in RULE_FILES:
        rule, section = None, None
        for line in path.read_text().splitlines():
            if m := re.match(r"^rule (\w+):", line):
                rule = rules.setdefault(m.group(1), Rule(m.group(1), path))
                section = None
            elif line and not line.startswith(" "):
                rule = None
            elif rule is not None and (m := SECTION.match(line)):
                section = m.group(1)
                rule.sections[section] = [m.group(2)] if m.group(2) else []
            elif rule is not None and section is not None and line.strip():
                rule.sections[section].append(line)
    return rules


RULES = parse_rules()
SCRIPTED = sorted(name for name, r in RULES.items() if r.script is not None)


def test_the_parser_finds_the_pipeline() -> None:
    """A guard on the parser itself: the rules the pipeline is known to have, with scripts."""
    assert {"ingest", "sparse", "dense_mvs", "localize_chunk", "evaluate"} <= set(SCRIPTED)
    assert RULES["sparse"].names("output") == ["model", "database", "unregistered", "alignment"]
    assert RULES["dense_map"].unpacks("input")
    assert RULES["paper_table"].names("output") == ["out"]


def test_rules_without_a_script_only_gather_targets() -> None:
    for name, rule in RULES.items():
        if rule.script is None:
            assert "output" not in rule.sections, f"rule {name} writes files without a step"


@pytest.mark.parametrize("name", SCRIPTED)
def test_every_step_writes_its_benchmark_under_its_own_name(name: str) -> None:
    """Snakemake's benchmark file of each job (wall and CPU time, peak memory) is what
    bench/bench_scale.py fits its cost model to: every step has one, in a folder named for
    its rule, so that the folders do not mix two rules' jobs."""
    found = re.findall(r'"([^"]+)"', " ".join(RULES[name].sections.get("benchmark", [])))
    assert len(found) == 1, f"rule {name} has no benchmark file"
    assert found[0].startswith(f"benchmarks/{name}/"), found


def test_every_step_module_is_a_rule_and_every_rule_has_its_step() -> None:
    modules = {m.name for m in pkgutil.iter_modules(descloc.steps.__path__)}
    assert modules == set(SCRIPTED)


def _main_call(tree: ast.Module) -> ast.Call:
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
    mains = [c for c in calls if isinstance(c.func, ast.Name) and c.func.id == "main"]
    assert len(mains) == 1, "the script calls main exactly once"
    others = {
        (c.func.id if isinstance(c.func, ast.Name) else c.func.attr)
        for c in calls
        if c is not mains[0]
    }
    assert others <= {"list", "dict", "items"}, f"calls besides main: {sorted(others)}"
    return mains[0]


def _attr_path(node: ast.AST) -> str:
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        parts.append(node.id)
    return ".".join(reversed(parts))


@pytest.mark.parametrize("name", SCRIPTED)
def test_script_calls_only_its_steps_main_with_every_input_and_output(name: str) -> None:
    """The script imports only its step's main and calls it once, forwarding the rule's named
    inputs and outputs (``**sm.input, **sm.output``); main takes exactly those names (every
    input and output a keyword, no unnamed one), plus the log and what the script adds."""
    rule = RULES[name]
    script = rule.script
    assert script is not None and script.name == f"{name}.py", "script named as its rule"
    tree = ast.parse(script.read_text())
    imports = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
    assert [(n.module, [a.name for a in n.names]) for n in imports] == [
        (f"descloc.steps.{name}", ["main"])
    ]
    call = _main_call(tree)
    assert len(call.args) == 1 and _attr_path(call.args[0]).endswith("params.options")
    spread = [_attr_path(k.value) for k in call.keywords if k.arg is None]
    assert spread == ["sm.input", "sm.output"]
    extra = {k.arg for k in call.keywords if k.arg is not None}
    assert "log" in extra
    for section in ("input", "output"):
        lines = rule.sections.get(section, [])
        top = [ln for ln in lines if re.match(r"^        [^\s)\]}]", ln)]  # not a closing line
        unnamed = [ln for ln in top if not (NAMED.match(ln) or "unpack(" in ln)]
        assert not unnamed, f"{section}: every entry is named (forwarded by name): {unnamed}"
    main = importlib.import_module(f"descloc.steps.{name}").main
    params = inspect.signature(main).parameters
    assert list(params)[0] == "options"
    # a method's own files (descloc.localization.methods), by its registry entry's names
    spread_files = [p for p in params.values() if p.kind is inspect.Parameter.VAR_KEYWORD]
    keywords = {p.name for p in params.values() if p.name != "options" and p not in spread_files}
    assert all(
        p.kind is inspect.Parameter.KEYWORD_ONLY for p in params.values() if p.name in keywords
    )
    named = set(rule.names("input")) | set(rule.names("output"))
    if spread_files:
        assert rule.unpacks("input"), "only an input function's files go to **files"
    if rule.unpacks("input"):  # an input function's names: main takes them as keywords
        assert named | extra <= keywords
    else:
        assert keywords == named | extra, f"main() of step {name} vs rule {name}"


@pytest.mark.parametrize("name", SCRIPTED)
def test_step_module_has_one_public_function(name: str) -> None:
    module = importlib.import_module(f"descloc.steps.{name}")
    own = [
        n
        for n, obj in vars(module).items()
        if (inspect.isfunction(obj) or inspect.isclass(obj))
        and obj.__module__ == module.__name__
        and not n.startswith("_")
    ]
    assert own == ["main"]


def test_no_two_modules_share_a_name() -> None:
    """A name is one module's, but for a stage's one name (rule, step, config section and its
    library, issue 32): a step and the one library module or package of its stage
    (``descloc.steps.features3d`` and ``descloc.features3d``)."""
    names: dict[str, list[str]] = {}
    for m in pkgutil.walk_packages(descloc.__path__, "descloc."):
        names.setdefault(m.name.rsplit(".", 1)[-1], []).append(m.name)
    shared = {}
    for k, v in names.items():
        library = [m for m in v if m != f"descloc.steps.{k}"]
        if k != "__init__" and len(library) > 1:
            shared[k] = v
    assert not shared
    assert names["features3d"] == ["descloc.features3d", "descloc.steps.features3d"]


def test_the_paths_module_is_the_rules_layout() -> None:
    """Every path of descloc.paths, in its wildcard form, is written literally by a rule."""
    written = set()
    for rule in RULES.values():
        written |= rule.literals("output") | rule.literals("params")
    d = DatasetPaths("{dataset}")
    files = {n for n, v in vars(DatasetPaths).items() if type(v).__name__ == "_File"}
    patterns = {n: getattr(d, n) for n in files - {"results", "resources", "dataset_dir"}}
    patterns.update(
        download=d.download("{filename}"),
        features3d=d.features3d("{detector}", "{descriptor}"),
        features3d_report=d.features3d_report("{detector}", "{descriptor}"),
        chunk=d.chunk("{method}", "{chunk}"),
        chunk_inliers=d.chunk_inliers("{method}", "{chunk}"),
        chunk_features=d.chunk_features("{method}", "{chunk}"),
        poses=d.poses("{method}"),
        details=d.details("{method}"),
    )
    # the model in the dataset's frame is one of two of the paths above, by align.method
    assert d.aligned_model("scan") == d.scan_model
    assert d.aligned_model("ground_truth") == d.model
    patterns["aligned_model"] = d.aligned_model("scan")
    methods = {n for n, v in vars(DatasetPaths).items() if callable(v) and n[0] != "_"}
    assert methods <= set(patterns), "a path that takes arguments must be listed above"
    missing = {n: str(p) for n, p in patterns.items() if str(p) not in written}
    assert not missing
    text = re.sub(r"\s+", "", (REPO / "workflow" / "rules" / "evaluate.smk").read_text())
    for stem in ("table{n}", "table8"):  # rules paper_table (tables 1-7) and paper_table8
        assert f'multiext("results/paper/{stem}",".csv",".md",".tex")' in text
    assert [p.name for p in paper_table(3)] == ["table3.csv", "table3.md", "table3.tex"]
    assert len(paper_tables()) == 24 and len(set(paper_tables())) == 24
    assert 'expand("results/paper/offline.{ext}",ext=["csv","md","tex"])' in text
    assert [p.name for p in offline_tables()] == ["offline.csv", "offline.md", "offline.tex"]
