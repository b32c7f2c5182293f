"""Cambridge Landmarks (Kendall et al., PoseNet): ShopFacade, OldHospital, ...

Layout of a scene folder (as the zip extracts)::

    seqN/frameNNNNN.png          images (the real zips hold .png; .jpg is accepted too)
    dataset_train.txt            3 header lines, then rows ``path X Y Z W P Q R``
    dataset_test.txt             same, the official test (query) images
    reconstruction.nvm           VisualSFM model of the scene; gives the focal lengths

Conventions:

- ``X Y Z`` is the camera centre c in world coordinates (metres, approximately);
  ``W P Q R`` is the w-first unit quaternion of the **world-to-camera** rotation R, so
  ``t = -R c``.
- Rows whose centre is absurd (``|c| > 10000``, a quirk of the released lists) are skipped
  and counted. A centre or quaternion that is not finite (NaN or infinity, in any spelling
  ``float()`` accepts) is an error naming the file and line, as is a non-finite NVM focal
  length or ``FixedK`` calibration.
- Train rows get split "train", test rows split "query"; only listed images are returned.
- Intrinsics: SIMPLE_PINHOLE (f, w/2, h/2) with f the per-image NVM focal length, matched
  by the path without its extension (the NVM may say ``.jpg`` where the lists say ``.png``).
  NVM_V3 camera lines carry no image size. If the header has a ``FixedK fx cx fy cy r``
  calibration, its principal point tells the image width the NVM was made at (2 cx) and the
  focal is scaled by (width on disk / that width); otherwise the NVM focal is **assumed to
  refer to the image width on disk** (true for the released Cambridge scenes: focal about
  1670 px for the 1920x1080 frames). No NVM: no intrinsics (a warning is logged).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

import numpy as np

from descloc.data import Camera, DatasetRecords, ImageRecord, Split, split_summary
from descloc.datasets.folder import image_size, require_dir, require_file, require_finite
from descloc.datasets.text import parse_floats
from descloc.errors import InputError, MissingInputError
from descloc.utils.geometry import Pose, rotmat_from_quat

logger = logging.getLogger(__name__)

SPLIT_FILES: tuple[tuple[str, Split], ...] = (
    ("dataset_train.txt", "train"),
    ("dataset_test.txt", "query"),
)
HEADER_LINES = 3
MAX_ABS_POSITION = 10000.0
ALT_EXTENSIONS = (".png", ".jpg", ".jpeg", ".PNG", ".JPG", ".JPEG")


@dataclass(frozen=True)
class _Row:
    path: str
    pose: Pose
    line: int


def _stem_key(name: str) -> str:
    """Path without extension, '/' separated: the key images and NVM entries are matched on."""
    name = name.replace("\\", "/")
    while name.startswith("./"):
        name = name[2:]
    return str(PurePosixPath(name).with_suffix(""))


def _suffix_key(key: str, n: int) -> str:
    return "/".join(PurePosixPath(key).parts[-n:])


def _read_split_file(path: Path) -> tuple[list[_Row], int]:
    """Rows of a ``dataset_*.txt`` file, and the number skipped for absurd (but finite)
    positions."""
    require_file(path, "Cambridge split file")
    rows: list[_Row] = []
    skipped = 0
    with open(path) as f:
        for lineno, line in enumerate(f, start=1):
            if lineno <= HEADER_LINES or not line.strip():
                continue
            tok = line.split()
            if len(tok) != 8:
                raise InputError(
                    f"{path}:{lineno}: expected 'path X Y Z W P Q R' (8 fields), "
                    f"got {len(tok)}: {line.strip()!r}"
                )
            vals = parse_floats(tok[1:], f"{path}:{lineno}", "pose", line.strip())
            c = require_finite(vals[:3], f"{path}:{lineno}", "camera centre (X Y Z)")
            q = require_finite(vals[3:], f"{path}:{lineno}", "quaternion (W P Q R)")
            if np.linalg.norm(c) > MAX_ABS_POSITION:
                skipped += 1
                continue
            try:
                R = rotmat_from_quat(q)
            except ValueError as e:
                raise InputError(f"{path}:{lineno}: {e}") from None
            rows.append(_Row(tok[0], Pose.from_center(R, c), lineno))
    return rows, skipped


def _resolve_image(root: Path, listed: str) -> Path | None:
    p = root / listed
    if p.is_file():
        return p
    for ext in ALT_EXTENSIONS:
        alt = p.with_suffix(ext)
        if alt.is_file():
            return alt
    return None


def read_nvm_focals(path: Path) -> tuple[dict[str, float], float | None]:
    """Focal lengths of the first model of an NVM_V3 file, keyed by path without extension,
    and the image width the NVM was made at where the header tells it (``FixedK``)."""
    with open(path) as f:
        lines = f.readlines()
    i = 0

    def next_content() -> tuple[int, list[str]]:
        nonlocal i
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise InputError(f"{path}: unexpected end of file")
        i += 1
        return i, lines[i - 1].split()

    lineno, header = next_content()
    if not header[0].startswith("NVM_V3"):
        raise InputError(f"{path}:{lineno}: not an NVM_V3 file (header {header[0]!r})")
    nvm_width: float | None = None
    if "FixedK" in header:
        k = header.index("FixedK")
        try:
            fixed_k = [float(v) for v in header[k + 1 : k + 6]]  # FixedK fx cx fy cy r
        except ValueError:
            raise InputError(f"{path}:{lineno}: malformed FixedK calibration") from None
        if len(fixed_k) < 2:
            raise InputError(f"{path}:{lineno}: malformed FixedK calibration")
        require_finite(fixed_k, f"{path}:{lineno}", "FixedK calibration (fx cx fy cy r)")
        nvm_width = 2.0 * fixed_k[1]
    lineno, tok = next_content()
    try:
        n = int(tok[0])
    except ValueError:
        raise InputError(f"{path}:{lineno}: expected the number of cameras, got {tok}") from None
    focals: dict[str, float] = {}
    for _ in range(n):
        lineno, tok = next_content()
        # <file> <focal> <qw qx qy qz> <cx cy cz> <radial> 0
        if len(tok) < 10:
            raise InputError(f"{path}:{lineno}: malformed NVM camera line {' '.join(tok)!r}")
        where = f"{path}:{lineno}"
        focal = float(require_finite(parse_floats(tok[1:2], where, "focal length"), where,
                                     "focal length")[0])  # fmt: skip
        focals[_stem_key(tok[0])] = focal
    return focals, nvm_width


def read(root: Path) -> DatasetRecords:
    root = require_dir(Path(root), "Cambridge Landmarks scene folder")
    images: list[ImageRecord] = []
    seen: set[str] = set()
    for fname, split in SPLIT_FILES:
        rows, skipped = _read_split_file(root / fname)
        if skipped:
            logger.warning(
                "cambridge %s: skipped %d rows with absurd positions (|c| > %g)",
                root / fname,
                skipped,
                MAX_ABS_POSITION,
            )
        for row in rows:
            src = _resolve_image(root, row.path)
            if src is None:
                raise MissingInputError(
                    f"No image at {root / row.path} (listed in {root / fname}:{row.line})"
                )
            name = src.relative_to(root).as_posix()
            if name in seen:
                logger.warning("cambridge: %s listed twice; keeping the first", name)
                continue
            seen.add(name)
            images.append(ImageRecord(name=name, source=src, split=split, cam_from_world=row.pose))

    nvm = root / "reconstruction.nvm"
    if not nvm.is_file():
        logger.warning("cambridge: no %s, so no intrinsics", nvm)
    else:
        focals, nvm_width = read_nvm_focals(nvm)
        # Fall-backs where the NVM names differ in their leading folders (absolute paths):
        # the last two path components, then the bare stem, each only where unambiguous.
        by_suffix: dict[int, dict[str, list[float]]] = {2: {}, 1: {}}
        for key, f in focals.items():
            for n, table in by_suffix.items():
                table.setdefault(_suffix_key(key, n), []).append(f)
        missing = 0
        for rec in images:
            key = _stem_key(rec.name)
            focal = focals.get(key)
            for n, table in by_suffix.items():
                if focal is None:
                    cands = table.get(_suffix_key(key, n), [])
                    focal = cands[0] if len(cands) == 1 else None
            if focal is None:
                missing += 1
                continue
            w, h = image_size(rec.source)
            scale = w / nvm_width if nvm_width else 1.0
            rec.camera = Camera(
                model="SIMPLE_PINHOLE", width=w, height=h, params=(focal * scale, w / 2, h / 2)
            )
        if missing:
            logger.warning("cambridge: %d images have no focal length in %s", missing, nvm)
    with_camera = sum(r.camera is not None for r in images)
    logger.info("cambridge %s: %s, %d with intrinsics", root, split_summary(images), with_camera)
    return DatasetRecords(images=images, units="m")
