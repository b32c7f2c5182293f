"""Logging for workflow steps: everything a job prints goes to its log file; the console gets
its warnings and errors.

Inside :func:`step_logging` the process's standard error (file descriptor 2) is the job's log
file, so what C++ libraries print there (COLMAP's glog lines, thousands per SfM run) lands in
the log, not on the console of the run. Python logging writes INFO and above to the log file
and WARNING and above to the console. A known input problem (:class:`descloc.errors.
InputError`) ends the job with one line naming the file, key or image; any other exception is
a bug: its full traceback goes to the log file, and the console gets one line pointing there.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

from descloc.errors import InputError

FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class _NoTraceback(logging.Formatter):
    """The message without its traceback (the console's view of an error)."""

    def format(self, record: logging.LogRecord) -> str:
        record = logging.makeLogRecord(record.__dict__)
        record.exc_info = None
        record.exc_text = None
        record.stack_info = None
        return super().format(record)


@contextlib.contextmanager
def _stderr_to(path: Path) -> Iterator[TextIO]:
    """Point file descriptor 2 at ``path`` (appending); yield a stream to the old stderr."""
    sys.stderr.flush()
    saved = os.dup(2)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    os.dup2(fd, 2)
    os.close(fd)
    console = os.fdopen(os.dup(saved), "w", buffering=1)
    try:
        yield console
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        console.close()


@contextlib.contextmanager
def libraries_to(path: str | os.PathLike[str]) -> Iterator[TextIO]:
    """Outside a workflow job (the command line): what C++ libraries print on standard error
    (COLMAP's glog lines) goes to ``path`` (appended), while Python's own messages (the
    logging handlers on ``sys.stderr``) stay on the console; yields a stream to the console.
    """
    root = logging.getLogger()
    ours = [h for h in root.handlers
            if isinstance(h, logging.StreamHandler) and h.stream is sys.stderr]  # fmt: skip
    saved = sys.stderr
    with _stderr_to(Path(path)) as console:
        for h in ours:
            h.setStream(console)
        sys.stderr = console
        try:
            yield console
        finally:
            sys.stderr = saved
            for h in ours:
                h.setStream(saved)


@contextlib.contextmanager
def step_logging(
    log_path: str | os.PathLike[str] | None, *, step: str, dataset: str
) -> Iterator[logging.Logger]:
    """Run a workflow step with its output in ``log_path`` (see the module docstring); an
    error ends the process with exit status 1."""
    with contextlib.ExitStack() as stack:
        if log_path:
            path = Path(log_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text("")  # a fresh log per run; every writer below appends
            console: TextIO = stack.enter_context(_stderr_to(path))
            to_file = logging.FileHandler(path, mode="a")
            to_file.setLevel(logging.INFO)
            to_file.setFormatter(logging.Formatter(FORMAT))
            to_console = logging.StreamHandler(console)
            to_console.setLevel(logging.WARNING)
            to_console.setFormatter(_NoTraceback(FORMAT))
            handlers: list[logging.Handler] = [to_file, to_console]
            where = f"the full traceback is in {path}"
        else:
            handlers = [logging.StreamHandler(sys.stderr)]
            where = "traceback above"
        logging.basicConfig(level=logging.INFO, handlers=handlers, force=True)
        logger = logging.getLogger(f"descloc.step.{step}")
        try:
            yield logger
        except InputError as err:
            logger.error("step %s failed for dataset %s: %s", step, dataset, err)
            code = 1
        except Exception as err:  # a bug: keep everything that explains it
            logger.error(
                "step %s failed for dataset %s with an unexpected error (a bug; %s): %s: %s",
                step,
                dataset,
                where,
                type(err).__name__,
                err,
                exc_info=True,
            )
            code = 1
        else:
            code = 0
        finally:
            root = logging.getLogger()
            for h in handlers:
                h.flush()
                root.removeHandler(h)
                h.close()
    if code:
        sys.exit(code)


def job_logging(
    log_path: str | os.PathLike[str] | None, *, step: str, dataset: str
) -> contextlib.AbstractContextManager[object]:
    """:func:`step_logging` for a workflow job (``log_path`` is its log file); nothing for a
    direct call (``None``): exceptions then reach the caller unchanged."""
    if log_path is None:
        return contextlib.nullcontext()
    return step_logging(log_path, step=step, dataset=dataset)
