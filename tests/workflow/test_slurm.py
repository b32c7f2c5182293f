"""The workflow under a real SLURM cluster (profiles/slurm; tools/slurm_up.sh starts a
one-node one, .ci/run does): a job that fails is reported with its logs, the other jobs go on,
and the same command run again resumes with only the job that failed."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from fixtures.workflow_helpers import REPO, SNAKEMAKE, image_folder


def _cluster_state() -> str:
    if shutil.which("sinfo") is None:
        return "no sinfo on PATH"
    proc = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True, check=False)
    states = proc.stdout.split()
    if proc.returncode != 0 or not any(s in ("idle", "mixed", "allocated") for s in states):
        return f"sinfo answers {proc.returncode}: {(proc.stdout + proc.stderr).strip()!r}"
    return ""


_STATE = _cluster_state()
if _STATE and os.environ.get("DESCLOC_REQUIRE_SLURM"):  # CI, after tools/slurm_up.sh
    raise RuntimeError(f"DESCLOC_REQUIRE_SLURM is set but no SLURM cluster answers: {_STATE}")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        bool(_STATE),
        reason=f"no SLURM cluster answers ({_STATE}); bash tools/slurm_up.sh starts one",
    ),
]


def run(work: Path, config: Path, *targets: str) -> subprocess.CompletedProcess[str]:
    cmd = [str(SNAKEMAKE), "--snakefile", str(REPO / "Snakefile"),
           "--profile", str(REPO / "profiles/slurm"), "--cores", "1",
           "--slurm-init-seconds-before-status-checks", "2",
           "--configfile", str(REPO / "config/datasets.yaml"), str(config),
           "--directory", str(work), "--", *targets]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=600)


def test_failed_slurm_job_names_its_logs_and_a_rerun_resumes(tmp_path):
    good = image_folder(tmp_path / "good", 10)
    bad = tmp_path / "bad"
    bad.mkdir()  # no images: ingestion fails with one line naming the dataset
    entry = {"format": "folder", "split": {"method": "every_nth", "step": 5}}
    config = tmp_path / "mine.yaml"
    config.write_text(yaml.safe_dump({"datasets": {
        "good": {**entry, "source": {"path": str(good)}},
        "bad": {**entry, "source": {"path": str(bad)}}}}))  # fmt: skip
    work = tmp_path / "work"
    targets = ("results/good/dataset/dataset.json", "results/bad/dataset/dataset.json")

    first = run(work, config, *targets)
    out = first.stdout + first.stderr
    assert first.returncode != 0, out
    assert "logs/ingest/bad.log" in out  # the step's log, named in the error
    slurm_logs = re.findall(r"\.snakemake/slurm_logs/rule_ingest/bad/\d+\.log", out)
    assert slurm_logs, out  # and SLURM's
    assert (work / slurm_logs[0]).is_file()
    log = (work / "logs/ingest/bad.log").read_text()
    assert "step ingest failed for dataset bad" in log and "Traceback" not in log
    made = work / targets[0]
    assert made.is_file()  # keep-going: the other dataset's job finished
    stamp = made.stat().st_mtime_ns

    shutil.rmtree(bad)
    image_folder(bad, 10)  # the user fixes the dataset and runs the same command again
    second = run(work, config, *targets)
    out = second.stdout + second.stderr
    assert second.returncode == 0, out
    submitted = re.findall(r"log: \S*/slurm_logs/(rule_\w+/\w+)/\d+\.log", out)
    assert submitted == ["rule_ingest/bad"], out  # only the job that failed
    assert (work / targets[1]).is_file()
    assert made.stat().st_mtime_ns == stamp
