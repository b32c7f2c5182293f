"""The method registry (descloc.localization.methods): the shipped methods, what each job of
one reads (files and configuration), the chain a refined method's poses come from, and the
refusals (an unknown name, two of one name, a refiner of no localizer)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from descloc.config import load_config
from descloc.localization import methods
from descloc.localization.localizers import baseline_localize_options, localize_options
from descloc.paths import DatasetPaths

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cfg():
    return load_config(yaml.safe_load((REPO / "config/datasets.yaml").read_text()), base_dir=REPO)


def test_the_shipped_methods_in_the_tables_order() -> None:
    assert methods.names() == [methods.PAPER, methods.REFINED, methods.BASELINE]
    assert methods.localizers() == [methods.PAPER, methods.BASELINE]
    assert methods.refiners() == [methods.REFINED]
    assert [m.name for m in methods.chain(methods.REFINED)] == [methods.PAPER, methods.REFINED]
    assert [m.name for m in methods.chain(methods.BASELINE)] == [methods.BASELINE]
    assert methods.label(methods.REFINED) == "Descriptor-Matcher, refined"
    assert methods.label("train cameras") == "train cameras"  # a plot's other groups
    assert len({methods.style(m).marker for m in methods.names()}) == 3
    with pytest.raises(ValueError, match="Unknown localization method: 'other'"):
        methods.get("other")


def test_each_method_gets_only_its_own_parameters(cfg) -> None:
    """A Descriptor-Matcher setting does not re-run the SfM baseline's chunks, nor the other
    way round (each job's params are only what it reads)."""
    params = cfg.params("synthetic")
    dm = methods.get(methods.PAPER).options(params)
    base = methods.get(methods.BASELINE).options(params)
    assert base["localize"] == {"baseline": params["localize"]["baseline"]}
    assert "baseline" not in dm["localize"] and "chunks" not in dm["localize"]
    sift = {k: params["sparse"][k] for k in ("max_image_size", "max_num_features")}
    assert dm["sparse"] == base["sparse"] == sift
    assert methods.get(methods.REFINED).options(params) == {"refine": params["refine"]}
    assert localize_options(dm, threads=1, seed=0).pair_budget == params["localize"]["pair_budget"]
    # the query SIFT: synthetic's Descriptor-Matcher starts at octave 0, its baseline keeps the
    # sparse stage's extraction (octave -1), and so does every method elsewhere by default
    assert "sift_first_octave" in dm["localize"] and "sift_first_octave" not in base["localize"]
    assert localize_options(dm, threads=1, seed=0).sift.first_octave == 0
    assert baseline_localize_options(base, threads=1, seed=0).sift.first_octave == -1
    other = methods.get(methods.PAPER).options(cfg.params("herzjesu25"))
    assert localize_options(other, threads=1, seed=0).sift.first_octave == -1
    job = methods.job_options(methods.BASELINE, params, dataset="synthetic", seed=7, chunk=1)
    assert job == {"dataset": "synthetic", "method": methods.BASELINE, "seed": 7, "chunk": 1,
                   **base}  # fmt: skip


def test_each_job_reads_its_methods_files_and_the_common_ones(cfg) -> None:
    params = cfg.params("synthetic")
    d = DatasetPaths("synthetic")
    common = {"split": d.split, "cameras": d.cameras, "meta": d.meta, "images": d.images,
              "model": d.model}  # fmt: skip
    f = params["features3d"]
    want = {
        methods.PAPER: {"matcher": d.matcher,
                        "features": d.features3d(f["detector"], f["descriptor"])},
        methods.BASELINE: {"index": d.baseline_index},
        methods.REFINED: {"map": d.map, "map_report": d.map_report,
                          "index": d.baseline_index, "located": d.chunk(methods.PAPER, 3),
                          "located_features": d.chunk_features(methods.PAPER, 3)},
    }  # fmt: skip
    for name, own in want.items():
        got = methods.job_inputs(name, d, params, 3)
        assert got == {k: str(v) for k, v in {**common, **own}.items()}, name
    # with refine.points render the refinement reads the map only, not the SfM points' index
    render = {**params, "refine": {**params["refine"], "points": "render"}}
    assert "index" not in methods.job_inputs(methods.REFINED, d, render, 3)
    # the wildcard form the rules use, and the model in the scan's frame with align.method scan
    scan = {**params, "align": {**params["align"], "method": "scan"}}
    got = methods.job_inputs(methods.REFINED, DatasetPaths("{dataset}"), scan)
    assert got["located"] == "results/{dataset}/localize/descriptor_matcher/chunks/{chunk}.csv"
    assert got["model"] == "results/{dataset}/align/model"


def test_a_dataset_runs_the_refinement_only_where_it_is_switched_on(cfg) -> None:
    params = cfg.params("synthetic")
    assert methods.enabled(params) == methods.names()
    off = {**params, "refine": {**params["refine"], "enabled": False}}
    assert methods.enabled(off) == [methods.PAPER, methods.BASELINE]


def _method(name: str, refines: str | None = None) -> methods.Method:
    return methods.Method(name=name, label=name, files=lambda d, p: {}, what={},
                          options=lambda p: {}, build=lambda f, o, t: None,
                          refines=refines)  # fmt: skip


def test_registering_refuses_a_clash_and_a_refiner_of_no_localizer() -> None:
    with pytest.raises(ValueError, match="two localization methods are named 'sfm_baseline'"):
        methods.register(_method(methods.BASELINE))
    with pytest.raises(ValueError, match="'polish' refines 'nothing', which is not a localizer"):
        methods.register(_method("polish", refines="nothing"))
    with pytest.raises(ValueError, match="which is not a localizer"):
        methods.register(_method("polish", refines=methods.REFINED))  # a refiner's refiner
    assert methods.names() == [methods.PAPER, methods.REFINED, methods.BASELINE]  # none kept
    try:
        methods.register(_method("polish", refines=methods.BASELINE))
        assert methods.refiners() == [methods.REFINED, "polish"]
        assert [m.name for m in methods.chain("polish")] == [methods.BASELINE, "polish"]
    finally:
        methods.unregister("polish")
    assert "polish" not in methods.names()


def test_a_methods_file_may_not_take_a_name_the_chunk_rules_use(cfg) -> None:
    """Rules localize_chunk and refine_chunk pass their inputs and outputs to the step as
    keywords: a method's file named like an output (``query_features``) or a common input
    would collide, so the registry refuses it, naming the method."""
    params = cfg.params("synthetic")
    d = DatasetPaths("synthetic")
    for taken in ("query_features", "model"):
        m = methods.Method(name="clash", label="clash", files=lambda d, p, t=taken: {t: d.map},
                           what={}, options=lambda p: {}, build=lambda f, o, t: None)  # fmt: skip
        methods.register(m)
        try:
            with pytest.raises(ValueError, match=rf"method 'clash' names its files \['{taken}'\]"):
                methods.job_inputs("clash", d, params, 0)
        finally:
            methods.unregister("clash")
