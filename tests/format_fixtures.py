"""Writers of tiny datasets in each exact on-disk format, for round-trip tests of the readers.

Poses are given in this project's convention (COLMAP cam_from_world, see
:mod:`descloc.utils.geometry`) and written in each format's own convention, following the format's
documentation (not the reader's code), except for Bundler whose cameras are given natively.
Images are tiny real files (PNG/JPG written with PIL) so that header reads work.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from descloc.datasets.base import Camera
from descloc.utils.geometry import Pose


def write_image(path: Path, width: int, height: int, seed: int = 0) -> Path:
    """A small random RGB image; PNG or JPEG according to the suffix."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    arr = rng.integers(0, 255, size=(height, width, 3), dtype=np.uint8)
    fmt = "JPEG" if path.suffix.lower() in (".jpg", ".jpeg") else None
    Image.fromarray(arr).save(path, format=fmt)
    return path


def look_at(
    center: Sequence[float], target: Sequence[float], up: Sequence[float] = (0, 0, 1)
) -> Pose:
    """COLMAP cam_from_world of a camera at ``center`` looking at ``target`` (image y axis
    pointing along -up, i.e. the image is upright)."""
    c = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=np.float64))  # right = forward x up
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("viewing direction parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # down
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    return Pose.from_center(R, c)


def ring_poses(
    n: int, radius: float = 5.0, height: float = 1.0, target: Sequence[float] = (0.3, -0.2, 0.5)
) -> list[Pose]:
    """n cameras on a horizontal circle, all looking at ``target``."""
    poses = []
    for k in range(n):
        a = 2 * np.pi * k / n + 0.1
        c = np.array([radius * np.cos(a), radius * np.sin(a), height + 0.2 * np.sin(3 * a)])
        poses.append(look_at(c, target))
    return poses


def _fmt(values: Iterable[float]) -> str:
    return " ".join(f"{float(v):.17g}" for v in values)


# --- Cambridge Landmarks -------------------------------------------------------------------

CAMBRIDGE_HEADER = "Visual Landmark Dataset V1\nImageFile, Camera Position [X Y Z W P Q R]\n\n"


def write_cambridge(
    root: Path,
    train: Mapping[str, Pose],
    test: Mapping[str, Pose],
    *,
    size: tuple[int, int] = (64, 36),
    focals: Mapping[str, float] | None = None,
    nvm: bool = True,
    nvm_ext: str = ".jpg",
    nvm_fixedk_width: float | None = None,
    absurd_train: int = 0,
    absurd_test: int = 0,
) -> Path:
    """Cambridge scene: images at the listed names (e.g. ``seq1/frame00001.png``), the two
    list files (``path X Y Z W P Q R``, centre + world-to-camera quaternion) and an NVM with
    per-image focal lengths (names with ``nvm_ext``)."""
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    for fname, rows, n_absurd in (
        ("dataset_train.txt", train, absurd_train),
        ("dataset_test.txt", test, absurd_test),
    ):
        lines = []
        for name, pose in rows.items():
            write_image(root / name, *size)
            lines.append(f"{name} {_fmt(pose.center)} {_fmt(pose.quat)}")
        for k in range(n_absurd):  # absurd positions, as in the real lists
            c = rng.normal(size=3) * 1e6
            lines.insert(k, f"seq9/frame{k:05d}.png {_fmt(c)} 1 0 0 0")
        (root / fname).write_text(CAMBRIDGE_HEADER + "\n".join(lines) + "\n")
    if nvm:
        all_rows = {**train, **test}
        focals = focals or {}
        header = "NVM_V3"
        if nvm_fixedk_width is not None:
            header += f" FixedK 100 {nvm_fixedk_width / 2} 100 20 0"
        lines = [header, "", str(len(all_rows))]
        for name, pose in all_rows.items():
            nvm_name = str(Path(name).with_suffix(nvm_ext))
            f = focals.get(name, 50.0)
            lines.append(f"{nvm_name} {f} {_fmt(pose.quat)} {_fmt(pose.center)} 0.001 0")
        lines += ["", "0", "", "0", ""]
        (root / "reconstruction.nvm").write_text("\n".join(lines))
    return root


# --- 7-Scenes -------------------------------------------------------------------------------


def write_7scenes(
    root: Path,
    sequences: Mapping[int, Sequence[Pose]],
    train: Sequence[int],
    test: Sequence[int],
    *,
    zipped: Sequence[int] = (),
    zip_top_folder: bool = True,
    size: tuple[int, int] = (640, 480),
) -> Path:
    """7-Scenes scene folder: ``seq-XX/frame-XXXXXX.{color,depth}.png`` and ``.pose.txt``
    (4x4 camera-to-world), TrainSplit/TestSplit (``sequenceN``). Sequences in ``zipped`` are
    left only as ``seq-XX.zip`` (members under ``seq-XX/`` if ``zip_top_folder``)."""
    root.mkdir(parents=True, exist_ok=True)
    w, h = size
    for n, poses in sequences.items():
        d = root / f"seq-{n:02d}"
        d.mkdir(parents=True, exist_ok=True)
        for k, pose in enumerate(poses):
            stem = d / f"frame-{k:06d}"
            write_image(Path(f"{stem}.color.png"), w, h, seed=k)
            depth = np.full((h, w), 1500, dtype=np.uint16)
            depth[0, :] = 65535
            cv2.imwrite(f"{stem}.depth.png", depth)
            M = np.eye(4)
            M[:3, :3] = pose.R.T
            M[:3, 3] = pose.center
            np.savetxt(f"{stem}.pose.txt", M, fmt="%.9e", delimiter="\t")
        if n in zipped:
            with zipfile.ZipFile(root / f"{d.name}.zip", "w") as zf:
                for p in sorted(d.iterdir()):
                    arc = f"{d.name}/{p.name}" if zip_top_folder else p.name
                    zf.write(p, arc)
            shutil.rmtree(d)
    (root / "TrainSplit.txt").write_text("".join(f"sequence{n}\n" for n in train))
    (root / "TestSplit.txt").write_text("".join(f"sequence{n}\n" for n in test))
    return root


# --- COLMAP model -----------------------------------------------------------------------------


def write_colmap(
    root: Path,
    views: Sequence[tuple[str, Pose, Camera]],
    *,
    model_dir: str = "sparse/0",
    binary: bool = True,
    extra_images: Sequence[str] = (),
    size_on_disk: tuple[int, int] | None = None,
) -> Path:
    """``images/`` + a COLMAP model (written by pycolmap) holding ``views`` registered, one
    camera per view; ``extra_images`` exist on disk only."""
    import pycolmap

    rec = pycolmap.Reconstruction()
    for k, (name, pose, cam) in enumerate(views, start=1):
        pc = pycolmap.Camera.create_from_model_name(k, cam.model, 1.0, cam.width, cam.height)
        pc.params = list(cam.params)
        rec.add_camera_with_trivial_rig(pc)
        img = pycolmap.Image(name=name, camera_id=k, image_id=k)
        q = pose.quat
        rot = pycolmap.Rotation3d(np.array([q[1], q[2], q[3], q[0]]))  # x, y, z, w
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(rot, pose.t))
        w, h = size_on_disk or (cam.width, cam.height)
        write_image(root / "images" / name, w, h, seed=k)
    for k, name in enumerate(extra_images):
        write_image(root / "images" / name, 32, 24, seed=100 + k)
    out = root / model_dir
    out.mkdir(parents=True, exist_ok=True)
    if binary:
        rec.write_binary(str(out))
    else:
        rec.write_text(str(out))
    return root


# --- Bundler ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class BundlerCamera:
    """A camera in Bundler's own convention: P = R X + t, p = -P / P_z, y up."""

    f: float
    k1: float
    k2: float
    R: np.ndarray
    t: np.ndarray

    @staticmethod
    def looking_at(
        f: float, k1: float, k2: float, center: Sequence[float], target: Sequence[float]
    ) -> BundlerCamera:
        c = np.asarray(center, dtype=np.float64)
        back = c - np.asarray(target, dtype=np.float64)  # Bundler camera +z points backwards
        z = back / np.linalg.norm(back)
        x = np.cross((0.0, 0.0, 1.0), z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)  # up
        R = np.stack([x, y, z])
        return BundlerCamera(f, k1, k2, R, -R @ c)

    def project(self, X: np.ndarray, width: int, height: int) -> np.ndarray:
        """Top-left-origin pixel (COLMAP convention) of world points (N, 3), following the
        Bundler manual: p = -P/P_z, p' = f r(p) p, origin at the centre, y up."""
        P = X @ self.R.T + self.t
        p = -P[:, :2] / P[:, 2:3]
        n2 = (p**2).sum(1, keepdims=True)
        r = 1 + self.k1 * n2 + self.k2 * n2**2
        return np.c_[
            width / 2 + self.f * r[:, 0] * p[:, 0], height / 2 - self.f * r[:, 0] * p[:, 1]
        ]


def write_bundler(
    root: Path,
    cameras: Sequence[tuple[str, BundlerCamera | None]],
    *,
    bundle_path: str = "bundle.out",
    size: tuple[int, int] = (80, 60),
    list_focal: bool = True,
) -> Path:
    """``list.txt`` (``images/xxx.jpg 0 focal``), a v0.3 bundle file (None = unregistered,
    written as zeros, as Bundler does) with two points, and the images."""
    root.mkdir(parents=True, exist_ok=True)
    list_lines = []
    lines = ["# Bundle file v0.3", f"{len(cameras)} 2"]
    for k, (name, cam) in enumerate(cameras):
        write_image(root / name, *size, seed=k)
        list_lines.append(f"{name} 0 {cam.f if cam else 500.0}" if list_focal else name)
        if cam is None:
            lines += ["0 0 0", "0 0 0", "0 0 0", "0 0 0", "0 0 0"]
        else:
            lines.append(_fmt([cam.f, cam.k1, cam.k2]))
            lines += [_fmt(row) for row in cam.R]
            lines.append(_fmt(cam.t))
    for _ in range(2):  # points: position, colour, view list
        lines += ["0.1 0.2 0.3", "255 0 0", "1 0 0 1.5 2.5"]
    (root / "list.txt").write_text("\n".join(list_lines) + "\n")
    bp = root / bundle_path
    bp.parent.mkdir(parents=True, exist_ok=True)
    bp.write_text("\n".join(lines) + "\n")
    return root


# --- Strecha ----------------------------------------------------------------------------------


def write_strecha(
    root: Path, poses: Sequence[Pose], K: np.ndarray, *, size: tuple[int, int] = (96, 64)
) -> Path:
    """``images/NNNN.jpg``, ``images/K.txt`` and ``gt_dense_cameras/NNNN.jpg.camera`` (K,
    ``0 0 0``, camera-to-world R, centre C, ``width height``)."""
    (root / "gt_dense_cameras").mkdir(parents=True, exist_ok=True)
    k_text = "".join(_fmt(row) + " \n" for row in K)
    for k, pose in enumerate(poses):
        name = f"{k:04d}.jpg"
        write_image(root / "images" / name, *size, seed=k)
        text = (
            k_text
            + "0 0 0\n"
            + "".join(_fmt(row) + " \n" for row in pose.R.T)  # columns = camera axes
            + _fmt(pose.center)
            + " \n"
            + f"{size[0]} {size[1]}\n"
        )
        (root / "gt_dense_cameras" / f"{name}.camera").write_text(text)
    (root / "images" / "K.txt").write_text(k_text.rstrip("\n"))
    return root


# --- Middlebury -------------------------------------------------------------------------------

MIDDLEBURY_README = """{prefix} data set -- {n} views sampled on a ring

The (tight) bounding box for the {prefix} model is
({a[0]:f} {a[1]:f} {a[2]:f})
({b[0]:f} {b[1]:f} {b[2]:f})

--------------------------
*_par.txt:  camera parameters.  There is one line for each image.
"""


def write_middlebury(
    root: Path,
    poses: Sequence[Pose],
    K: np.ndarray,
    *,
    prefix: str = "templeR",
    size: tuple[int, int] = (64, 48),
    bbox: tuple[Sequence[float], Sequence[float]] | None = ((-0.1, -0.2, -0.3), (0.1, 0.2, 0.3)),
) -> Path:
    """``<prefix>_par.txt`` (count, then ``name K R t``), ``<prefix>NNNN.png`` and a README
    with the bounding box in the original wording."""
    root.mkdir(parents=True, exist_ok=True)
    lines = [str(len(poses))]
    for k, pose in enumerate(poses, start=1):
        name = f"{prefix}{k:04d}.png"
        write_image(root / name, *size, seed=k)
        lines.append(f"{name} {_fmt(K.ravel())} {_fmt(pose.R.ravel())} {_fmt(pose.t)}")
    (root / f"{prefix}_par.txt").write_text("\n".join(lines) + "\n")
    if bbox is not None:
        readme = MIDDLEBURY_README.format(prefix=prefix, n=len(poses), a=bbox[0], b=bbox[1])
        (root / "README.txt").write_text(readme)
    return root


# --- synthetic scene --------------------------------------------------------------------------


def write_synthetic(
    root: Path, views: Sequence[tuple[str, str, Pose]], camera: Camera
) -> tuple[Path, Path]:
    """The two files :mod:`descloc.datasets.synthetic_scene` reads, as
    :func:`descloc.synthetic.scene.generate_scene` writes them: ``scene.json`` (the PINHOLE
    intrinsics ``width height fx fy cx cy``) and ``poses.csv`` (``image,split,qw,...,tz``, one
    row per image after a header line). Returns their paths (no images are written)."""
    assert camera.model == "PINHOLE"
    root.mkdir(parents=True, exist_ok=True)
    fx, fy, cx, cy = camera.params
    meta = {"width": camera.width, "height": camera.height, "fx": fx, "fy": fy, "cx": cx}
    meta |= {"cy": cy, "depth": {"scale_m": 0.001}, "seed": 0}
    meta_path = root / "scene.json"
    meta_path.write_text(json.dumps(meta, indent=2))
    lines = ["image,split,qw,qx,qy,qz,tx,ty,tz"]
    lines += [
        f"{name},{split},{_fmt(pose.quat).replace(' ', ',')},{_fmt(pose.t).replace(' ', ',')}"
        for name, split, pose in views
    ]
    poses_path = root / "poses.csv"
    poses_path.write_text("\n".join(lines) + "\n")
    return meta_path, poses_path
