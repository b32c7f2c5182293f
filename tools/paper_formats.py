"""The paper's dataset entries end to end, offline: a scene of this workflow exported in each
entry's real archive format, served on 127.0.0.1 and run through the unchanged entry.

For each format (cambridge -> ``shopfacade``, 7scenes -> ``heads``, colmap ->
``southbuilding``, bundler -> ``notredame``) this script

1. exports the normalised dataset ``results/SOURCE/dataset`` (a synthetic scene the workflow
   has rendered, default ``synthetic_ci``) as that entry's download archive, with the entry's
   ``source.root`` as top folder, its file name and its frame stride
   (:mod:`descloc.datasets.export_formats`);
2. serves the archive from a local HTTP server on 127.0.0.1 (an ephemeral port) and writes a
   config that overrides only the entry's ``source.download`` (URL and sha256): the download
   rule fetches it and checks its SHA-256, extraction, ingestion and every later rule run as
   for the real archive;
3. runs ``snakemake -- results/ENTRY/table.csv`` with ``config/datasets.yaml``, that config
   and a parameter layer ``params:`` equal to the source entry's ``overrides`` (minus the
   scene's own ``synthetic`` options: for ``synthetic_ci``, 4096 SIFT features and
   ``deterministic: true``), so that the two runs differ in nothing but the format;
4. compares ``results/ENTRY/errors.csv`` with the errors of the same scene run through the
   synthetic format: ``results/SOURCE`` where the entry's split is official (cambridge,
   7scenes) and its own ``overrides`` are already the source's; else a synthetic-format
   entry run here, the source with the paper entry's split (``SOURCE_<method>``: colmap and
   bundler have no official split and the entries draw theirs at random; the names are kept,
   so the draw picks the same images) and the paper entry's overrides laid on the source's
   (``..._ENTRY``: e.g. the Cambridge entries' image pairs).

It prints, per format and method, the registered queries and the median errors of both runs
and the largest difference over the queries (the names mapped through the export's
``names.csv``), writes them to ``WORK/comparison.csv``, and with ``--max-difference`` exits
non-zero when a difference exceeds it or a query registers in one run only.

    python tools/paper_formats.py --formats cambridge --max-difference 0
    python tools/paper_formats.py --formats 7scenes colmap bundler
    python tools/paper_formats.py --formats cambridge --source shop_sized \\
        --source-config config/scale.yaml --no-reference --also results/paper/table3.csv

With ``--no-reference`` the source is only rendered and ingested (its dataset, not its run)
and nothing is compared: the run of the entry is then the measurement (docs/performance.md,
"The paper's datasets at their size"). ``--also`` adds targets of the entry's run.
"""

from __future__ import annotations

import argparse
import copy
import functools
import http.server
import subprocess
import sys
import threading
from pathlib import Path
from urllib.parse import urlparse

import pandas as pd
import yaml

from descloc.config import merge
from descloc.datasets.export_formats import export_dataset
from descloc.evaluation.metrics import position_error_column, position_error_unit

ROOT = Path(__file__).resolve().parents[1]
ENTRIES = {"cambridge": "shopfacade", "7scenes": "heads", "colmap": "southbuilding",
           "bundler": "notredame"}  # fmt: skip


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002
        print(f"  server: {format % args}", flush=True)


def serve(directory: Path) -> http.server.ThreadingHTTPServer:
    """An HTTP server for ``directory`` on 127.0.0.1 (an ephemeral port), in a thread."""
    handler = functools.partial(_QuietHandler, directory=str(directory))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def snakemake(configs: list[Path], target: str | list[str], cores: int) -> None:
    targets = [target] if isinstance(target, str) else target
    cmd = [sys.executable, "-m", "snakemake", "--cores", str(cores), "--rerun-incomplete",
           "--configfile", str(ROOT / "config" / "datasets.yaml"), *map(str, configs),
           "--", *targets]  # fmt: skip
    print("  $ snakemake " + " ".join(cmd[3:]), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def write_yaml(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def reference_entry(
    source_name: str, source: dict, entry: str, spec: dict
) -> tuple[str, dict | None]:
    """The synthetic-format run the paper ``entry`` (its config ``spec``) is compared with:
    ``source_name`` itself (and None) where the entry's split is official and its own
    ``overrides`` are already the source's; else a new entry, named after what it takes from
    the paper entry, and its config: the source with the entry's split and the entry's
    overrides laid on the source's (the paper entry's run has the source's as ``params``)."""
    own = spec.get("overrides", {})
    method = spec.get("split", {}).get("method", "official")
    source_overrides = source.get("overrides", {})
    overrides = merge(source_overrides, own)
    same_settings = overrides == source_overrides
    if method == "official" and same_settings:
        return source_name, None
    name, takes = source_name, []
    if method != "official":
        name, takes = f"{name}_{method}", [f"{entry}'s split"]
    if not same_settings:
        name, takes = f"{name}_{entry}", [*takes, f"{entry}'s settings"]
    ref = copy.deepcopy(source)
    ref["split"] = copy.deepcopy(spec.get("split", ref.get("split", {})))
    ref["overrides"] = overrides
    ref["description"] = f"{source_name} with {' and '.join(takes)} (paper_formats)"
    return name, ref


def compare(
    fmt: str, entry: str, reference: str, got: pd.DataFrame, want: pd.DataFrame,
    names: pd.DataFrame,
) -> pd.DataFrame:  # fmt: skip
    """Per method: registered and median errors of both runs (``got``: the entry's
    errors.csv, ``want``: the reference's), largest differences over the queries; the entry's
    image names mapped back through the export's ``names``. The reference is in metres; the
    export keeps the scene's frame, so an entry in "model units" (colmap, bundler) is in the
    same metres, and each position column is read under its own unit's name."""
    if position_error_unit(want.columns) != "m":
        raise SystemExit(f"paper_formats: the reference {reference} is not in metres")
    got, want = (
        e.rename(columns={position_error_column(position_error_unit(e.columns)): "position"})
        for e in (got, want)
    )
    original = dict(zip(names.exported, names.image, strict=True))
    unknown = sorted(set(got.image) - set(original))
    if unknown:
        raise SystemExit(f"paper_formats: {entry} has queries not in names.csv: {unknown[:3]}")
    got["image"] = got.image.map(original)
    keys = ["method", "image"]
    if set(map(tuple, got[keys].values)) != set(map(tuple, want[keys].values)):
        raise SystemExit(f"paper_formats: {entry} and {reference} localized different queries")
    both = want.merge(got, on=keys, suffixes=("_ref", ""))
    rows = []
    for method, g in both.groupby("method", sort=False):
        reg, reg_ref = g.registered.astype(bool), g.registered_ref.astype(bool)
        ok = reg & reg_ref
        rows.append({
            "format": fmt, "entry": entry, "reference": reference, "method": method,
            "queries": len(g), "registered": int(reg.sum()), "registered_ref": int(reg_ref.sum()),
            "registered_differs": int((reg != reg_ref).sum()),
            "median_position_error_m": g.position[reg].median(),
            "median_position_error_ref_m": g.position_ref[reg_ref].median(),
            "max_position_difference_m": (g.position - g.position_ref)[ok].abs().max(),
            "median_rotation_error_deg": g.rotation_error_deg[reg].median(),
            "median_rotation_error_ref_deg": g.rotation_error_deg_ref[reg_ref].median(),
            "max_rotation_difference_deg":
                (g.rotation_error_deg - g.rotation_error_deg_ref)[ok].abs().max(),
        })  # fmt: skip
    return pd.DataFrame(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--formats", nargs="+", choices=sorted(ENTRIES), default=sorted(ENTRIES))
    ap.add_argument("--source", default="synthetic_ci", help="the synthetic-format entry exported")
    ap.add_argument("--source-config", type=Path, default=ROOT / "config" / "ci.yaml",
                    help="the config that defines --source (default config/ci.yaml)")  # fmt: skip
    ap.add_argument("--work", type=Path, default=ROOT / "resources" / "paper_formats")
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument(
        "--no-reference",
        action="store_true",
        help="only ingest the source (no run of it) and compare nothing",
    )
    ap.add_argument("--also", nargs="*", default=[], help="more targets of the entry's run")
    ap.add_argument("--max-difference", type=float, default=None,
                    help="fail if a query's error differs by more (metres, degrees)")  # fmt: skip
    args = ap.parse_args()

    base = yaml.safe_load((ROOT / "config" / "datasets.yaml").read_text())
    extra = yaml.safe_load(args.source_config.read_text())
    source = extra["datasets"][args.source]
    layer = {"params": {k: v for k, v in source.get("overrides", {}).items() if k != "synthetic"}}
    args.work.mkdir(parents=True, exist_ok=True)
    params_cfg = write_yaml(args.work / "params.yaml", layer)
    print(f"== {args.source}: the scene in the synthetic format", flush=True)
    what = "dataset/dataset.json" if args.no_reference else "table.csv"
    snakemake([args.source_config], f"results/{args.source}/{what}", args.cores)
    tables = []
    for fmt in args.formats:
        entry = ENTRIES[fmt]
        spec = base["datasets"][entry]
        (item,) = spec["source"]["download"]
        filename = Path(urlparse(item["url"]).path).name
        stride = spec.get("split", {}).get("stride", {})
        if len(set(stride.values())) > 1:
            raise SystemExit(f"paper_formats: {entry} strides train and query differently")
        out = args.work / fmt
        print(f"== {fmt}: {args.source} exported as {entry}'s {filename}", flush=True)
        res = export_dataset(
            ROOT / "results" / args.source / "dataset", out, fmt,
            root=spec["source"]["root"], stride=next(iter(stride.values()), 1),
        )  # fmt: skip
        if res.archive.name != filename:
            res.archive.rename(out / filename)
        server = serve(out)
        try:
            url = f"http://127.0.0.1:{server.server_address[1]}/{filename}"
            url_cfg = write_yaml(args.work / f"{entry}-url.yaml", {
                "datasets": {entry: {"source": {"download": [{"url": url, "sha256": res.sha256}]}}}
            })  # fmt: skip
            targets = [f"results/{entry}/table.csv", *args.also]
            snakemake([url_cfg, params_cfg], targets, args.cores)
        finally:
            server.shutdown()
        if args.no_reference:
            continue
        reference, ref_spec = reference_entry(args.source, source, entry, spec)
        if ref_spec is not None:
            ref_cfg = write_yaml(
                args.work / f"{reference}.yaml", {"datasets": {reference: ref_spec}}
            )
            print(f"== {reference}: {ref_spec['description']}", flush=True)
            snakemake([ref_cfg], f"results/{reference}/table.csv", args.cores)
        errors = [pd.read_csv(ROOT / "results" / d / "errors.csv") for d in (entry, reference)]
        tables.append(compare(fmt, entry, reference, *errors, pd.read_csv(res.names_csv)))
    if not tables:
        return 0
    table = pd.concat(tables, ignore_index=True)
    table.to_csv(args.work / "comparison.csv", index=False)
    print(table.to_string(index=False), flush=True)
    if args.max_difference is not None:
        worst = table[["max_position_difference_m", "max_rotation_difference_deg"]].max().max()
        if table.registered_differs.any() or worst > args.max_difference:
            print(
                f"paper_formats: FAILED, largest difference {worst:.3g} (allowed "
                f"{args.max_difference:g}) or a query registered in one run only"
            )
            return 1
        print(f"paper_formats: every format within {args.max_difference:g} of the reference")
    return 0


if __name__ == "__main__":
    sys.exit(main())
