"""Configuration validation: defaults, overrides, and errors that name the key."""

from __future__ import annotations

import copy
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
            lambda c: c["datasets"]["heads"]["source"].update(path="x"),
            "datasets.heads.source: give exactly one of",
        ),
        (
            lambda c: c["datasets"]["heads"]["source"]["download"][0].update(sha256="abc"),
            "datasets.heads.source.download.0.sha256",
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
    cfg = load_config(shipped, base_dir=REPO)
    problem = missing_source(cfg, "herzjesu25")
    assert problem is not None
    assert str(tmp_path / "nowhere" / "strecha" / "Herz-Jesus-P25") in problem
    assert missing_source(cfg, "synthetic") is None


def test_data_root_relative_to_base(shipped, tmp_path):
    shipped["data_root"] = "data"
    cfg = load_config(shipped, base_dir=tmp_path)
    assert cfg.source_path("templering") == tmp_path / "data" / "middlebury" / "templeRing"
    shipped["datasets"]["templering"]["source"]["path"] = str(tmp_path / "abs")
    cfg = load_config(shipped, base_dir=tmp_path)
    assert cfg.source_path("templering") == tmp_path / "abs"
