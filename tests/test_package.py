"""The package's import-time settings."""

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("given", "expected"), [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_import_makes_openmp_threads_sleep_unless_the_user_chose(given, expected):
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    if given is not None:
        env["OMP_WAIT_POLICY"] = given
    # import descloc first, then the OpenMP users, as every step does
    code = "import descloc, faiss, numba, os; print(os.environ['OMP_WAIT_POLICY'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)  # fmt: skip
    assert out.stdout.strip() == expected


# pycolmap right after the package, before numpy, Pillow or OpenCV (the order of e.g.
# ``import descloc.mvs.cuda``), then PNGs encoded and decoded by OpenCV and Pillow, as the
# package writes them (synthetic scene, paper formats, figures)
_PNG_AFTER_PYCOLMAP = """
import descloc
import pycolmap
import io
import numpy as np
from PIL import Image
import cv2
a = np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8)
ok, png = cv2.imencode(".png", a)
assert ok and (cv2.imdecode(png, cv2.IMREAD_COLOR) == a).all()
buf = io.BytesIO()
Image.fromarray(a).save(buf, format="PNG")
assert (np.asarray(Image.open(io.BytesIO(buf.getvalue()))) == a).all()
print("encoded", pycolmap.__name__)
"""


def test_pngs_encode_after_pycolmap_is_imported_first():
    """pycolmap's own zlib, loaded before the system's, made the next PNG encode abort the
    process (free(): invalid pointer in deflateEnd): importing descloc loads the system's
    first, so any order after it is safe."""
    out = subprocess.run([sys.executable, "-c", _PNG_AFTER_PYCOLMAP], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, (out.returncode, out.stderr[-2000:])
    assert out.stdout.strip() == "encoded pycolmap"


def _imported(node: ast.stmt) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        return [node.module]
    return []


def test_every_script_imports_the_package_before_pycolmap():
    """The entry points outside the package (the workflow's step scripts, bench/ and tools/)
    run descloc/__init__.py (or import zlib) before their first ``import pycolmap``: a
    top-level one must come after it, one inside a function after some top-level one
    (``python -m descloc.cli``, ``python -m descloc.cli_localize`` import the package first
    by themselves)."""
    scripts = sorted([*(REPO / "workflow/scripts").glob("*.py"), *(REPO / "bench").glob("*.py"),
                      *(REPO / "tools").glob("*.py")])  # fmt: skip
    assert len(scripts) > 30
    unsafe, checked = [], 0
    for path in scripts:
        tree = ast.parse(path.read_text(), str(path))
        first_safe = first_top = None
        for i, node in enumerate(tree.body):
            for name in _imported(node):
                root = name.split(".")[0]
                if root in ("descloc", "zlib") and first_safe is None:
                    first_safe = i
                if root == "pycolmap" and first_top is None:
                    first_top = i
        nested = any(
            "pycolmap" in [n.split(".")[0] for n in _imported(node)]
            for node in ast.walk(tree)
            if isinstance(node, ast.Import | ast.ImportFrom)
        )
        if not nested:
            continue
        checked += 1
        if first_safe is None or (first_top is not None and first_top < first_safe):
            unsafe.append(path.relative_to(REPO).as_posix())
    assert checked >= 4  # the bench scripts that use pycolmap
    assert unsafe == []
    # the step scripts: the package first, before anything else
    for path in (REPO / "workflow/scripts").glob("*.py"):
        body = [n for n in ast.parse(path.read_text()).body if _imported(n)]
        assert _imported(body[0])[0].startswith("descloc."), path.name
