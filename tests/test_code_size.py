"""The package's size limits (docs/development.md, "Size"): no module over 600 lines, and no
function over 80 lines whose docstring does not say why (a paragraph starting ``Long:``)."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "descloc"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80


def _modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def long_functions(source: str) -> list[tuple[str, int, int]]:
    """(name, first line, lines) of each function of ``source`` over MAX_FUNCTION_LINES
    lines whose docstring has no ``Long:`` paragraph."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            lines = node.end_lineno - node.lineno + 1
            doc = ast.get_docstring(node) or ""
            said = any(p.strip().startswith("Long:") for p in doc.split("\n\n"))
            if lines > MAX_FUNCTION_LINES and not said:
                out.append((node.name, node.lineno, lines))
    return out


def test_no_module_is_over_600_lines() -> None:
    sizes = {p.relative_to(PACKAGE).as_posix(): len(p.read_text().splitlines()) for p in _modules()}
    assert len(sizes) > 50, "the package's modules were not found"
    assert {m: n for m, n in sizes.items() if n > MAX_MODULE_LINES} == {}


def test_no_function_is_over_80_lines_without_saying_why() -> None:
    found = {
        f"{p.relative_to(PACKAGE).as_posix()}:{line} {name}": n
        for p in _modules()
        for name, line, n in long_functions(p.read_text())
    }
    assert found == {}, "split them, or say why in a 'Long:' paragraph of the docstring"


def test_the_check_sees_a_long_function_and_a_reason() -> None:
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    silent = f'def f():\n    """Adds."""\n{body}'
    said = f'def g():\n    """Adds.\n\n    Long: one table of constants.\n    """\n{body}'
    assert long_functions(silent) == [("f", 1, MAX_FUNCTION_LINES + 2)]
    assert long_functions(said) == []
    short = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES - 1))
    assert long_functions(f"def h():\n{short}") == []  # 80 lines: within
