"""Running the Snakemake workflow from tests, on a user configuration merged over the
shipped one, in a scratch working directory."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def snakemake(
    *args: str, configfile: Path | None = None, workdir: Path | None = None, cwd: Path = REPO
) -> subprocess.CompletedProcess[str]:
    """Run the workflow; a user ``configfile`` is merged over the shipped one."""
    cmd = [str(SNAKEMAKE), "--snakefile", str(REPO / "Snakefile"), "--cores", "1", *args]
    if configfile is not None:
        cmd += ["--configfile", str(REPO / "config/datasets.yaml"), str(configfile)]
    if workdir is not None:
        cmd += ["--directory", str(workdir)]
    env = {**os.environ, "PATH": f"{SNAKEMAKE.parent}:{os.environ.get('PATH', '')}"}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, check=False)


def write_user_config(tmp_path: Path, datasets: dict, **top: object) -> Path:
    path = tmp_path / "my.yaml"
    path.write_text(yaml.safe_dump({"datasets": datasets, **top}))
    return path
