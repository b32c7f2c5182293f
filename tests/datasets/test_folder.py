"""Photos read whole at ingest (the folder and photos readers share the listing and the
decoding of :mod:`descloc.datasets.folder`): truncated or oversized files, names with control
characters and dangling links are refused with one line naming the photo."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from descloc.datasets import folder, photos
from descloc.errors import InputError, MissingInputError
from descloc.utils import images


def _jpeg_bytes(size: tuple[int, int] = (64, 48)) -> bytes:
    rng = np.random.default_rng(0)
    buf = io.BytesIO()
    Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), np.uint8)).save(buf, "JPEG")
    return buf.getvalue()


def _write(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("cut", ["half", "before the scan data"])
@pytest.mark.parametrize("reader", [folder.read, photos.read])
def test_a_truncated_photo_is_named(tmp_path: Path, cut: str, reader) -> None:
    data = _jpeg_bytes()
    end = len(data) // 2 if cut == "half" else data.index(b"\xff\xda")
    root = tmp_path / "set"
    base = root / "photos" if reader is photos.read else root
    _write(base / "good.jpg", data)
    bad = _write(base / "sub" / "cut.jpg", data[:end])
    with pytest.raises(InputError, match=rf"^{bad}: not an image that can be read whole"):
        reader(root)


def test_a_decompression_bomb_is_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path / "big.jpg", _jpeg_bytes((64, 48)))  # 3072 pixels
    assert images.decode_image(path) == (64, 48)
    for limit in (2000, 1000):  # PIL warns over the limit and refuses over twice the limit
        monkeypatch.setattr(images, "MAX_PHOTO_PIXELS", limit)
        with pytest.raises(InputError, match=rf"^{path}: not an image .*3072 pixels"):
            images.decode_image(path)


@pytest.mark.parametrize("name", ["a\nb.jpg", "tab\there.jpg", "bell\x07.png"])
def test_names_with_control_characters_are_refused(tmp_path: Path, name: str) -> None:
    _write(tmp_path / "ok.jpg", _jpeg_bytes())
    _write(tmp_path / "sub" / name, _jpeg_bytes())
    with pytest.raises(InputError, match=r"control character") as err:
        folder.read(tmp_path)
    assert repr(f"sub/{name}") in str(err.value) and "\n" not in str(err.value)


def test_a_dangling_link_is_named(tmp_path: Path) -> None:
    root = tmp_path / "mine"
    _write(root / "photos" / "a.jpg", _jpeg_bytes())
    link = root / "photos" / "b.jpg"
    os.symlink(tmp_path / "gone.jpg", link)
    with pytest.raises(MissingInputError, match=rf"^{link}: a link to .*gone\.jpg, which does"):
        photos.read(root)
