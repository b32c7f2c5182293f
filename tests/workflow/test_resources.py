"""What the heavy rules ask of a scheduler (config section ``resources``,
descloc.scheduling): threads from --cores or the config, memory and run time sized by the
dataset's image count, a GPU for COLMAP's CUDA PatchMatch only; dry runs of the workflow."""

from __future__ import annotations

import json
import os
import re
import subprocess
from pathlib import Path

import pytest
import yaml
from fixtures.workflow_helpers import REPO, SNAKEMAKE, snakemake

from descloc import scheduling
from descloc.config import load_config, load_schema
from descloc.evaluation.paper_numbers import PAPER_DATASETS
from descloc.scheduling import planned_jobs

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering

CI = ["--configfile", str(REPO / "config/datasets.yaml"), str(REPO / "config/ci.yaml")]
TARGET = "results/synthetic_ci/table.csv"
MULTI_THREADED = ("sparse", "dense_mvs", "features3d", "train_matcher", "localize_chunk",
                  "refine_chunk", "synthesize_scene")  # fmt: skip


def dry_run(tmp_path: Path, *args: str, target: str = TARGET) -> list[dict]:
    proc = snakemake("-n", "--forceall", *args, "--directory", str(tmp_path / "w"), "--", target)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return planned_jobs(proc.stdout)


def by_rule(jobs: list[dict]) -> dict[str, dict]:
    return {j["rule"]: j for j in jobs}


def overrides(tmp_path: Path, name: str, values: dict) -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"datasets": {"synthetic_ci": {"overrides": values}}}))
    return str(path)


def test_no_rule_has_a_constant_thread_count():
    for path in (REPO / "workflow/rules").glob("*.smk"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            assert not re.match(r"\s+threads:\s*\d", line), f"{path.name}:{n}: {line.strip()}"


@pytest.mark.parametrize("cores", [16, 2])
def test_heavy_rules_take_the_runs_cores(tmp_path, cores):
    """--cores 16 plans SfM, MVS, 3D features, the forest and localization on 16 threads,
    --cores 2 on 2; the single-threaded steps on one either way."""
    jobs = by_rule(dry_run(tmp_path, "--cores", str(cores), *CI))
    for rule in MULTI_THREADED:
        assert jobs[rule]["threads"] == cores, rule
    for rule in scheduling.SINGLE_THREADED:
        assert jobs[rule]["threads"] == 1, rule
    # memory and run time from the schema's defaults, sized by the scene's 30 images
    assert jobs["sparse"]["resources"]["mem_mb"] == str(8000 + 16 * 30)
    assert jobs["sparse"]["resources"]["runtime"] == str(60 + 30)
    assert jobs["dense_mvs"]["resources"]["mem_mb"] == str(12000 + 32 * 30)
    assert jobs["dense_mvs"]["resources"]["gpu"] == "0"  # the CPU backend (pinned wheel)


def test_config_threads_and_a_datasets_override_size_its_jobs(tmp_path):
    sparse = {"threads": 8, "mem_mb": 20000, "mem_mb_per_image": 0}
    over = overrides(tmp_path, "o.yaml", {"resources": {"threads": 4, "sparse": sparse}})
    jobs = by_rule(dry_run(tmp_path, "--cores", "16", *CI, over))
    assert jobs["sparse"]["threads"] == 8
    assert jobs["sparse"]["resources"]["mem_mb"] == "20000"
    assert jobs["features3d"]["threads"] == 4
    assert jobs["dense_mvs"]["threads"] == 4
    # Snakemake never gives a job more than --cores
    jobs = by_rule(dry_run(tmp_path, "--cores", "2", *CI, over))
    assert jobs["sparse"]["threads"] == 2


def test_cuda_backend_asks_for_one_gpu(tmp_path):
    over = overrides(tmp_path, "cuda.yaml", {"dense": {"backend": "cuda"}})
    jobs = by_rule(dry_run(tmp_path, "--cores", "2", *CI, over))
    assert jobs["dense_mvs"]["resources"]["gpu"] == "1"
    assert "gpu" not in jobs["sparse"]["resources"]


def readme_commands(*prefixes: str) -> list[list[str]]:
    lines = [ln.strip() for ln in (REPO / "README.md").read_text().splitlines()]
    found = [ln.split("#")[0].split() for ln in lines if ln.startswith(prefixes)]
    assert len(found) == len(prefixes), found
    return found


def checkout(tmp_path: Path) -> Path:
    """A checkout as a user has it (a folder of links to this one's files)."""
    root = tmp_path / "checkout"
    root.mkdir()
    for name in ("Snakefile", "workflow", "config", "src", "profiles"):
        (root / name).symlink_to(REPO / name)
    return root


def test_readme_cluster_and_big_machine_commands_plan_as_written(tmp_path):
    """The README's profile commands, word for word, as dry runs (-n added where the README's
    line has none) from a fresh checkout: every job of all_tables is listed with its threads,
    memory and run time; the SLURM profile's heavy jobs get its 16 cores, the local profile's
    every core of this machine; Shop Facade's declared 334 images size SfM before download."""
    root = checkout(tmp_path)
    commands = readme_commands(
        "snakemake --profile profiles/local", "snakemake --profile profiles/slurm",
        "snakemake -n --profile profiles/slurm",
    )  # fmt: skip
    profile = yaml.safe_load((REPO / "profiles/slurm/config.yaml").read_text())
    for cmd in commands:
        args = cmd[1:] if "-n" in cmd else ["-n", *cmd[1:]]
        proc = subprocess.run([str(SNAKEMAKE), *args], cwd=root, capture_output=True,
                              text=True, check=False)  # fmt: skip
        assert proc.returncode == 0, (cmd, proc.stderr + proc.stdout)
        jobs = planned_jobs(proc.stdout)
        names = " ".join(j["wildcards"] for j in jobs)
        assert set(re.findall(r"dataset=(\w+)", names)) == set(PAPER_DATASETS), cmd
        slurm = "profiles/slurm" in cmd
        for j in jobs:  # under SLURM every job, light ones from the profile's defaults
            if j["rule"] in scheduling.HEAVY_RULES or (slurm and j["rule"] != "all_tables"):
                assert {"mem_mb", "runtime"} <= set(j["resources"]), (cmd, j)
        shop = by_rule([j for j in jobs if "dataset=shopfacade" in j["wildcards"]])
        cores = int(profile["cores"]) if slurm else os.cpu_count()
        assert shop["sparse"]["threads"] == cores, cmd
        assert shop["sparse"]["resources"]["mem_mb"] == str(8000 + 16 * 334)
        assert shop["sparse"]["resources"]["runtime"] == str(60 + 334)
        assert shop["dense_mvs"]["resources"]["gpu"] == "0"
        assert shop["ingest"]["threads"] == 1


# ---------------------------------------------------------------------------- the functions


def section(values: dict | None = None) -> dict:
    cfg = load_config(
        {"datasets": {"x": {"format": "folder", "source": {"path": "x"}}},
         "params": {"resources": values or {}}, "targets": ["x"]},
        base_dir=REPO,
    )  # fmt: skip
    return cfg.params("x")["resources"]


def test_rule_threads_precedence():
    s = section()
    assert scheduling.rule_threads(s, "sparse", 16) == 16
    assert scheduling.rule_threads(s, "sparse", None) == 1  # a dry run without --cores
    assert scheduling.rule_threads(s, "dense_map", 16) == 1  # single-threaded step
    s = section({"threads": 6, "features3d": {"threads": 3}})
    assert scheduling.rule_threads(s, "sparse", 16) == 6
    assert scheduling.rule_threads(s, "features3d", 16) == 3


def test_rule_resources_scale_with_images():
    s = section({"train_matcher": {"mem_mb": 1000, "mem_mb_per_image": 2.5, "runtime": 10,
                                   "runtime_per_image": 0.25}})  # fmt: skip
    assert scheduling.rule_resources(s, "train_matcher", 101) == {"mem_mb": 1253, "runtime": 36}
    assert scheduling.rule_resources(s, "train_matcher", None) == {"mem_mb": 1000, "runtime": 10}
    assert scheduling.rule_resources(s, "dense_mvs", 10, gpu=True)["gpu"] == 1
    assert scheduling.rule_resources(s, "dense_mvs", 10, gpu=False)["gpu"] == 0


def test_image_count_sources(tmp_path):
    params = {"synthetic": {"n_train": 24, "n_query": 6}}
    assert scheduling.image_count(tmp_path / "none.json", {"format": "synthetic"}, params) == 30
    meta = tmp_path / "dataset.json"
    entry = {"format": "cambridge", "images": 334}
    assert scheduling.image_count(meta, entry, params) == 334  # declared, before ingestion
    meta.write_text(json.dumps({"counts": {"images": 331}}))
    assert scheduling.image_count(meta, entry, params) == 331  # ingested
    assert scheduling.image_count(tmp_path / "none.json", {"format": "folder"}, params) is None
    meta.write_text("{}")
    with pytest.raises(ValueError, match="dataset.json: no image count"):
        scheduling.image_count(meta, entry, params)


def test_every_heavy_rule_has_a_schema_entry_and_uses_it():
    props = load_schema()["$defs"]["params"]["properties"]["resources"]["properties"]
    assert set(props) - {"threads"} == set(scheduling.HEAVY_RULES)
    rules = "".join(p.read_text() for p in (REPO / "workflow/rules").glob("*.smk"))
    for rule in scheduling.HEAVY_RULES:
        assert f'threads_of("{rule}")' in rules and f'resources_of("{rule}")' in rules, rule
        assert ("threads" in props[rule]["properties"]) is (rule not in scheduling.SINGLE_THREADED)
    assert scheduling.mvs_uses_gpu("cuda", False) and not scheduling.mvs_uses_gpu("cpu", True)
    assert scheduling.mvs_uses_gpu("auto", True) and not scheduling.mvs_uses_gpu("auto", False)
