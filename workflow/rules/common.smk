import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError

sys.path.insert(
    0, str(Path(workflow.basedir) / "src")
)  # the package, when not installed

from descloc.evaluation import paper_report as paper
from descloc.config import ConfigError, load_config, missing_source
from descloc.mvs.dense import DENSE_MAP_KEYS, DENSE_MVS_KEYS
from descloc.localization.localizers import localize_params

try:
    CFG = load_config(
        config,
        base_dir=workflow.basedir,
        schema_path=Path(workflow.basedir) / "workflow/schemas/config.schema.yaml",
    )
except ConfigError as err:
    raise WorkflowError(str(err)) from None

DATASETS = CFG.datasets
TARGETS = CFG.raw["targets"]


wildcard_constraints:
    dataset="|".join(DATASETS),
    detector="sift3d|harris3d",
    descriptor="rift",
    method="descriptor_matcher|sfm_baseline",
    chunk=r"\d+",


def stage_params(*sections, keys=None):
    """A params function giving a rule only its config sections (and, for a section named
    in ``keys``, only those of its keys), so that a change elsewhere in the configuration
    does not re-run it."""

    def params(wc):
        p = CFG.params(wc.dataset)
        out = {s: p[s] for s in sections}
        for s, wanted in (keys or {}).items():
            out[s] = {k: v for k, v in out[s].items() if k in wanted}
        return out

    return params


def download_item(wildcards):
    """The configured archive of ``wildcards.dataset`` saved as ``wildcards.filename``."""
    for item in CFG.downloads(wildcards.dataset):
        if item["filename"] == wildcards.filename:
            return item
    raise WorkflowError(
        f"Dataset {wildcards.dataset!r} has no download named {wildcards.filename!r}"
    )


def ingest_input(wildcards):
    """What ingestion reads: a local folder, the extracted downloads, or the rendered scene."""
    name = wildcards.dataset
    kind = CFG.source_kind(name)
    if kind == "download":
        return {"source": f"resources/{name}/extracted"}
    if kind == "generate":
        return {"source": f"results/{name}/scene"}
    problem = missing_source(CFG, name)
    if problem:
        raise WorkflowError(problem)
    # ancient: a local dataset is read-only input; copying it anew (new mtimes) must not
    # re-run the whole chain. Re-ingest by hand (--forcerun ingest) after editing it.
    return {"source": ancient(str(CFG.dataset_root(name)))}


def dataset_root(wildcards):
    name = wildcards.dataset
    scene = (
        Path(f"results/{name}/scene") if CFG.source_kind(name) == "generate" else None
    )
    return str(CFG.dataset_root(name, scene_dir=scene))


def map_input(wildcards):
    """The cloud the map is built from: the fused MVS cloud or the dataset's scanner.ply."""
    name = wildcards.dataset
    if CFG.params(name)["dense"]["map_source"] == "scanner":
        # ingestion always writes scanner.ply; dataset.json says whether it holds a cloud
        return {
            "meta": f"results/{name}/dataset/dataset.json",
            "scanner": f"results/{name}/dataset/scanner.ply",
        }
    return {
        "cloud": f"results/{name}/dense/fused.ply",
        "vis": f"results/{name}/dense/fused.ply.vis",
        "images": f"results/{name}/dense/fused.ply.images.txt",
        "split": f"results/{name}/dataset/split.csv",
    }


def features3d_for_training(wildcards):
    """The 3D features of the configured detector/descriptor: what the matcher trains on."""
    f = CFG.params(wildcards.dataset)["features3d"]
    return (
        f"results/{wildcards.dataset}/features3d/{f['detector']}_{f['descriptor']}.npz"
    )


METHODS = ["descriptor_matcher", "sfm_baseline"]
# the paper's tables 1-7 in its order, and the datasets available offline
PAPER_DATASETS = list(paper.PAPER_DATASETS)
OFFLINE_DATASETS = list(paper.OFFLINE_DATASETS)


def localize_input(wildcards):
    """What one chunk of queries needs, per method."""
    d = wildcards.dataset
    common = {
        "split": f"results/{d}/dataset/split.csv",
        "cameras": f"results/{d}/dataset/cameras.csv",
        "images": f"results/{d}/dataset/images",
        "meta": f"results/{d}/dataset/dataset.json",
        "model": f"results/{d}/sparse/model",
    }
    if wildcards.method == "descriptor_matcher":
        return {
            **common,
            "matcher": f"results/{d}/model/matcher.joblib",
            "features": features3d_for_training(wildcards),
        }
    return {**common, "index": f"results/{d}/model/baseline_index.npz"}


def localize_chunks(wildcards):
    n = CFG.params(wildcards.dataset)["localize"]["chunks"]
    return [
        f"results/{wildcards.dataset}/localize/{wildcards.method}/chunks/{k}.csv"
        for k in range(n)
    ]
