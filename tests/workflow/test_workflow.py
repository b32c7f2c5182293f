"""The Snakemake workflow: dry runs of the whole DAG, parse-time validation, a real ingestion."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from fixtures.workflow_helpers import (
    REPO,
    image_folder,
    job_inputs,
    job_stats,
    snakemake,
    write_user_config,
)

from descloc.data import images_in
from descloc.scheduling import planned_jobs

pytestmark = pytest.mark.slow  # runs the workflow, a reconstruction or a rendering


def test_dry_run_lists_ingestion_of_every_dataset(data_root):
    # --forceall: list every job even where this checkout already has results
    proc = snakemake("-n", "--forceall", "all_datasets", "--config", f"data_root={data_root}")
    assert proc.returncode == 0, proc.stderr + proc.stdout
    out = proc.stdout + proc.stderr
    with open(REPO / "config" / "datasets.yaml") as f:
        names = list(yaml.safe_load(f)["datasets"])
    for name in names:
        assert f"results/{name}/dataset/dataset.json" in out, name
    # the seven paper datasets are downloaded, the local ones and the synthetic scene are not
    assert out.count("rule download:") == 7
    assert "rule synthesize_scene:" in out


def test_fresh_clone_plans_the_real_scenes_from_their_public_downloads(tmp_path):
    """Without ../shared/data (a user's fresh clone), herzjesu25 and templering are fetched
    from their public archives: the plan of their tables starts with download and extract."""
    cfg = write_user_config(tmp_path, {}, data_root=str(tmp_path / "no_shared"))
    proc = snakemake("-n", "--forceall", "results/herzjesu25/table.csv",
                     "results/templering/table.csv", configfile=cfg,
                     workdir=tmp_path / "work")  # fmt: skip
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert out.count("rule download:") == 2 and out.count("rule extract:") == 2
    for archive in ("herzjesu25/downloads/SfM_quality_evaluation.zip",
                    "templering/downloads/templeRing.zip"):  # fmt: skip
        assert f"resources/{archive}" in out
    assert "rule ingest:" in out and "no_shared" not in out  # nothing read from data_root


def test_the_paper_sized_scenes_plan_from_the_rendering(tmp_path):
    """config/scale.yaml (docs/performance.md's runs at the paper's sizes) validates and
    plans both scenes from their rendering, the jobs sized for their photo counts."""
    proc = snakemake("-n", "--forceall", "--configfile", str(REPO / "config/datasets.yaml"),
                     str(REPO / "config/scale.yaml"), "--directory", str(tmp_path),
                     "--", "results/shop_sized/table.csv",
                     "results/hospital_sized/table.csv")  # fmt: skip
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    jobs = planned_jobs(proc.stdout)
    rendered = {j["wildcards"] for j in jobs if j["rule"] == "synthesize_scene"}
    assert rendered == {"dataset=shop_sized", "dataset=hospital_sized"}
    mem = {j["wildcards"]: int(j["resources"]["mem_mb"]) for j in jobs if j["rule"] == "sparse"}
    assert mem["dataset=hospital_sized"] > mem["dataset=shop_sized"]  # 1,077 photos, 334


@pytest.mark.parametrize(
    ("target", "dataset"), [("table3", "shopfacade"), ("table1", "southbuilding")]
)
def test_one_paper_table_plans_only_its_dataset(tmp_path, target, dataset):
    """The paper's tables 1-7 are one dataset each: results/paper/table{n}.csv plans that
    dataset's jobs and downloads nothing else (tables 1 and 3: South Building, Shop Facade)."""
    cfg, work = write_user_config(tmp_path, {}), tmp_path / "work"
    proc = snakemake("-n", "--forceall", f"results/paper/{target}.csv", configfile=cfg,
                     workdir=work)  # fmt: skip
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    jobs = job_stats(out)
    assert jobs["download"] == 1 and jobs["ingest"] == 1 and jobs["evaluate"] == 1, jobs
    assert jobs["paper_table"] == 1 and "paper_table8" not in jobs, jobs
    planned = set(re.findall(r"results/([a-z0-9_]+)/", out)) - {"paper"}
    assert planned == {dataset}, planned


def test_all_tables_builds_the_selected_paper_datasets(tmp_path):
    """all_tables plans all seven paper datasets by default; with paper_datasets it plans
    only those, and table 8 takes only those as inputs."""
    cfg, work = write_user_config(tmp_path, {}), tmp_path / "work"
    proc = snakemake("-n", "--quiet", "rules", "--forceall", "all_tables", configfile=cfg,
                     workdir=work)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    jobs = job_stats(proc.stdout + proc.stderr)
    assert jobs["download"] == 7 and jobs["paper_table"] == 7 and jobs["paper_table8"] == 1
    proc = snakemake("-n", "--forceall", "all_tables", "--config",
                     "paper_datasets=[shopfacade,heads]", configfile=cfg, workdir=work)  # fmt: skip
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert set(re.findall(r"results/([a-z0-9_]+)/", out)) == {"shopfacade", "heads", "paper"}
    assert out.count("rule paper_table:") == 2 and out.count("rule download:") == 2
    assert "results/paper/table3.csv" in out and "results/paper/table5.csv" in out
    assert "results/paper/table1.csv" not in out


def test_bad_configfile_stops_the_parse_naming_the_key(tmp_path):
    cfg = write_user_config(
        tmp_path, {"mine": {"format": "folder", "source": {"path": "x"}, "splitt": {}}}
    )
    proc = snakemake("-n", configfile=cfg)
    assert proc.returncode != 0
    assert "datasets.mine.splitt" in proc.stderr + proc.stdout
    cfg = write_user_config(tmp_path, {"mine": {"format": "tiff", "source": {"path": "x"}}})
    proc = snakemake("-n", configfile=cfg)
    assert proc.returncode != 0
    assert "datasets.mine.format" in proc.stderr + proc.stdout


def test_missing_local_path_stops_the_dag_naming_the_path(tmp_path):
    cfg = write_user_config(
        tmp_path, {"mine": {"format": "folder", "source": {"path": str(tmp_path / "absent")}}}
    )
    proc = snakemake("-n", "results/mine/dataset/dataset.json", configfile=cfg)
    assert proc.returncode != 0
    assert str(tmp_path / "absent") in proc.stderr + proc.stdout


def test_user_folder_dataset_is_ingested(tmp_path):
    images = image_folder(tmp_path / "photos", 10)
    cfg = write_user_config(
        tmp_path,
        {
            "mine": {
                "format": "folder",
                "source": {"path": str(images)},
                "split": {"method": "every_nth", "step": 5},
            }
        },
    )
    work = tmp_path / "work"
    proc = snakemake("results/mine/dataset/dataset.json", configfile=cfg, workdir=work)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    ds = work / "results" / "mine" / "dataset"
    split = pd.read_csv(ds / "split.csv")
    assert images_in(split, "query") == ["img00.jpg", "img05.jpg"]
    meta = json.loads((ds / "dataset.json").read_text())
    assert meta["counts"] == {
        "images": 10,
        "train": 8,
        "query": 2,
        "with_ground_truth": 0,
        "with_intrinsics": 0,
        "with_depth": 0,
    }
    assert (ds / "images" / "img03.jpg").resolve() == (images / "img03.jpg").resolve()
    assert meta["files"] == {"cameras": False, "gt_poses": False, "scanner": False}
    assert pd.read_csv(ds / "gt_poses.csv").empty  # always written, with its header only
    # a second run has nothing to do
    proc = snakemake("results/mine/dataset/dataset.json", configfile=cfg, workdir=work)
    assert proc.returncode == 0
    assert "Nothing to be done" in proc.stdout + proc.stderr
    # new modification times (a copy of the folder) re-run nothing; a photo added does
    for f in images.iterdir():
        os.utime(f, (f.stat().st_atime + 100, f.stat().st_mtime + 100))
    proc = snakemake("results/mine/dataset/dataset.json", configfile=cfg, workdir=work)
    assert "Nothing to be done" in proc.stdout + proc.stderr
    shutil.copy(images / "img03.jpg", images / "img10.jpg")
    proc = snakemake("results/mine/dataset/dataset.json", configfile=cfg, workdir=work)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert json.loads((ds / "dataset.json").read_text())["counts"]["images"] == 11


def test_folder_dataset_with_bad_image_reports_dataset_and_step(tmp_path):
    images = tmp_path / "empty"
    images.mkdir()
    cfg = write_user_config(
        tmp_path,
        {
            "mine": {
                "format": "folder",
                "source": {"path": str(images)},
                "split": {"method": "every_nth"},
            }
        },
    )
    work = tmp_path / "work"
    proc = snakemake("results/mine/dataset/dataset.json", configfile=cfg, workdir=work)
    assert proc.returncode != 0
    log = (work / "logs" / "ingest" / "mine.log").read_text()
    assert "step ingest failed for dataset mine" in log
    assert "Traceback" not in log


@pytest.fixture(scope="module")
def target_rules() -> list[str]:
    """The workflow's target rules, as ``snakemake --list-target-rules`` lists them."""
    proc = snakemake("--list-target-rules")
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


@pytest.mark.parametrize("target", ["all", "all_datasets"])
def test_targets_exist(target_rules, target):
    assert target in target_rules


# what parsing the workflow may not import: every snakemake command parses it (a dry run,
# each SLURM job's own start), and these take seconds to load (scipy.stats, numba's kernels)
HEAVY = ("numba", "open3d", "scipy", "sklearn", "cv2", "matplotlib", "faiss", "plotly",
         "laspy", "pye57")  # fmt: skip


def test_parsing_the_workflow_imports_nothing_heavy():
    """The Snakefile's own imports (workflow/rules/common.smk) stay light: a dry run loads
    none of the libraries the steps compute with."""
    code = (
        "import atexit, sys\n"
        "atexit.register(lambda: print('MODULES', *sorted({m.split('.')[0] for m in "
        "sys.modules})))\n"
        "from snakemake.cli import main\n"
        "main()\n"
    )
    cmd = [sys.executable, "-c", code, "-n", "--cores", "1", "--", "all"]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (line,) = [ln for ln in proc.stdout.splitlines() if ln.startswith("MODULES ")]
    loaded = set(line.split()[1:])
    assert "descloc" in loaded and "snakemake" in loaded  # it did parse the workflow
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def _zip_folder(folder: Path, archive: Path, top: str) -> Path:
    import zipfile

    with zipfile.ZipFile(archive, "w") as zf:
        for f in sorted(folder.iterdir()):
            zf.write(f, f"{top}/{f.name}")
    return archive


def test_download_extract_ingest_through_the_workflow(tmp_path, server):
    import hashlib

    srv_root, base_url = server
    archive = _zip_folder(image_folder(tmp_path / "photos", 6), srv_root / "photos.zip", "top")
    digest = hashlib.sha256(archive.read_bytes()).hexdigest()
    entry = {
        "format": "folder",
        "source": {
            "download": [{"url": f"{base_url}/photos.zip", "sha256": digest}],
            "root": "top",
        },
        "split": {"method": "every_nth", "step": 3},
    }
    cfg = write_user_config(tmp_path, {"web": entry})
    work = tmp_path / "work"
    proc = snakemake("results/web/dataset/dataset.json", configfile=cfg, workdir=work)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert (work / "resources/web/downloads/photos.zip").is_file()
    split = pd.read_csv(work / "results/web/dataset/split.csv")
    assert images_in(split, "query") == ["img00.jpg", "img03.jpg"]

    # a tampered archive (the served bytes no longer match the configured sha256) stops the
    # download step with both digests named, and no archive is left under its final name
    archive.write_bytes(archive.read_bytes()[:-10] + b"0123456789")
    work2 = tmp_path / "work2"
    proc = snakemake("results/web/dataset/dataset.json", configfile=cfg, workdir=work2)
    assert proc.returncode != 0
    log = (work2 / "logs/download/web/photos.zip.log").read_text()
    assert digest in log
    assert "step download failed for dataset web" in log
    assert not (work2 / "resources/web/downloads/photos.zip").exists()


def test_offline_download_names_url_and_path(tmp_path):
    import socket

    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    entry = {
        "format": "folder",
        "source": {"download": [{"url": f"http://127.0.0.1:{port}/data.zip"}]},
        "split": {"method": "every_nth"},
    }
    cfg = write_user_config(tmp_path, {"web": entry})
    work = tmp_path / "work"
    proc = snakemake("results/web/dataset/dataset.json", configfile=cfg, workdir=work)
    assert proc.returncode != 0
    log = (work / "logs/download/web/data.zip.log").read_text()
    assert f"http://127.0.0.1:{port}/data.zip" in log
    assert str(work / "resources/web/downloads/data.zip") in log


# what each step reads, by rule: every one must be a declared input (so that the DAG, dry
# runs and re-run triggers see it); paths relative to results/synthetic_ci/
READS = {
    "ingest": ["scene"],
    "sparse": ["dataset/split.csv", "dataset/cameras.csv", "dataset/gt_poses.csv",
               "dataset/images", "dataset/dataset.json"],
    "dense_mvs": ["sparse/model", "dataset/split.csv", "dataset/images"],
    "dense_map": ["dense/fused.ply", "dense/fused.ply.vis", "dense/fused.ply.images.txt",
                  "dataset/split.csv"],
    "train_pairs": ["features3d/sift3d_rift.npz", "sparse/model", "sparse/database.db",
                    "dataset/split.csv"],
    "train_matcher": ["features3d/sift3d_rift.npz", "train/pairs.npz", "train/pairs.json"],
    "localize_chunk": ["dataset/split.csv", "dataset/cameras.csv", "dataset/images",
                       "dataset/dataset.json", "sparse/model"],
    "refine_chunk": ["localize/descriptor_matcher/chunks/0.csv", "dense/map.ply",
                     "dense/map.json", "model/baseline_index.npz", "dataset/cameras.csv",
                     "dataset/images", "dataset/dataset.json", "sparse/model"],
    "evaluate": ["dataset/split.csv", "dataset/gt_poses.csv", "dataset/dataset.json",
                 "localize/descriptor_matcher_refined/poses.csv"],
    "top_view": ["dense/map.ply", "dataset/split.csv", "dataset/gt_poses.csv",
                 "dataset/dataset.json", "sparse/model"],
    "cumulative_errors": ["errors.csv", "dataset/dataset.json"],
    "localization_figure": ["dense/map.ply", "errors.csv", "dataset/cameras.csv",
                            "dataset/images", "dataset/dataset.json", "sparse/model",
                            "localize/descriptor_matcher_refined/poses.csv"],
    "view3d": ["dense/map.ply", "dataset/split.csv", "dataset/gt_poses.csv",
               "dataset/dataset.json", "dataset/cameras.csv", "sparse/model",
               "localize/descriptor_matcher_refined/poses.csv"],
}  # fmt: skip


CI_TARGETS = ["results/synthetic_ci/table.csv", "results/synthetic_ci/plots/localization.png",
              "results/synthetic_ci/plots/top_view.png", "results/synthetic_ci/plots/view.html",
              "results/synthetic_ci/plots/cumulative_errors.png"]  # fmt: skip
CI_CONFIG = ["--configfile", str(REPO / "config/datasets.yaml"), str(REPO / "config/ci.yaml")]


def ci_plan(workdir: Path, *configfiles: Path) -> dict[str, list[set[str]]]:
    """Every job's inputs in the plan (-n --forceall) of CI's reduced scene, all its targets,
    with ``configfiles`` over config/ci.yaml."""
    proc = snakemake("-n", "--forceall", *CI_CONFIG, *map(str, configfiles), "--directory",
                     str(workdir), "--", *CI_TARGETS)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return job_inputs(proc.stdout)


@pytest.fixture(scope="module")
def default_plan(tmp_path_factory) -> dict[str, list[set[str]]]:
    """:func:`ci_plan` with the shipped settings: what three tests below read."""
    return ci_plan(tmp_path_factory.mktemp("plan"))


def test_every_file_a_step_reads_is_a_declared_input(default_plan):
    for rule, files in READS.items():
        declared = set().union(*default_plan.get(rule, [set()]))
        missing = [f for f in files if f"results/synthetic_ci/{f}" not in declared]
        assert not missing, (rule, missing)


def test_summary_of_a_missing_root_is_one_message(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "descloc.cli", "summary", "--root", str(tmp_path / "nonexistent")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert f"no configuration at {tmp_path / 'nonexistent' / 'config' / 'datasets.yaml'}" in (
        proc.stderr
    )


def test_refine_switched_off_leaves_the_refined_method_out(tmp_path, default_plan):
    """refine.enabled false (a dataset's override): no refine_chunk jobs, and evaluate, plots,
    the figure and the 3D view read the two other methods only; switched on (the default),
    every one of them reads the refined poses."""
    off = tmp_path / "off.yaml"
    off.write_text(
        yaml.safe_dump(
            {"datasets": {"synthetic_ci": {"overrides": {"refine": {"enabled": False}}}}}
        )
    )
    refined = "results/synthetic_ci/localize/descriptor_matcher_refined/poses.csv"
    for jobs, want in ((ci_plan(tmp_path / "w", off), False), (default_plan, True)):
        assert ("refine_chunk" in jobs) is want
        for rule in ("evaluate", "top_view", "localization_figure", "view3d", "cumulative_errors"):
            assert len(jobs[rule]) == 1, rule
        for rule in ("evaluate", "top_view", "localization_figure", "view3d"):
            assert (refined in jobs[rule][0]) is want, (rule, want)


def test_align_method_scan_keeps_the_ground_truth_out_of_the_model(tmp_path, default_plan):
    """align.method scan: rule sparse does not take gt_poses.csv, rule align_scan registers
    the MVS cloud to the scan, and every step after the dense stage reads align/model (the map
    from the scan); with the default, sparse reads the ground truth and align_scan is absent."""
    scan = tmp_path / "scan.yaml"
    scan.write_text(
        yaml.safe_dump(
            {"datasets": {"synthetic_ci": {"overrides": {
                "align": {"method": "scan"}, "dense": {"map_source": "scanner"}}}}}
        )
    )  # fmt: skip
    gt = "results/synthetic_ci/dataset/gt_poses.csv"
    for jobs, want in ((ci_plan(tmp_path / "w", scan), True), (default_plan, False)):
        assert ("align_scan" in jobs) is want
        (sparse,) = jobs["sparse"]
        assert (gt in sparse) is not want
        model = "results/synthetic_ci/align/model" if want else "results/synthetic_ci/sparse/model"
        for rule in ("train_pairs", "baseline_index", "localize_chunk", "refine_chunk"):
            assert jobs[rule] and all(model in job for job in jobs[rule]), (rule, want)
        assert gt in jobs["evaluate"][0]  # evaluation
