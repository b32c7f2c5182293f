"""Microsoft 7-Scenes (Shotton et al. 2013): heads, fire, pumpkin, ...

Layout of a scene folder (the scene zip extracted once; the ``seq-XX.zip`` inside it are
extracted here on first read)::

    seq-XX/frame-XXXXXX.color.png   640x480 RGB
    seq-XX/frame-XXXXXX.depth.png   uint16 depth in mm, 65535 = invalid
    seq-XX/frame-XXXXXX.pose.txt    4x4 **camera-to-world** matrix
    TrainSplit.txt, TestSplit.txt   lines ``sequenceN`` meaning folder ``seq-0N``

Conventions:

- cam_from_world is the inverse of the pose file's matrix (its rotation block projected to
  the nearest rotation first: the released matrices are orthonormal to about 1e-4 only).
  Frames without a pose file get no ground truth (counted in the log); a pose file with a
  value that is not finite (NaN or infinity, in any spelling ``float()`` accepts) is an
  error naming the file and line.
- TrainSplit sequences get split "train", TestSplit sequences split "query"; sequences on
  disk that neither lists get no split (a warning).
- Intrinsics: PINHOLE (525, 525, 320, 240), the nominal Kinect RGB calibration the dataset
  documents; (320, 240) is the image centre of a 640x480 image, taken as already in COLMAP's
  convention (the dataset gives no finer principal point).
- Depth is the ``.depth.png`` (metres = value * 0.001). It is NOT registered to the colour
  image (its own focal is about 585): recorded in ``extra``.
- A ``seq-XX.zip`` whose folder is missing is extracted beside it (members with absolute
  paths or '..' are refused) through a temporary folder renamed into place, so an
  interrupted extraction never looks complete.
"""

from __future__ import annotations

import logging
import re
import shutil
import zipfile
from pathlib import Path, PurePosixPath

import numpy as np

from descloc.data import Camera, DatasetRecords, ImageRecord, Split, split_summary
from descloc.datasets.folder import image_size, require_dir, require_file, require_finite
from descloc.datasets.text import content_lines, parse_floats
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose

logger = logging.getLogger(__name__)

FOCAL = 525.0
PRINCIPAL_POINT = (320.0, 240.0)
DEPTH_FOCAL = 585.0
DEPTH_SCALE = 0.001  # metres per depth unit (millimetres)
SPLIT_FILES: tuple[tuple[str, Split], ...] = (
    ("TrainSplit.txt", "train"),
    ("TestSplit.txt", "query"),
)
_SEQ_LINE = re.compile(r"^sequence(\d+)$", re.IGNORECASE)
_SEQ_DIR = re.compile(r"^seq-(\d+)$")
_COLOR_SUFFIX = ".color.png"


def seq_folder(n: int) -> str:
    return f"seq-{n:02d}"


def read_split_file(path: Path) -> list[str]:
    """Sequence folder names (``seq-XX``) listed in a ``TrainSplit.txt``/``TestSplit.txt``."""
    require_file(path, "7-Scenes split file")
    seqs = []
    for lineno, line in content_lines(path):
        m = _SEQ_LINE.match(line)
        if not m:
            raise InputError(f"{path}:{lineno}: expected 'sequenceN', got {line!r}")
        seqs.append(seq_folder(int(m.group(1))))
    return seqs


def read_pose_file(path: Path) -> np.ndarray:
    """The 4x4 camera-to-world matrix of a ``.pose.txt`` (every entry finite)."""
    rows = []
    for lineno, line in content_lines(path):
        where = f"{path}:{lineno}"
        vals = parse_floats(line.split(), where, "pose row", line)
        if len(vals) != 4:
            raise InputError(f"{where}: expected 4 numbers, got {len(vals)}")
        rows.append(
            require_finite(vals, where, f"pose row {len(rows) + 1} (camera-to-world matrix)")
        )
    if len(rows) != 4:
        raise InputError(f"{path}: expected a 4x4 matrix, got {len(rows)} rows")
    return np.array(rows, dtype=np.float64)


def _safe_members(zf: zipfile.ZipFile, zpath: Path) -> list[zipfile.ZipInfo]:
    members = zf.infolist()
    for m in members:
        name = m.filename.replace("\\", "/")
        p = PurePosixPath(name)
        drive = re.match(r"^[A-Za-z]:", name)
        if name.startswith("/") or p.is_absolute() or ".." in p.parts or drive:
            raise InputError(f"{zpath}: refusing unsafe member path {m.filename!r}")
    return members


def extract_sequence(zpath: Path, dest: Path) -> Path:
    """Extract ``seq-XX.zip`` so that its frames end up in ``dest`` (``seq-XX/``).

    The zip may hold the frames under a top folder named like ``dest`` or directly."""
    tmp = dest.parent / f".{dest.name}.extracting"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        with zipfile.ZipFile(zpath) as zf:
            members = _safe_members(zf, zpath)
            zf.extractall(tmp, members=members)
        inner = tmp / dest.name
        entries = [p for p in tmp.iterdir() if p.name != "__MACOSX"]
        if inner.is_dir() and len(entries) == 1:
            inner.rename(dest)
        else:
            tmp.rename(dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    logger.info("7scenes: extracted %s -> %s", zpath, dest)
    return dest


def _sequence_dir(root: Path, seq: str) -> Path | None:
    d = root / seq
    if d.is_dir():
        return d
    z = root / f"{seq}.zip"
    if z.is_file():
        return extract_sequence(z, d)
    return None


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root), "7-Scenes scene folder")
    split_of: dict[str, Split] = {}
    for fname, split in SPLIT_FILES:
        for seq in read_split_file(root / fname):
            if seq in split_of and split_of[seq] != split:
                raise InputError(f"{root / fname}: {seq} is in both the train and the test split")
            split_of[seq] = split
    on_disk: set[str] = set()
    for p in root.iterdir():
        if p.is_dir() and _SEQ_DIR.match(p.name):
            on_disk.add(p.name)
        elif p.is_file() and p.suffix == ".zip" and _SEQ_DIR.match(p.stem):
            on_disk.add(p.stem)
    unlisted = sorted(on_disk - set(split_of))
    if unlisted:
        logger.warning("7scenes %s: sequences in no split file (no split): %s", root, unlisted)
    seqs = sorted(set(split_of) | on_disk)

    missing = [s for s in seqs if not (root / s).is_dir() and not (root / f"{s}.zip").is_file()]
    if missing:
        raise MissingInputError(
            f"No sequence folder or zip at {root / missing[0]} (or {missing[0]}.zip); "
            f"missing: {missing}"
        )

    images: list[ImageRecord] = []
    no_pose = 0
    for seq in seqs:
        d = _sequence_dir(root, seq)
        assert d is not None  # checked above
        frames = sorted(p for p in d.iterdir() if p.name.endswith(_COLOR_SUFFIX))
        if not frames:
            raise InputError(f"No *{_COLOR_SUFFIX} frames in {d}")
        for color in frames:
            stem = color.name[: -len(_COLOR_SUFFIX)]
            pose_file = d / f"{stem}.pose.txt"
            pose = None
            if pose_file.is_file():
                pose = Pose.from_world_from_cam(read_pose_file(pose_file))
            else:
                no_pose += 1
            depth = d / f"{stem}.depth.png"
            w, h = image_size(color)
            images.append(
                ImageRecord(
                    name=f"{seq}/{color.name}",
                    source=color,
                    split=split_of.get(seq),
                    cam_from_world=pose,
                    camera=Camera(
                        model="PINHOLE", width=w, height=h, params=(FOCAL, FOCAL, *PRINCIPAL_POINT)
                    ),
                    depth=depth if depth.is_file() else None,
                )
            )
    if no_pose:
        logger.warning("7scenes %s: %d frames without a pose file (no ground truth)", root, no_pose)
    with_depth = sum(r.depth is not None for r in images)
    summary = split_summary(images, what="frames")
    logger.info(
        "7scenes %s: %s in %d sequences, %d with depth", root, summary, len(seqs), with_depth
    )
    return DatasetRecords(
        images=images,
        units="m",
        depth_scale=DEPTH_SCALE,
        extra={"depth_registered_to_color": False, "depth_focal": DEPTH_FOCAL},
    )
