"""Logging for workflow steps: a log file per job, and clean errors instead of tracebacks."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator

# Errors that describe bad input or a failed step in words; anything else is a bug and keeps
# its traceback.
EXPECTED_ERRORS: tuple[type[BaseException], ...] = (
    FileNotFoundError,
    ValueError,
    RuntimeError,
    OSError,
)


@contextlib.contextmanager
def step_logging(
    log_path: str | os.PathLike[str] | None, *, step: str, dataset: str
) -> Iterator[logging.Logger]:
    """Log to ``log_path`` and stderr; an expected error ends the job with one clear line."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_path:
        os.makedirs(os.path.dirname(os.path.abspath(log_path)), exist_ok=True)
        handlers.append(logging.FileHandler(log_path, mode="w"))
    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        handlers=handlers,
        force=True,
    )
    logger = logging.getLogger(f"descloc.step.{step}")
    try:
        yield logger
    except EXPECTED_ERRORS as err:
        logger.debug("details", exc_info=True)
        logger.error("step %s failed for dataset %s: %s", step, dataset, err)
        sys.exit(1)
