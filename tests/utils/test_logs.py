"""Step logging: a known input problem is one line on the console, a bug keeps its full
traceback in the job's log, and COLMAP's C++ log goes to the log file, not the console."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np


def _step(tmp_path: Path, body: str) -> tuple[subprocess.CompletedProcess[str], str]:
    """Run ``body`` inside step_logging in a fresh interpreter (as a workflow script runs);
    return the process (its stderr is the console) and the log file's text."""
    log = tmp_path / "logs" / "step.log"
    code = textwrap.dedent(
        f"""
        from descloc.utils.logs import step_logging
        with step_logging({str(log)!r}, step="demo", dataset="ds") as logger:
        """
    ) + textwrap.indent(textwrap.dedent(body), "    ")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    return proc, log.read_text() if log.is_file() else ""


def test_input_error_is_one_line_without_traceback(tmp_path: Path) -> None:
    proc, log = _step(
        tmp_path,
        """
        from descloc.errors import InputError
        logger.info("working")
        raise InputError("/data/x/0003.jpg.camera:8: the camera centre is not finite")
        """,
    )
    assert proc.returncode == 1
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert "step demo failed for dataset ds: /data/x/0003.jpg.camera:8:" in lines[0]
    assert "Traceback" not in proc.stderr + log
    assert "working" in log and "working" not in proc.stderr  # INFO goes to the log only
    assert "0003.jpg.camera:8" in log


def test_a_bug_keeps_its_full_traceback_in_the_log(tmp_path: Path) -> None:
    """A numpy broadcasting error is a bug, not bad input (before: one line, traceback at
    DEBUG, never printed)."""
    proc, log = _step(
        tmp_path,
        """
        import numpy as np
        def combine(a, b):
            return a + b
        combine(np.zeros(3), np.zeros(4))
        """,
    )
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in log
    assert "in combine" in log and "operands could not be broadcast" in log
    assert 'File "<string>", line 7, in combine' in log  # the file and line of the bug
    console = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(console) == 1 and "unexpected error (a bug" in console[0]
    assert str(tmp_path / "logs" / "step.log") in console[0]  # where the traceback is
    assert "ValueError: operands could not be broadcast" in console[0]


def test_colmap_log_goes_to_the_log_file_not_the_console(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    images = tmp_path / "images"
    images.mkdir()
    for i in range(2):
        cv2.imwrite(str(images / f"{i}.png"), rng.integers(0, 255, (64, 80), np.uint8))
    proc, log = _step(
        tmp_path,
        f"""
        import logging
        import pycolmap
        pycolmap.extract_features({str(tmp_path / "db.db")!r}, {str(images)!r})
        logging.getLogger("descloc.demo").warning("a warning the user must see")
        """,
    )
    assert proc.returncode == 0, proc.stderr
    assert "feature_extraction" in log or "Processed file" in log  # COLMAP's glog lines
    assert "feature_extraction" not in proc.stderr and "Processed file" not in proc.stderr
    assert "a warning the user must see" in proc.stderr


def test_the_command_lines_colmap_log_goes_to_its_file(tmp_path: Path) -> None:
    """libraries_to (descloc localize): COLMAP's C++ lines go to the file; Python's warnings
    and prints on standard error stay on the console, during and after."""
    rng = np.random.default_rng(0)
    images = tmp_path / "images"
    images.mkdir()
    cv2.imwrite(str(images / "0.png"), rng.integers(0, 255, (64, 80), np.uint8))
    log = tmp_path / "out" / "localize.log"
    log.parent.mkdir()
    code = textwrap.dedent(
        f"""
        import logging, sys
        import pycolmap
        from descloc.utils.logs import libraries_to
        logging.basicConfig(level=logging.WARNING)
        with libraries_to({str(log)!r}):
            pycolmap.extract_features({str(tmp_path / "db.db")!r}, {str(images)!r})
            logging.getLogger("descloc.demo").warning("a warning during")
            print("a print to stderr", file=sys.stderr)
        logging.getLogger("descloc.demo").warning("a warning after")
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    text = log.read_text()
    assert "feature_extraction" in text or "Processed file" in text  # COLMAP's glog lines
    assert "feature_extraction" not in proc.stderr and "Processed file" not in proc.stderr
    for line in ("a warning during", "a print to stderr", "a warning after"):
        assert line in proc.stderr and line not in text
