"""Shared by the benchmarks: time a call, and print the latest times of a repeat."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from typing import Any


def timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> float:
    """Seconds ``fn(*args, **kwargs)`` took."""
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t0


def print_repeat(rep: int, repeats: int, times: Mapping[str, list[float]], skip: str = "") -> None:
    """One line: repeat ``rep`` of ``repeats`` with the last time of each entry (but those
    starting with ``skip``, where given)."""
    last = ", ".join(
        f"{k} {v[-1]:.1f} s" for k, v in times.items() if not (skip and k.startswith(skip))
    )
    print(f"repeat {rep + 1}/{repeats}: {last}", flush=True)
