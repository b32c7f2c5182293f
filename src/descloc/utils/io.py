"""Atomic file output: a killed run never leaves a half-written file under its final name."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd

logger = logging.getLogger(__name__)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():  # mkstemp makes 0600 files; give the usual umask-based mode
            os.chmod(tmp_path, 0o666 & ~_umask())
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def read_json(path: str | os.PathLike[str], what: str) -> dict[str, Any]:
    """A JSON object from ``path``; a missing file or bad JSON is an InputError naming it
    (``what`` says what the file is: "dataset description", ...)."""
    from descloc.errors import InputError, MissingInputError

    path = Path(path)
    if not path.is_file():
        raise MissingInputError(f"No {what} at {path}")
    try:
        obj = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(obj, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(obj).__name__}")
    return obj


def write_text(path: str | os.PathLike[str], text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def write_json(path: str | os.PathLike[str], obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def write_npz(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """``np.savez`` of ``arrays`` (uncompressed), atomically."""
    import numpy as np

    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    return Path(path)


def write_csv(
    path: str | os.PathLike[str], frame: pd.DataFrame, *, float_format: str = "%.10g"
) -> Path:
    """``frame`` as a CSV file, atomically; floats to 10 significant digits unless
    ``float_format`` says otherwise (coordinates of the user's frame: 15, which at 10^7 m
    still resolves 1e-8 m)."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format=float_format)
    return Path(path)


def write_model(rec: Any, model_dir: str | os.PathLike[str]) -> Path:
    """A ``pycolmap.Reconstruction`` written as a binary model folder, atomically: into a
    hidden sibling first, which then replaces ``model_dir``."""
    import shutil

    model_dir = Path(model_dir)
    tmp = model_dir.with_name(f".{model_dir.name}.partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    rec.write_binary(str(tmp))
    if model_dir.exists():
        shutil.rmtree(model_dir)
    tmp.rename(model_dir)
    return model_dir


#: The random part of a name made by tempfile.mkstemp / mkdtemp (its 8 characters).
TEMP_PART = r"[a-z0-9_]{8}"


def remove_leftovers(dest: Path, *patterns: str) -> list[Path]:
    """Remove what a killed run writing ``dest`` left beside it: the hidden siblings named
    ``.<dest's name>.`` and then one of the regular expressions ``patterns`` (whole names,
    so another file's leftovers, ``.data.zip.x.zip.<random>.tmp`` beside ``data.zip``, stay).
    A run that was not killed removes its own; only one run writes ``dest`` at a time
    (Snakemake runs each job once and locks the working directory). Returns what it removed."""
    dest = Path(dest)
    if not dest.parent.is_dir():
        return []
    name = re.compile(rf"\.{re.escape(dest.name)}\.(?:{'|'.join(patterns)})")
    removed = []
    for path in sorted(dest.parent.iterdir()):
        if not name.fullmatch(path.name):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
        logger.info("removed %s, left by an earlier run that was killed", path)
        removed.append(path)
    return removed
