"""Every command the README shows, run as written from a checkout as a user has it (dry runs
where they would compute): a command in one of its ``bash`` blocks that no check below
covers fails the test, so a new command comes with its check."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from fixtures.workflow_helpers import REPO, SNAKEMAKE, image_folder

from descloc.pointcloud.formats import PointCloud, write_ply

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering

README = REPO / "README.md"
BLOCK = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)


def readme_blocks(lang: str) -> list[str]:
    return [body for kind, body in BLOCK.findall(README.read_text()) if kind == lang]


def readme_commands() -> list[str]:
    """The command lines of the README's bash blocks, without their trailing comments."""
    out = []
    for body in readme_blocks("bash"):
        for line in body.splitlines():
            line = re.sub(r"\s+#.*$", "", line).strip()
            if line and not line.startswith("#"):
                out.append(line)
    return out


def readme_yaml(key: str) -> dict:
    """The README's yaml block that configures dataset ``key``."""
    found = [yaml.safe_load(b) for b in readme_blocks("yaml")]
    found = [b for b in found if key in b.get("datasets", {})]
    assert len(found) == 1, key
    return found[0]


@pytest.fixture(scope="module")
def checkout(tmp_path_factory) -> Path:
    """A checkout as a user has it (links to this one's tracked folders, this environment's
    .venv, no results/), with the README's my.yaml and site.yaml written beside it, their
    /data folders replaced by real ones (photos, JPEGs; a site folder with a scan), and the
    new photos that the README localizes against a trained map."""
    tmp = tmp_path_factory.mktemp("readme")
    root = tmp / "checkout"
    root.mkdir()
    for name in ("Snakefile", "workflow", "config", "src", "profiles", "tools", "tests",
                 "pyproject.toml", "requirements.lock", "README.md", ".venv"):  # fmt: skip
        (root / name).symlink_to(REPO / name)
    office = image_folder(tmp / "office_photos", 10)
    site = tmp / "site"
    image_folder(site / "photos", 8)
    image_folder(site / "photos" / "queries", 2)
    photos = image_folder(root / "more_photos", 2)  # the new photos of `descloc.cli localize`
    shutil.copy(photos / "img00.jpg", root / "new_photo.jpg")
    rng = np.random.default_rng(0)
    write_ply(site / "scan.ply", PointCloud(rng.uniform(-1, 1, (500, 3))))
    for name, key, path in (("my.yaml", "office", office), ("site.yaml", "site", site)):
        cfg = readme_yaml(key)
        assert cfg["datasets"][key]["source"]["path"].startswith("/data/")
        cfg["datasets"][key]["source"]["path"] = str(path)
        (root / name).write_text(yaml.safe_dump(cfg))
    return root


def run(checkout: Path, argv: list[str], **env: str) -> subprocess.CompletedProcess[str]:
    path = f"{SNAKEMAKE.parent}:{os.environ.get('PATH', '')}"
    return subprocess.run(argv, cwd=checkout, capture_output=True, text=True, check=False,
                          env={**os.environ, "PATH": path, **env})  # fmt: skip


def dry(words: list[str]) -> list[str]:
    """A snakemake command line as a dry run (-n added where it has none)."""
    return words if "-n" in words else [words[0], "-n", *words[1:]]


def planned(proc: subprocess.CompletedProcess[str]) -> set[str]:
    """The datasets whose results a dry run plans."""
    return set(re.findall(r"results/([a-z0-9_]+)/", proc.stdout)) - {"paper"}


def check_snakemake(checkout: Path, words: list[str]) -> None:
    """A snakemake line: ingestion of my.yaml's photos for real (it is quick), the others as
    dry runs, each planning what the README says it does."""
    target = [w for w in words if w.startswith("results/") or w in ("all_tables",)]
    real = target == ["results/office/dataset/dataset.json"]
    proc = run(checkout, [str(SNAKEMAKE), *(words[1:] if real else dry(words)[1:])])
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, (words, out)
    if real:
        assert (checkout / "results/office/dataset/dataset.json").is_file()
    elif words[-1] == "results/paper/table3.csv":
        assert planned(proc) == {"shopfacade"}, planned(proc)
    elif "--configfile" in words and words[-1] == "my.yaml":  # the default target: office's
        assert planned(proc) == {"office"}
        assert "rule evaluate:" not in out and "rule view3d:" in out
        assert "'office' has no ground truth" in out  # said on the console
    elif "site.yaml" in words:  # registered to the scan; sparse never sees the ground truth
        assert planned(proc) == {"site"} and "rule align_scan:" in out
        sparse = proc.stdout.split("rule sparse:")[1].split("\nrule ")[0]
        assert "results/site/dataset/gt_poses.csv" not in sparse
    elif "paper_datasets=[shopfacade,heads]" in words:
        assert planned(proc) == {"shopfacade", "heads"}
    elif "all_tables" in words:
        assert planned(proc) == {"southbuilding", "notredame", "shopfacade", "oldhospital",
                                 "heads", "fire", "pumpkin"}  # fmt: skip
    else:
        raise AssertionError(f"no expectation for the README's command {' '.join(words)!r}")


def check_command(checkout: Path, line: str) -> None:
    words = shlex.split(line)
    env = {}
    while words and re.fullmatch(r"[A-Z_]+=\S*", words[0]):  # VAR=value command ...
        key, value = words.pop(0).split("=", 1)
        env[key] = value
    if words[0] == "snakemake":
        assert not env, line
        check_snakemake(checkout, words)
    elif words[:2] == ["bash", "tools/run.sh"]:
        proc = run(checkout, ["bash", "tools/run.sh", "-n", *words[2:]])
        out = proc.stdout + proc.stderr
        assert proc.returncode == 0, out
        assert "rule synthesize_scene:" in out and "rule view3d:" in out
        assert "synthetic: no results yet" in out  # the summary of the default target
    elif words[:2] == ["bash", "tools/test.sh"]:
        proc = run(checkout, ["bash", "tools/test.sh", "--collect-only", "-q", *words[2:]])
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert int(re.search(r"(\d+) tests? collected", proc.stdout).group(1)) > 500
    elif words[:2] == ["bash", "tools/setup.sh"]:
        assert env == {"DESCLOC_PYCOLMAP": "cuda12"}, line  # the GPU section's
        proc = run(checkout, words, **env, DESCLOC_SETUP_DRY_RUN="1")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "pip install -q pycolmap-cuda12==" in proc.stdout
        assert "pip uninstall -q -y pycolmap\n" in proc.stdout
    elif words[:3] == ["python", "-m", "descloc.cli"]:
        # localizing new photos needs a trained map: without one, one line naming its file
        assert words[3] == "localize", line
        proc = run(checkout, [sys.executable, *words[1:]])
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
        assert "results/site/" in proc.stderr, proc.stderr
    elif words[:2] == ["python", "-c"]:
        proc = run(checkout, [sys.executable, *words[1:]])
        assert proc.returncode == 0 and proc.stdout.strip() in ("True", "False"), proc
    else:
        raise AssertionError(f"the README's command {line!r} has no check in this test")


COMMANDS = readme_commands()


def test_the_readme_shows_the_commands_a_user_needs() -> None:
    """A guard on the parser: the two commands first, and the ones the guide relies on."""
    assert COMMANDS[:2] == ["bash tools/run.sh", "bash tools/test.sh"]
    for prefix in ("snakemake --cores 2 results/paper/table3.csv", "snakemake -n --cores 2",
                   "snakemake --cores 2 --configfile my.yaml", "python -m descloc.cli localize",
                   "DESCLOC_PYCOLMAP=cuda12"):  # fmt: skip
        assert any(c.startswith(prefix) for c in COMMANDS), prefix
    for line in COMMANDS:  # every snakemake line gives --cores or a profile
        if line.startswith("snakemake"):
            assert "--cores" in line or "--profile" in line, line


@pytest.mark.parametrize("line", COMMANDS)
def test_readme_command_works_as_written(checkout: Path, line: str) -> None:
    check_command(checkout, line)
