import sys
from pathlib import Path
from types import SimpleNamespace

from snakemake.exceptions import WorkflowError

sys.path.insert(
    0, str(Path(workflow.basedir) / "src")
)  # the package, when not installed

from descloc import scheduling
from descloc.config import ConfigError, load_config, missing_source
from descloc.evaluation import paper_numbers
from descloc.mvs.cuda import cuda_available
from descloc.localization import methods
from descloc.paths import DatasetPaths
from descloc.rule_params import DENSE_MAP_KEYS, DENSE_MVS_KEYS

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
# the paper's tables 1-7 in its order, and the datasets available offline
PAPER_DATASETS = list(paper_numbers.PAPER_DATASETS)
# what all_tables builds (config paper_datasets): their tables, and table 8 with these only
PAPER_SELECTED = [
    d for d in PAPER_DATASETS if d in CFG.raw["paper_datasets"] and d in DATASETS
]
TABLE8_DATASETS = [
    d for d in paper_numbers.PAPER_TABLE8["datasets"] if d in PAPER_SELECTED
]
OFFLINE_DATASETS = list(paper_numbers.OFFLINE_DATASETS)
# the localization methods (descloc.localization.methods): those rule localize_chunk runs and
# those rule refine_chunk runs
LOCALIZERS = methods.localizers()
REFINERS = methods.refiners()
P = DatasetPaths(
    "{dataset}"
)  # the layout (descloc.paths) as the rules' wildcard patterns


wildcard_constraints:
    dataset="|".join(DATASETS),
    detector="sift3d|harris3d",
    descriptor="rift",
    method="|".join(methods.names()),
    chunk=r"\d+",
    n="[1-7]",  # results/paper/table{n}: the paper's tables 1-7 (rule paper_table)


def step_options(*sections, keys=None, seed=False, extra=None):
    """The ``options`` params function (the first argument of the step's ``main``), giving the
    dataset's name, only the config sections the step reads (and, for a section named in
    ``keys``, only those of its keys), the seed where the step draws random numbers, and the
    entries of ``extra(wildcards)``; so that a change elsewhere in the configuration does
    not re-run the rule."""

    def options(wc):
        p = CFG.params(wc.dataset)
        out = {"dataset": wc.dataset, **{s: p[s] for s in sections}}
        for s, wanted in (keys or {}).items():
            out[s] = {k: v for k, v in out[s].items() if k in wanted}
        if seed:
            out["seed"] = CFG.seed
        out.update(extra(wc) if extra else {})
        return out

    return options


def _run_cores():
    """The run's --cores, or None (a dry run without it)."""
    try:
        return workflow.cores
    except WorkflowError:
        return None


def threads_of(rule_name):
    """The threads function of heavy ``rule_name``, from the config section ``resources``
    (descloc.scheduling.rule_threads), by default the run's --cores."""

    def threads(wildcards):
        section = CFG.params(wildcards.dataset)["resources"]
        return scheduling.rule_threads(section, rule_name, _run_cores())

    return threads


def resources_of(rule_name):
    """The resources of heavy ``rule_name``, ``mem_mb`` and ``runtime`` sized by the
    dataset's image count, and a GPU for dense_mvs on COLMAP's CUDA PatchMatch."""

    def sized(key):
        def value(wildcards):
            name = wildcards.dataset
            p = CFG.params(name)
            images = scheduling.image_count(
                DatasetPaths(name).meta, CFG.dataset(name), p
            )
            gpu = (
                scheduling.mvs_uses_gpu(p["dense"]["backend"], cuda_available())
                if rule_name == "dense_mvs"
                else None
            )
            return scheduling.rule_resources(
                p["resources"], rule_name, images, gpu=gpu
            )[key]

        return value

    out = {"mem_mb": sized("mem_mb"), "runtime": sized("runtime")}
    if rule_name == "dense_mvs":
        out["gpu"] = sized("gpu")
    return out


def download_item(wildcards):
    """The configured archive of ``wildcards.dataset`` saved as ``wildcards.filename``."""
    for item in CFG.downloads(wildcards.dataset):
        if item["filename"] == wildcards.filename:
            return item
    raise WorkflowError(
        f"Dataset {wildcards.dataset!r} has no download named {wildcards.filename!r}"
    )


def downloads(wildcards):
    """Every configured archive of ``wildcards.dataset``, as downloaded."""
    d = DatasetPaths(wildcards.dataset)
    return [
        str(d.download(item["filename"])) for item in CFG.downloads(wildcards.dataset)
    ]


def ingest_source(wildcards):
    """What ingestion reads: a local folder, the extracted downloads, or the rendered scene."""
    name = wildcards.dataset
    kind = CFG.source_kind(name)
    if kind == "download":
        return str(DatasetPaths(name).extracted)
    if kind == "generate":
        return str(DatasetPaths(name).scene)
    problem = missing_source(CFG, name)
    if problem:
        raise WorkflowError(problem)
    # ancient: a local dataset is read-only input; copying it anew (new mtimes) must not
    # re-run the whole chain. What it holds is rule ingest's params.listing instead
    # (source_listing): a photo added, removed or resized re-ingests it.
    return ancient(str(CFG.dataset_root(name)))


def dataset_root(wildcards):
    """The folder the format reader reads (inside the ingest input)."""
    name = wildcards.dataset
    generated = CFG.source_kind(name) == "generate"
    scene = DatasetPaths(name).scene if generated else None
    return str(CFG.dataset_root(name, scene_dir=scene))


def source_listing(wildcards):
    """A local dataset folder's files and sizes as one digest (Config.source_listing)."""
    return CFG.source_listing(wildcards.dataset)


def ingest_options(wildcards):
    d = CFG.dataset(wildcards.dataset)
    ingest = CFG.params(wildcards.dataset)["ingest"]
    options = {
        "format": d["format"],
        "split": d["split"],
        "scanner": d.get("scanner"),
        "link_images": ingest["link_images"],
    }
    # only where given: other datasets keep their params
    if d.get("scan_units") is not None:
        options["scan_units"] = d["scan_units"]
    # format photos: the one reader that checks its cameras' fields of view
    if d["format"] == "photos":
        options["fov_deg"] = [ingest["min_fov_deg"], ingest["max_fov_deg"]]
    return options


# what rule sparse reads of the align section (method scan's keys are rule align_scan's)
ALIGN_GT_KEYS = ("method", "max_error", "max_error_rel", "min_inliers")


def align_method(wildcards):
    return CFG.params(wildcards.dataset)["align"]["method"]


def ground_truth_for_alignment(wildcards):
    """Rule sparse's ground truth: read only to align the model to it (align.method
    ground_truth); with method scan it is not an input, so it cannot reach the model."""
    if align_method(wildcards) == "scan":
        return {}
    return {"gt_poses": str(DatasetPaths(wildcards.dataset).gt_poses)}


def no_ground_truth(name):
    """Why dataset ``name`` has no error tables (it has no ground truth), or None."""
    if CFG.has_ground_truth(name):
        return None
    d = DatasetPaths(name)
    return (
        f"dataset {name!r} has no ground truth ({CFG.dataset(name)['format']} format"
        + (", no ground_truth.csv" if CFG.dataset(name)["format"] == "photos" else "")
        + f"), so there are no errors and no tables: its poses are "
        f"{d.poses('<method>')} and its figures {d.top_view_plot.parent}/ "
        "(top_view.png, localization.png, view.html)"
    )


def evaluated_ground_truth(wildcards):
    """Rule evaluate's ground truth; a dataset without any stops the DAG here, saying so."""
    problem = no_ground_truth(wildcards.dataset)
    if problem:
        raise WorkflowError(f"results/{wildcards.dataset}/errors.csv: {problem}")
    return str(DatasetPaths(wildcards.dataset).gt_poses)


def errors_if_any(wildcards):
    """errors.csv for a figure that captions errors where the dataset has them (unpack)."""
    if no_ground_truth(wildcards.dataset):
        return {}
    return {"errors": str(DatasetPaths(wildcards.dataset).errors)}


def dataset_targets(names):
    """What targets all and all_datasets build per dataset: the tables and every figure; a
    dataset without ground truth: its poses and the figures, no tables (said on the console).
    """
    out = []
    for name in names:
        d = DatasetPaths(name)
        out += [d.top_view_plot, d.localization_plot, d.view_plot]
        problem = no_ground_truth(name)
        if problem:
            print(f"Note: {problem}; building those.", file=sys.stderr)
            out += [d.poses(m) for m in dataset_methods(SimpleNamespace(dataset=name))]
        else:
            out += [d.table, d.cumulative_plot]
    return [str(p) for p in out]


def model_input(wildcards):
    """The sparse model in the dataset's frame, for every step after the dense stage."""
    return str(DatasetPaths(wildcards.dataset).aligned_model(align_method(wildcards)))


def map_input(wildcards):
    """The cloud the map is built from: the fused MVS cloud (in the dataset's frame) or the
    dataset's scanner.ply."""
    d = DatasetPaths(wildcards.dataset)
    if CFG.params(wildcards.dataset)["dense"]["map_source"] == "scanner":
        # ingestion always writes scanner.ply; dataset.json says whether it holds a cloud
        return {"meta": str(d.meta), "scanner": str(d.scanner)}
    return {
        "cloud": str(d.scan_fused if align_method(wildcards) == "scan" else d.fused),
        "vis": str(d.fused_vis),
        "fused_images": str(d.fused_images),
        "split": str(d.split),
    }


def features3d_for_training(wildcards):
    """The 3D features of the configured detector/descriptor: what the matcher trains on."""
    f = CFG.params(wildcards.dataset)["features3d"]
    d = DatasetPaths(wildcards.dataset)
    return str(d.features3d(f["detector"], f["descriptor"]))


def localize_input(wildcards):
    """What one chunk job of a method reads (its registry entry's files, the common ones
    and, for a refiner, the chunk it refines)."""
    return methods.job_inputs(
        wildcards.method,
        DatasetPaths(wildcards.dataset),
        CFG.params(wildcards.dataset),
        wildcards.chunk,
    )


def chunk_options(wildcards):
    """What a chunk job (rules localize_chunk, refine_chunk) reads of the configuration: its
    method's slice only (descloc.localization.methods.job_options)."""
    params = CFG.params(wildcards.dataset)
    return methods.job_options(
        wildcards.method,
        params,
        dataset=wildcards.dataset,
        seed=CFG.seed,
        chunk=int(wildcards.chunk),
        chunks=params["localize"]["chunks"],
    )


def paper_dataset(n):
    """The dataset of the paper's table ``n`` (1-7), which must be configured."""
    name = PAPER_DATASETS[int(n) - 1]
    if name not in DATASETS:
        raise WorkflowError(
            f"results/paper/table{n}: the paper's table {n} is dataset {name!r}, which the "
            "configuration does not list under datasets"
        )
    return name


def paper_table_input(wildcards):
    """The one table_all.csv that the paper's table ``n`` is made from."""
    return DatasetPaths(paper_dataset(wildcards.n)).table_all


def dataset_methods(wildcards):
    """The methods a dataset's tables, plots and figure show: every method it enables (the
    refinement is left out where its config switches it off: refine.enabled)."""
    return methods.enabled(CFG.params(wildcards.dataset))


def method_poses(wildcards):
    """Every shown method's poses.csv."""
    d = DatasetPaths(wildcards.dataset)
    return [str(d.poses(m)) for m in dataset_methods(wildcards)]


def figure_extra_inputs(wildcards):
    """The localization figure's optional inputs (unpack): the refined method's poses for
    its third column (none when the refinement is switched off), and errors.csv for its
    captions where the dataset has ground truth."""
    out = errors_if_any(wildcards)
    if methods.REFINED in dataset_methods(wildcards):
        out["refined"] = str(DatasetPaths(wildcards.dataset).poses(methods.REFINED))
    return out


def localize_chunks(wildcards):
    n = CFG.params(wildcards.dataset)["localize"]["chunks"]
    d = DatasetPaths(wildcards.dataset)
    return [str(d.chunk(wildcards.method, k)) for k in range(n)]


def figure_inliers(wildcards):
    """The Descriptor-Matcher's inlier matches, one file per chunk."""
    n = CFG.params(wildcards.dataset)["localize"]["chunks"]
    d = DatasetPaths(wildcards.dataset)
    return [str(d.chunk_inliers(methods.PAPER, k)) for k in range(n)]
