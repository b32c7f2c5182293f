"""tools/paper_formats.py: the comparison of a paper entry's errors with the synthetic-format
run of the same scene, and its local HTTP server (the end-to-end run is CI's: .ci/run)."""

from __future__ import annotations

import importlib.util
import urllib.request

import pandas as pd
import pytest
from fixtures.workflow_helpers import REPO

from descloc.evaluation.metrics import position_error_column

spec = importlib.util.spec_from_file_location("paper_formats", REPO / "tools" / "paper_formats.py")
paper_formats = importlib.util.module_from_spec(spec)
spec.loader.exec_module(paper_formats)


def _errors(names: list[str], pos: list[float], reg: list[bool], unit: str = "m") -> pd.DataFrame:
    """errors.csv's rows of a dataset in ``unit``."""
    rot = [10 * p for p in pos]
    return pd.DataFrame({"method": "descriptor_matcher", "image": names, "registered": reg,
                         position_error_column(unit): pos, "rotation_error_deg": rot})  # fmt: skip


NAMES = pd.DataFrame({"image": ["query/0000.jpg", "query/0001.jpg", "train/0000.jpg"],
                      "exported": ["seq1/frame00001.jpg", "seq1/frame00002.jpg",
                                   "seq2/frame00001.jpg"],
                      "split": ["query", "query", "train"]})  # fmt: skip


def test_compare_maps_the_exported_names_back_and_measures_the_differences():
    want = _errors(["query/0000.jpg", "query/0001.jpg"], [0.10, 0.20], [True, True])
    # the exported run lists its queries in another order, under the format's names
    got = _errors(["seq1/frame00002.jpg", "seq1/frame00001.jpg"], [0.23, 0.10], [True, True])
    (row,) = paper_formats.compare("cambridge", "shopfacade", "synthetic_ci", got, want,
                                   NAMES).to_dict("records")  # fmt: skip
    assert row["max_position_difference_m"] == pytest.approx(0.03)
    assert row["max_rotation_difference_deg"] == pytest.approx(0.3)
    assert row["median_position_error_m"] == pytest.approx(0.165)
    assert row["registered"] == row["registered_ref"] == 2 and row["registered_differs"] == 0
    same = paper_formats.compare("cambridge", "shopfacade", "synthetic_ci",
                                 _errors(["seq1/frame00001.jpg", "seq1/frame00002.jpg"],
                                         [0.10, 0.20], [True, True]), want, NAMES)  # fmt: skip
    assert same.max_position_difference_m.item() == 0.0


def test_compare_counts_a_query_registered_in_one_run_only():
    want = _errors(["query/0000.jpg", "query/0001.jpg"], [0.10, 0.20], [True, True])
    got = _errors(["seq1/frame00001.jpg", "seq1/frame00002.jpg"], [0.10, float("nan")],
                  [True, False])  # fmt: skip
    row = paper_formats.compare("cambridge", "shopfacade", "s", got, want, NAMES).iloc[0]
    assert row.registered_differs == 1 and row.registered == 1


def test_compare_reads_a_model_units_entry_against_the_metric_reference():
    """colmap and bundler entries are in "model units" (the export keeps the scene's metres):
    their errors.csv's column says so, and the comparison reads each under its own name."""
    want = _errors(["query/0000.jpg", "query/0001.jpg"], [0.10, 0.20], [True, True])
    got = _errors(["seq1/frame00001.jpg", "seq1/frame00002.jpg"], [0.10, 0.25], [True, True],
                  unit="model units")  # fmt: skip
    row = paper_formats.compare("colmap", "southbuilding", "s", got, want, NAMES).iloc[0]
    assert row.max_position_difference_m == pytest.approx(0.05)
    with pytest.raises(SystemExit, match="not in metres"):
        paper_formats.compare("colmap", "southbuilding", "s", want, got, NAMES)


def test_compare_refuses_different_query_sets():
    want = _errors(["query/0000.jpg", "query/0001.jpg"], [0.10, 0.20], [True, True])
    got = _errors(["seq1/frame00001.jpg"], [0.10], [True])
    with pytest.raises(SystemExit, match="different queries"):
        paper_formats.compare("cambridge", "shopfacade", "s", got, want, NAMES)
    with pytest.raises(SystemExit, match="not in names.csv"):
        paper_formats.compare("cambridge", "shopfacade", "s",
                              _errors(["seq9/x.jpg"], [0.1], [True]), want, NAMES)  # fmt: skip


def test_the_server_serves_the_folder_on_localhost(tmp_path):
    (tmp_path / "ShopFacade.zip").write_bytes(b"PK\x05\x06" + bytes(18))
    server = paper_formats.serve(tmp_path)
    try:
        host, port = server.server_address[:2]
        assert host == "127.0.0.1"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/ShopFacade.zip") as r:
            assert r.read() == (tmp_path / "ShopFacade.zip").read_bytes()
    finally:
        server.shutdown()


def test_the_reference_takes_what_the_entry_sets_beyond_the_source():
    """The synthetic-format run is the source itself while the entry adds nothing to it, and
    otherwise a new entry with the paper entry's split and its overrides on the source's."""
    sparse = {"max_num_features": 4096, "matcher": "auto"}
    source = {"format": "synthetic", "split": {"method": "official"},
              "overrides": {"synthetic": {"n_train": 12}, "sparse": sparse}}  # fmt: skip
    plain = {"format": "cambridge", "split": {"method": "official"}}
    assert paper_formats.reference_entry("mini", source, "shopfacade", plain) == ("mini", None)
    already = {**plain, "overrides": {"sparse": {"matcher": "auto"}}}  # the source's own value
    assert paper_formats.reference_entry("mini", source, "shopfacade", already) == ("mini", None)
    pairs = {**plain, "overrides": {"sparse": {"matcher": "sequential_retrieval"}}}
    name, ref = paper_formats.reference_entry("mini", source, "shopfacade", pairs)
    assert name == "mini_shopfacade"
    assert ref["overrides"]["sparse"] == {"max_num_features": 4096,
                                          "matcher": "sequential_retrieval"}  # fmt: skip
    assert ref["overrides"]["synthetic"] == {"n_train": 12} and ref["format"] == "synthetic"
    assert source["overrides"]["sparse"]["matcher"] == "auto"  # the source is left as it was
    drawn = {"format": "colmap", "split": {"method": "random", "query_fraction": 0.2}}
    name, ref = paper_formats.reference_entry("mini", source, "southbuilding", drawn)
    assert name == "mini_random" and ref["split"] == drawn["split"]
    assert ref["overrides"] == source["overrides"]
    both = {**drawn, "overrides": pairs["overrides"]}
    name, ref = paper_formats.reference_entry("mini", source, "x", both)
    assert name == "mini_random_x" and "x's split and x's settings" in ref["description"]
