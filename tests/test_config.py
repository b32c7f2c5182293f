"""Configuration validation: defaults, overrides, and errors that name the key."""

from __future__ import annotations

import copy
import os
import re
import zipfile
from pathlib import Path

import pytest
import yaml

from descloc.config import ConfigError, load_config, missing_source

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture()
def shipped() -> dict:
    with open(REPO / "config" / "datasets.yaml") as f:
        return yaml.safe_load(f)


def test_shipped_config_has_every_paper_dataset(shipped):
    cfg = load_config(shipped, base_dir=REPO)
    paper = {"southbuilding", "notredame", "shopfacade", "oldhospital", "heads", "fire", "pumpkin"}
    assert paper | {"synthetic", "herzjesu25", "templering"} <= set(cfg.datasets)
    assert cfg.raw["targets"] == ["synthetic"]
    for name in paper:
        assert cfg.source_kind(name) == "download"
        assert all(d["url"].startswith("http") for d in cfg.downloads(name))
    assert cfg.dataset("herzjesu25")["split"] == {
        "method": "every_nth",
        "step": 5,
        "offset": 0,
        "fraction": 0.1,
        "stride": {"train": 1, "query": 1},
    }
    assert cfg.dataset("shopfacade")["split"]["method"] == "official"
    assert cfg.dataset("southbuilding")["split"]["method"] == "random"


def test_defaults_filled_and_overrides_merge(shipped):
    shipped["datasets"]["synthetic"]["overrides"] = {"synthetic": {"n_train": 10}}
    cfg = load_config(shipped, base_dir=REPO)
    p = cfg.params("synthetic")
    assert p["synthetic"]["n_train"] == 10
    assert p["synthetic"]["n_query"] == 18  # default kept
    assert cfg.params("herzjesu25")["synthetic"]["n_train"] == 72  # other datasets unaffected
    assert p["ingest"]["link_images"] is True


@pytest.mark.parametrize(
    ("mutate", "needle"),
    [
        (lambda c: c.update(sed=1), "unknown key <top level>.sed"),
        (lambda c: c["datasets"]["herzjesu25"].update(fromat="x"), "datasets.herzjesu25.fromat"),
        (lambda c: c["datasets"]["herzjesu25"].update(format="laz"), "datasets.herzjesu25.format"),
        (lambda c: c.update(seed="zero"), "seed"),
        (
            lambda c: c["datasets"]["templering"]["split"].update(step="5"),
            "datasets.templering.split.step",
        ),
        (
            lambda c: c["datasets"]["synthetic"].update(overrides={"synthetic": {"n_trian": 3}}),
            "datasets.synthetic.overrides.synthetic",
        ),
        (
            lambda c: c["datasets"]["synthetic"].update(overrides={"synthetic": {"width": "wide"}}),
            "datasets.synthetic.overrides.synthetic.width",
        ),
        (
            lambda c: c["datasets"]["heads"]["source"].update(generate=True),
            "datasets.heads.source: give path, download (or both), or generate",
        ),
        (
            lambda c: c["datasets"]["synthetic"]["source"].update(path="x"),
            "datasets.synthetic.source: give path, download (or both), or generate",
        ),
        (
            lambda c: c["datasets"]["heads"]["source"]["download"][0].update(sha256="abc"),
            "datasets.heads.source.download.0.sha256",
        ),
        (
            lambda c: c["datasets"]["herzjesu25"].update(
                overrides={"localize": {"sift_first_octave": 3}}
            ),
            "datasets.herzjesu25.overrides.localize.sift_first_octave",
        ),
        (lambda c: c.update(targets=["nosuch"]), "nosuch"),
        (lambda c: c["datasets"].update({"Bad-Name": {}}), "Bad-Name"),
    ],
)
def test_bad_config_names_the_key(shipped, mutate, needle):
    bad = copy.deepcopy(shipped)
    mutate(bad)
    with pytest.raises(ConfigError) as err:
        load_config(bad, base_dir=REPO)
    assert needle in str(err.value)


def test_missing_local_path_is_reported(shipped, tmp_path):
    shipped["data_root"] = str(tmp_path / "nowhere")
    del shipped["datasets"]["herzjesu25"]["source"]["download"]  # a local folder only
    cfg = load_config(shipped, base_dir=REPO)
    problem = missing_source(cfg, "herzjesu25")
    assert problem is not None
    assert str(tmp_path / "nowhere" / "strecha" / "Herz-Jesus-P25") in problem
    assert missing_source(cfg, "synthetic") is None


@pytest.mark.parametrize(
    ("name", "local", "archive"),
    [
        ("herzjesu25", "strecha/Herz-Jesus-P25", "SfM_quality_evaluation.zip"),
        ("templering", "middlebury/templeRing", "templeRing.zip"),
    ],
)
def test_real_scenes_use_the_local_copy_else_their_public_download(shipped, tmp_path, name,
                                                                   local, archive):  # fmt: skip
    """herzjesu25 and templering read data_root's folder where it exists (as ../shared/data
    here) and otherwise download their public archive (a fresh clone)."""
    shipped["data_root"] = str(tmp_path / "nowhere")
    cfg = load_config(shipped, base_dir=REPO)
    assert cfg.source_kind(name) == "download"
    (item,) = cfg.downloads(name)
    assert item["url"].startswith("https://") and item["filename"] == archive
    root = cfg.dataset(name)["source"]["root"]
    assert root != "."
    assert cfg.dataset_root(name) == Path("resources") / name / "extracted" / root
    assert missing_source(cfg, name) is None  # nothing local is needed
    (tmp_path / "data" / local).mkdir(parents=True)
    shipped["data_root"] = str(tmp_path / "data")
    cfg = load_config(shipped, base_dir=REPO)
    assert cfg.source_kind(name) == "path"
    assert cfg.dataset_root(name) == tmp_path / "data" / local  # the folder itself, not root
    assert missing_source(cfg, name) is None


def test_data_root_relative_to_base(shipped, tmp_path):
    shipped["data_root"] = "data"
    cfg = load_config(shipped, base_dir=tmp_path)
    assert cfg.source_path("templering") == tmp_path / "data" / "middlebury" / "templeRing"
    shipped["datasets"]["templering"]["source"]["path"] = str(tmp_path / "abs")
    cfg = load_config(shipped, base_dir=tmp_path)
    assert cfg.source_path("templering") == tmp_path / "abs"


def _web(shipped: dict, downloads: list[dict]) -> dict:
    """The shipped configuration plus a download dataset ``web`` with ``downloads``."""
    cfg = copy.deepcopy(shipped)
    cfg["datasets"]["web"] = {"format": "folder", "source": {"download": downloads}}
    return cfg


def test_urls_with_the_same_file_name_get_unique_filenames(shipped, server, tmp_path):
    from descloc.datasets.fetch import download

    root, base = server
    for sub in ("a", "b"):
        (root / sub).mkdir()
        with zipfile.ZipFile(root / sub / "data.zip", "w") as zf:
            zf.writestr(f"{sub}/x.txt", sub)
    urls = [f"{base}/a/data.zip", f"{base}/b/data.zip?download=1", f"{base}/data.tar.gz"]
    cfg = load_config(_web(shipped, [{"url": u} for u in urls]), base_dir=REPO)

    names = [d["filename"] for d in cfg.downloads("web")]
    assert len(set(names)) == 3
    assert names[0] == "data.zip" and names[2] == "data.tar.gz"
    assert re.fullmatch(r"data-[0-9a-f]{8}\.zip", names[1])  # the archive suffix is kept
    assert [d["filename"] for d in cfg.downloads("web")] == names  # deterministic
    assert [d["url"] for d in cfg.downloads("web")] == urls

    for item in cfg.downloads("web")[:2]:  # both archives are fetched, neither overwritten
        download(item["url"], tmp_path / item["filename"], progress=False)
    for sub, name in zip(("a", "b"), names[:2], strict=True):
        with zipfile.ZipFile(tmp_path / name) as zf:
            assert zf.namelist() == [f"{sub}/x.txt"]


def test_derived_name_never_takes_an_explicit_filename(shipped):
    downloads = [
        {"url": "https://example.org/one/a.zip"},
        {"url": "https://x/b", "filename": "a.zip"},
    ]
    cfg = load_config(_web(shipped, downloads), base_dir=REPO)
    first, second = (d["filename"] for d in cfg.downloads("web"))
    assert second == "a.zip"
    assert first != "a.zip" and first.startswith("a-") and first.endswith(".zip")


def test_explicit_duplicate_filenames_are_refused(shipped):
    downloads = [
        {"url": "https://example.org/1", "filename": "data.zip"},
        {"url": "https://example.org/2", "filename": "data.zip"},
    ]
    with pytest.raises(ConfigError) as err:
        load_config(_web(shipped, downloads), base_dir=REPO)
    msg = str(err.value)
    assert "datasets.web.source.download.1.filename" in msg and "data.zip" in msg


@pytest.mark.parametrize("filename", ["..", ".", "", ".hidden.zip", "a/b.zip", "a\\b.zip", "a\0"])
def test_bad_explicit_filename_is_refused(shipped, filename):
    downloads = [{"url": "https://example.org/data.zip", "filename": filename}]
    with pytest.raises(ConfigError) as err:
        load_config(_web(shipped, downloads), base_dir=REPO)
    assert "datasets.web.source.download.0.filename" in str(err.value)


@pytest.mark.parametrize(
    "url",
    [
        "https://example.org/files/..",
        "https://example.org/files/../",
        "https://example.org/.",
        "https://example.org",
        "https://example.org/",
        "https://example.org/?file=data.zip",
        "https://example.org/.data.zip",
        "https://example.org/a\\b.zip",
    ],
)
def test_url_without_a_usable_file_name_is_refused(shipped, url):
    downloads = [{"url": "https://example.org/ok.zip"}, {"url": url}]
    with pytest.raises(ConfigError) as err:
        load_config(_web(shipped, downloads), base_dir=REPO)
    msg = str(err.value)
    assert "datasets.web.source.download.1" in msg and "filename" in msg


def test_the_two_dense_rules_split_the_dense_section(shipped):
    """dense_mvs and dense_map each get only the keys of section dense they read (a change of
    the others does not re-run them); together they are the whole section."""
    from descloc.mvs.dense import dense_options
    from descloc.pointcloud.map_cloud import map_options
    from descloc.rule_params import DENSE_MAP_KEYS, DENSE_MVS_KEYS

    cfg = load_config(shipped, base_dir=REPO)
    section = cfg.params("synthetic")["dense"]
    assert set(DENSE_MVS_KEYS) | set(DENSE_MAP_KEYS) == set(section)
    assert not set(DENSE_MVS_KEYS) & set(DENSE_MAP_KEYS)
    p = cfg.params("synthetic")
    dense_options(
        {"dense": {k: section[k] for k in DENSE_MVS_KEYS}, "deterministic": True}, threads=1
    )
    map_options({"dense": {k: section[k] for k in DENSE_MAP_KEYS}})
    assert p["deterministic"] is False  # the default: multi-threaded, not bit-repeatable


def test_source_listing_sees_photos_added_not_new_mtimes(tmp_path):
    """A local folder's listing (rule ingest's params.listing) changes when a file is added,
    removed or resized, not when only modification times change; downloaded and generated
    datasets have none (their folders are rule outputs)."""
    photos = tmp_path / "photos"
    (photos / "sub").mkdir(parents=True)
    for name in ("a.jpg", "sub/b.jpg"):
        (photos / name).write_bytes(b"x" * 10)
    raw = {"data_root": str(tmp_path), "targets": ["mine"], "datasets": {
        "mine": {"format": "folder", "source": {"path": "photos"}},
        "web": {"format": "cambridge", "source": {"download": [{"url": "http://h/x.zip"}]}},
    }}  # fmt: skip
    cfg = load_config(raw, base_dir=tmp_path)
    first = cfg.source_listing("mine")
    assert len(first) == 64 and cfg.source_listing("web") == ""
    os.utime(photos / "a.jpg", (1, 1))
    assert cfg.source_listing("mine") == first
    (photos / "sub" / "c.jpg").write_bytes(b"y")
    second = cfg.source_listing("mine")
    assert second != first
    (photos / "sub" / "c.jpg").write_bytes(b"yy")
    assert cfg.source_listing("mine") not in (first, second)
    (photos / "sub" / "c.jpg").unlink()
    assert cfg.source_listing("mine") == first


NAN, INF = yaml.safe_load(".nan"), yaml.safe_load(".inf")  # as a YAML file gives them


def _set(cfg: dict, dotted: str, value) -> None:
    """``cfg[a][b][c] = value`` for ``dotted`` "a.b.c", making the mappings on the way."""
    *path, last = dotted.split(".")
    for key in path:
        cfg = cfg.setdefault(key, {})
    cfg[last] = value


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("params.localize.pose.min_inlier_ratio", NAN),  # passes minimum/maximum
        ("datasets.synthetic.overrides.localize.pose.min_coverage", NAN),
        ("datasets.herzjesu25.overrides.align.scan_min_fitness", NAN),
        ("params.align.scan_max_ambiguity", NAN),
        ("params.resources.ingest.mem_mb_per_image", INF),  # no maximum
        ("datasets.templering.overrides.refine.splat_scale", -INF),
        ("params.align.max_error", INF),
        ("datasets.templering.split.fraction", NAN),
    ],
)
def test_a_number_that_is_not_finite_is_refused_naming_its_key(shipped, key, value):
    """.nan passes every minimum and maximum of the schema and .inf every minimum: each is
    refused when the configuration is loaded, in params and in every dataset's overrides."""
    _set(shipped, key, value)
    with pytest.raises(ConfigError) as err:
        load_config(shipped, base_dir=REPO)
    msg = str(err.value)
    assert f"{key}: {value} is not a finite number" in msg, msg
    assert "\n" not in msg


def test_a_non_finite_number_in_a_list_is_refused_naming_its_index(shipped):
    start = {"scale": 1.0, "rotation_wxyz": [1.0, 0.0, NAN, 0.0], "translation": [0, 0, 0]}
    shipped["params"] = {"align": {"scan_initial": start}}
    with pytest.raises(ConfigError) as err:
        load_config(shipped, base_dir=REPO)
    assert "params.align.scan_initial.rotation_wxyz.2: nan is not a finite number" in str(err.value)


@pytest.mark.parametrize(
    ("where", "scan_initial", "needle"),
    [
        (
            "params",
            {"scale": 1.0, "rotation_wxyz": [1, 0, 0, 0], "translation": [0, 0, 0], "sclae": 2},
            "unknown key params.align.scan_initial.sclae (known keys: model_points, "
            "rotation_wxyz, scale, scan_points, translation)",
        ),
        (
            "datasets.herzjesu25.overrides",
            {"model_point": [[0, 0, 0]] * 3, "scan_points": [[0, 0, 0]] * 3},
            "unknown key datasets.herzjesu25.overrides.align.scan_initial.model_point",
        ),
        (
            "params",
            {"scale": 1.0, "rotation_wxyz": [1, 0, 0, 0]},
            "params.align.scan_initial: give scale, rotation_wxyz and translation, or "
            "model_points and scan_points",
        ),
        (
            "params",
            {"scale": 1.0, "rotation_wxyz": [1, 0, 0], "translation": [0, 0, 0]},
            "params.align.scan_initial.rotation_wxyz",
        ),
        (
            "params",
            {"scale": -1.0, "rotation_wxyz": [1, 0, 0, 0], "translation": [0, 0, 0]},
            "params.align.scan_initial.scale",
        ),
        (
            "params",
            {"model_points": [[0, 0, 0], [1, 0, 0]], "scan_points": [[0, 0, 0], [1, 0, 0]]},
            "params.align.scan_initial.model_points",
        ),
    ],
)
def test_a_bad_scan_initial_is_refused_at_parse_time(shipped, where, scan_initial, needle):
    """Not after SfM and MVS, when rule align_scan reads it."""
    _set(shipped, f"{where}.align.scan_initial", scan_initial)
    with pytest.raises(ConfigError) as err:
        load_config(shipped, base_dir=REPO)
    assert needle in str(err.value)


@pytest.mark.parametrize(
    "scan_initial",
    [
        None,
        {"scale": 2.5, "rotation_wxyz": [1, 0, 0, 0], "translation": [0.5, 0, -1]},
        {"model_points": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "scan_points": [[0, 0, 0], [2, 0, 0],
                                                                             [0, 2, 0]]},
    ],
)  # fmt: skip
def test_either_form_of_scan_initial_is_accepted(shipped, scan_initial):
    _set(shipped, "datasets.herzjesu25.overrides.align.scan_initial", scan_initial)
    cfg = load_config(shipped, base_dir=REPO)
    assert cfg.params("herzjesu25")["align"]["scan_initial"] == scan_initial


def test_a_negative_seed_is_refused_by_the_schema(shipped):
    shipped["seed"] = -1
    with pytest.raises(ConfigError) as err:
        load_config(shipped, base_dir=REPO)
    assert "seed: -1 is less than the minimum of 0" in str(err.value)


@pytest.mark.parametrize("root", ["..", "../x", "a/../../x", "/abs/data", "./../x"])
@pytest.mark.parametrize("name", ["shopfacade", "templering"])  # a download; a local folder too
def test_a_source_root_that_leaves_the_dataset_folder_is_refused(shipped, name, root):
    shipped["datasets"][name]["source"]["root"] = root
    with pytest.raises(ConfigError) as err:
        load_config(shipped, base_dir=REPO)
    assert f"datasets.{name}.source.root: {root!r} leaves" in str(err.value)


@pytest.mark.parametrize("root", [".", "sub", "a/b/", "a/../b", "./x"])
def test_a_source_root_inside_the_dataset_folder_is_accepted(shipped, root):
    shipped["datasets"]["shopfacade"]["source"]["root"] = root
    cfg = load_config(shipped, base_dir=REPO)
    assert cfg.dataset_root("shopfacade") == Path("resources/shopfacade/extracted") / root


def test_the_old_name_of_a_renamed_section_is_read_with_a_warning(shipped):
    """`pairs` is now `train_pairs` (the rule's, the step's and the module's name): a config
    that still says `pairs`, in params or in a dataset's overrides, gets its values and a
    warning naming where; one that says both is refused."""
    cfg = copy.deepcopy(shipped)
    cfg.setdefault("params", {})["pairs"] = {"alpha": 2.5}
    cfg["datasets"]["synthetic"].setdefault("overrides", {})["pairs"] = {"beta": 40.0}
    with pytest.warns(FutureWarning) as caught:
        loaded = load_config(cfg, base_dir=REPO)
    said = sorted(str(w.message).split(": ", 1)[1] for w in caught)
    assert said == [
        "datasets.synthetic.overrides.pairs is deprecated: the section is now "
        "datasets.synthetic.overrides.train_pairs (the old name is read until the next release)",
        "params.pairs is deprecated: the section is now params.train_pairs (the old name is "
        "read until the next release)",
    ]
    assert loaded.params("synthetic")["train_pairs"]["alpha"] == 2.5
    assert loaded.params("synthetic")["train_pairs"]["beta"] == 40.0
    assert loaded.params("templering")["train_pairs"]["beta"] == 50.0  # the default
    assert "pairs" not in loaded.params("synthetic")
    both = copy.deepcopy(shipped)
    both.setdefault("params", {})["pairs"] = {"alpha": 2.5}
    both["params"]["train_pairs"] = {"alpha": 3.0}
    with pytest.raises(ConfigError, match=r"params: both 'pairs' and 'train_pairs'"):
        load_config(both, base_dir=REPO)


def test_a_config_with_the_new_names_loads_without_a_warning(shipped, recwarn):
    load_config(copy.deepcopy(shipped), base_dir=REPO)
    assert not [w for w in recwarn if issubclass(w.category, FutureWarning)]


def test_observation_points_need_the_observation_shortlist(shipped):
    """localize.keypoint_positions observations reads the observation shortlist's points: a
    dataset that trains the CCA shortlist with it is refused at parse time, naming both keys;
    with the paper's points (cloud) the CCA shortlist loads."""
    shipped["datasets"]["templering"]["overrides"] = {"matcher": {"shortlist": "cca"}}
    with pytest.raises(ConfigError) as err:
        load_config(shipped, base_dir=REPO)
    msg = str(err.value)
    assert "datasets.templering" in msg and "matcher.shortlist observations, not cca" in msg
    shipped["datasets"]["templering"]["overrides"]["localize"] = {"keypoint_positions": "cloud"}
    cfg = load_config(shipped, base_dir=REPO)
    assert cfg.params("templering")["matcher"]["shortlist"] == "cca"
