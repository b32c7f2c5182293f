"""The readers' line parsing: a text file's non-blank lines with their numbers, and a line's
fields as numbers, with an :class:`~descloc.errors.InputError` naming the file and line
(``float()`` accepts ``nan`` and ``inf``: :func:`descloc.datasets.folder.require_finite`
refuses them)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from descloc.errors import InputError


def content_lines(path: Path) -> Iterator[tuple[int, str]]:
    """The non-blank lines of the text file ``path``, stripped, with their 1-based numbers."""
    with open(path) as f:
        for lineno, line in enumerate(f, start=1):
            if line.strip():
                yield lineno, line.strip()


def parse_floats(
    tokens: Sequence[str], where: object, what: str, line: str | None = None
) -> NDArray[np.float64]:
    """``tokens`` as float64 numbers (not yet checked finite); an :class:`InputError`
    ``"{where}: non-numeric {what} {line!r}"`` (``line``, else the tokens) where one is not a
    number."""
    try:
        return np.array([float(v) for v in tokens], dtype=np.float64)
    except ValueError:
        shown = " ".join(tokens) if line is None else line
        raise InputError(f"{where}: non-numeric {what} {shown!r}") from None


__all__ = ["content_lines", "parse_floats"]
