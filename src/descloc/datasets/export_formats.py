"""Export a normalised dataset (``results/{dataset}/dataset``) as the download archive of one of
the paper's dataset formats, in the layout of the real archive, so that the format's reader
(:mod:`descloc.datasets`) and the workflow's extraction (:mod:`descloc.datasets.archives`) can
be run on it and give back the same images, poses, intrinsics and split.

    python -m descloc.datasets.export_formats results/synthetic/dataset OUT --format 7scenes \\
        --stride 10

writes into ``OUT``:

- the archive, named like the real download (``ShopFacade.zip``, ``heads.zip``,
  ``south-building.zip``, ``NotreDame.zip``; ``ROOT.zip`` with ``--root ROOT``), whose single
  top folder is ``ROOT``;
- ``ROOT.zip.sha256``: its SHA-256 (hex digest and a newline), for the ``sha256`` of a
  ``source.download`` entry;
- ``names.csv``: ``image,exported,split``: each image's name in the normalised dataset, the
  name the format's reader gives it, and its split;
- ``queries.txt``: the exported names of the query images, one a line: the formats without an
  official split (colmap, bundler) get the same split back with ``split: {method: list,
  query_list: <this file>}``.

Formats (what the reader of each expects is in its module's docstring):

- ``cambridge`` (Cambridge Landmarks, ``ShopFacade.zip``)::

      ShopFacade/dataset_test.txt, dataset_train.txt   3 header lines, rows path X Y Z W P Q R
      ShopFacade/reconstruction.nvm                     NVM_V3, names with .jpg (the quirk)
      ShopFacade/seqN/frameNNNNN.png                    frames 1-based, 5 digits

  A sequence per (folder of the image, split): the query and the train images never share a
  sequence; sequences are numbered by folder name, queries first within a folder. A PNG
  stays ``.png``, a JPEG becomes ``frameNNNNN.jpg`` (the reader accepts both), bytes copied.
  ``X Y Z`` is the camera centre, ``W P Q R`` the world-to-camera quaternion; the NVM holds
  the same pose and the focal length in pixels of the frames on disk (no ``FixedK``). The
  reader's model is SIMPLE_PINHOLE (f, w/2, h/2): every image needs a pose, and a camera
  with fx != fy, a principal point off the centre or distortion is refused.
- ``7scenes`` (Microsoft 7-Scenes, ``heads.zip``)::

      heads/TestSplit.txt, TrainSplit.txt   lines sequenceN
      heads/seq-XX.zip                      members seq-XX/frame-NNNNNN.{color.png,depth.png,
                                            pose.txt}

  Sequences as for cambridge, numbered from 1. With ``stride`` k, the i-th image of a
  sequence (in name order) is frame k i and frames k i + 1 ... k i + k - 1 are copies of it
  (same colour, depth and pose): the frame stride of :mod:`descloc.datasets.split`
  (``split.stride`` k, every k-th frame of a split in name order) keeps exactly the dataset's
  images, since every sequence holds a multiple of k frames. Pose files are the 4x4
  camera-to-world matrix, tab separated with a tab after each value and three-digit
  exponents like the released files, with 17 significant digits (the released files have 8,
  which would move the poses by about 1e-8). Depth: the dataset's depth map where it has one
  in millimetres (``depth_scale_m`` 0.001; 0 = no depth becomes 65535), else 65535 (invalid)
  everywhere; the reader records 7-Scenes' depth as not registered to the colour image, which
  an exported depth rendered with the colour camera is. The reader gives every frame
  PINHOLE (525, 525, 320, 240) at 640x480: any other camera, or an image without one, is
  refused. A PNG is copied; another image is decoded with Pillow and written as PNG (the
  same pixels as Pillow decodes them, not the same bytes).
- ``colmap`` (``south-building.zip``)::

      south-building/images/NAME             names unchanged, bytes copied
      south-building/sparse/cameras.bin, images.bin, points3D.bin

  A binary model written by pycolmap, in the three files of the released model (pycolmap's
  ``rigs.bin`` and ``frames.bin`` are left out: it reads a model without them), with one
  camera per distinct intrinsics, the posed images registered and no 3D points. An image
  with neither pose nor camera is in ``images/`` only; a pose without a camera or a camera
  without a pose is refused (pycolmap writes no unregistered image).
- ``bundler`` (Photo Tourism, ``NotreDame.zip``)::

      NotreDame/images/NAME        names unchanged, bytes copied
      NotreDame/list.txt           images/NAME 0 f (images/NAME alone: unregistered)
      NotreDame/notredame.out      (ROOT.lower() + .out) # Bundle file v0.3, N 0 points

  Cameras ``f k1 k2``, R, t in Bundler's convention (R_b = D R, t_b = D t, D = diag(1, -1,
  -1)); an image with neither pose nor camera is an unregistered (all zero) camera. The
  reader's model is RADIAL (f, w/2, h/2, k1, k2): fx != fy, a principal point off the
  centre, tangential distortion, or a pose without a camera (or the reverse) is refused.

Cameras are compared with the image size on disk (the cambridge, 7scenes and bundler readers
take it from the file). The archive is deterministic (members in name order with their
folders, fixed timestamps and modes, images and inner archives stored, text deflated) and
written atomically (a temporary file beside it, then renamed). The dataset's
``scanner.ply`` is not part of any of these formats and is not exported.
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import sys
import tempfile
from pathlib import Path

import pandas as pd

from descloc.datasets.export_writers import (
    WRITERS,
    ExportResult,
    read_normalized,
    write_members,
)
from descloc.datasets.fetch import sha256_file
from descloc.errors import InputError
from descloc.utils.io import atomic_path, write_csv, write_text

logger = logging.getLogger(__name__)

# format -> the top folder of the real archive (also its file name, with .zip)
DEFAULT_ROOTS: dict[str, str] = {
    "cambridge": "ShopFacade",
    "7scenes": "heads",
    "colmap": "south-building",
    "bundler": "NotreDame",
}
EXPORT_FORMATS: tuple[str, ...] = tuple(DEFAULT_ROOTS)


def _check_root(root: str) -> str:
    if not root or root in (".", "..") or re.search(r"[/\\\s]", root):
        raise InputError(f"Archive root {root!r}: expected one folder name (no '/', no spaces)")
    return root


def export_dataset(
    dataset_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    fmt: str,
    *,
    root: str | None = None,
    stride: int = 1,
) -> ExportResult:
    """Export the normalised dataset at ``dataset_dir`` into ``out_dir`` as the archive of
    format ``fmt`` (one of :data:`EXPORT_FORMATS`): ``ROOT.zip`` (``root`` defaults to the
    real archive's top folder, :data:`DEFAULT_ROOTS`), ``ROOT.zip.sha256``, ``names.csv`` and
    ``queries.txt`` (module docstring). ``stride`` (7scenes only) puts ``stride - 1`` copies
    after each frame. Everything is checked before anything is written."""
    if fmt not in WRITERS:
        raise InputError(f"Unknown export format {fmt!r} (one of {', '.join(EXPORT_FORMATS)})")
    root = _check_root(root if root is not None else DEFAULT_ROOTS[fmt])
    if int(stride) != stride or stride < 1:
        raise InputError(f"stride must be a positive integer, got {stride!r}")
    if stride != 1 and fmt != "7scenes":
        raise InputError(f"stride applies to the 7scenes format only, not {fmt}")
    data = read_normalized(dataset_dir)
    out = Path(out_dir)
    archive = out / f"{root}.zip"
    if Path(os.path.abspath(archive)).is_relative_to(os.path.abspath(data.root)):
        raise InputError(f"{archive}: the archive must not be written inside {data.root}")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        with tempfile.TemporaryDirectory(prefix=f".{archive.name}.", dir=out) as work:
            members, names = WRITERS[fmt](data, root, int(stride), Path(work))
            with atomic_path(archive) as tmp, open(tmp, "wb") as fh:
                write_members(fh, [(f"{root}/{name}", content) for name, content in members])
    except BaseException:
        if created and not any(out.iterdir()):
            out.rmdir()  # a refused export leaves nothing behind
        raise
    digest = sha256_file(archive)
    split_of = {im.name: im.split for im in data.images}
    table = pd.DataFrame(
        {
            "image": list(names),
            "exported": list(names.values()),
            "split": [split_of[n] for n in names],
        }
    ).sort_values("image", kind="stable")
    names_csv = write_csv(out / "names.csv", table)
    queries = sorted(names[im.name] for im in data.images if im.split == "query")
    write_text(out / "queries.txt", "".join(f"{q}\n" for q in queries))
    write_text(out / f"{archive.name}.sha256", f"{digest}\n")
    n_query = len(queries)
    logger.info(
        "exported %d images (%d train, %d query) of %s as %s: %s (SHA-256 %s)",
        len(names), len(names) - n_query, n_query, data.root, fmt, archive, digest,
    )  # fmt: skip
    return ExportResult(archive=archive, sha256=digest, names_csv=names_csv, names=dict(names))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m descloc.datasets.export_formats",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("dataset_dir", type=Path, help="a normalised dataset: results/NAME/dataset")
    ap.add_argument("out_dir", type=Path, help="where ROOT.zip, its .sha256 and names.csv go")
    ap.add_argument("--format", required=True, choices=EXPORT_FORMATS, dest="fmt")
    ap.add_argument(
        "--root",
        help="the archive's top folder and file name (default: "
        + ", ".join(f"{f}: {r}" for f, r in DEFAULT_ROOTS.items())
        + ")",
    )
    ap.add_argument(
        "--stride", type=int, default=1, help="7scenes: frames per image (the heads entry: 10)"
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        result = export_dataset(
            args.dataset_dir, args.out_dir, args.fmt, root=args.root, stride=args.stride
        )
    except InputError as err:
        print(f"export_formats: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 1
    print(f"{result.archive} {result.sha256}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
