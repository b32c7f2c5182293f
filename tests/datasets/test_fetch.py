"""Tests for descloc.datasets.fetch: hermetic HTTP server on 127.0.0.1, safe extraction."""

from __future__ import annotations

import hashlib
import io
import os
import random
import re
import socket
import tarfile
import zipfile
from pathlib import Path

import pytest

from descloc.datasets import fetch as dl
from descloc.datasets.fetch import (
    DownloadError,
    UnsafeArchiveError,
    download,
    extract,
    verify_sha256,
)

# --------------------------------------------------------------------------- helpers


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    """Write a zip with raw (unsanitized) member names."""
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in members.items():
            zf.writestr(zipfile.ZipInfo(name), data)
    return path


def _tar(path: Path, members: list[tarfile.TarInfo | tuple[str, bytes]], mode: str = "w") -> Path:
    """Write a tar from (name, data) pairs and raw TarInfo entries."""
    with tarfile.open(path, mode) as tf:
        for m in members:
            if isinstance(m, tarfile.TarInfo):
                tf.addfile(m)
            else:
                info = tarfile.TarInfo(m[0])
                info.size = len(m[1])
                tf.addfile(info, io.BytesIO(m[1]))
    return path


def _link(name: str, target: str, kind: bytes = tarfile.SYMTYPE) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.linkname = target
    return info


def _snapshot(root: Path) -> set[str]:
    """All paths (files, dirs, links) under ``root``, relative."""
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _free_port_socket() -> socket.socket:
    """A bound but non-listening socket: connecting to its port is refused."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    return sock


# --------------------------------------------------------------------------- download


def test_download_verify_extract_roundtrip(server: tuple[Path, str], tmp_path: Path) -> None:
    root, base = server
    archive = _zip(root / "data.zip", {"data/a.txt": b"alpha", "data/sub/b.txt": b"beta"})
    digest = _sha(archive)
    dest = tmp_path / "dl" / "data.zip"

    out = download(f"{base}/data.zip", dest, sha256=digest.upper(), progress=False)

    assert out == dest and dest.read_bytes() == archive.read_bytes()
    verify_sha256(dest, digest)
    assert [p.name for p in dest.parent.iterdir()] == ["data.zip"]  # no temp leftovers
    entries = extract(dest, tmp_path / "extracted")
    assert entries == [tmp_path / "extracted" / "data"]
    assert (tmp_path / "extracted/data/a.txt").read_bytes() == b"alpha"
    assert (tmp_path / "extracted/data/sub/b.txt").read_bytes() == b"beta"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_tampered_download_raises_and_leaves_nothing(
    server: tuple[Path, str], tmp_path: Path
) -> None:
    root, base = server
    archive = _zip(root / "data.zip", {"a.txt": b"alpha"})
    digest = _sha(archive)
    raw = bytearray(archive.read_bytes())
    raw[40] ^= 0xFF
    archive.write_bytes(bytes(raw))
    dest = tmp_path / "dl" / "data.zip"

    with pytest.raises(DownloadError) as exc:
        download(f"{base}/data.zip", dest, sha256=digest, progress=False)

    msg = str(exc.value)
    assert f"{base}/data.zip" in msg and str(dest) in msg
    assert digest in msg and _sha(archive) in msg
    assert not dest.exists()
    assert list(dest.parent.iterdir()) == []


def test_verify_sha256_message(tmp_path: Path) -> None:
    path = tmp_path / "f.bin"
    path.write_bytes(b"x")
    wrong = "0" * 64
    with pytest.raises(DownloadError) as exc:
        verify_sha256(path, wrong)
    assert str(path) in str(exc.value) and wrong in str(exc.value) and _sha(path) in str(exc.value)
    with pytest.raises(ValueError):
        verify_sha256(path, "not-a-digest")


def test_unreachable_url_names_url_and_dest(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    sock = _free_port_socket()
    try:
        url = f"http://127.0.0.1:{sock.getsockname()[1]}/heads.zip"
        dest = Path("resources/heads.zip")  # relative: message must show it absolute
        with pytest.raises(DownloadError) as exc:
            download(url, dest, timeout=2, progress=False)
    finally:
        sock.close()
    msg = str(exc.value)
    assert url in msg
    assert str(tmp_path / "resources" / "heads.zip") in msg
    assert "by hand" in msg and "re-run" in msg
    assert not dest.exists() and list(dest.parent.iterdir()) == []


def test_http_404_names_url_and_dest(server: tuple[Path, str], tmp_path: Path) -> None:
    _, base = server
    dest = tmp_path / "dl" / "missing.zip"
    with pytest.raises(DownloadError) as exc:
        download(f"{base}/missing.zip", dest, progress=False)
    msg = str(exc.value)
    assert f"{base}/missing.zip" in msg and str(dest) in msg and "404" in msg
    assert not dest.exists() and list(dest.parent.iterdir()) == []


def test_read_timeout_raises(tmp_path: Path) -> None:
    with socket.socket() as sock:  # accepts connections in the backlog, never answers
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        url = f"http://127.0.0.1:{sock.getsockname()[1]}/x.zip"
        with pytest.raises(DownloadError) as exc:
            download(url, tmp_path / "x.zip", timeout=0.2, progress=False)
    assert url in str(exc.value)
    assert not (tmp_path / "x.zip").exists()


def test_truncated_response_raises(server: tuple[Path, str], tmp_path: Path) -> None:
    _, base = server
    dest = tmp_path / "t.bin"
    with pytest.raises(DownloadError, match=r"(?i)incomplete"):
        download(f"{base}/truncated", dest, progress=False)
    assert list(tmp_path.glob("*t.bin*")) == []


def _payload(n: int = 60_000) -> bytes:
    """Incompressible, reproducible bytes (so half of a compressed archive is truly cut)."""
    return random.Random(0).randbytes(n)


def _assert_nothing_saved(dest: Path) -> None:
    """Neither the final file nor a temporary sibling of it is left behind."""
    assert not dest.exists()
    assert list(dest.parent.iterdir()) == []


def test_body_cut_short_without_content_length_is_not_saved(
    server: tuple[Path, str], tmp_path: Path
) -> None:
    root, base = server
    _zip(root / "data.zip", {"data/a.bin": _payload(), "data/b.bin": _payload(1000)})
    dest = tmp_path / "dl" / "data.zip"
    dest.parent.mkdir()

    with pytest.raises(DownloadError) as exc:
        download(f"{base}/cut/data.zip", dest, progress=False)

    msg = str(exc.value)
    assert f"{base}/cut/data.zip" in msg and str(dest) in msg
    assert "zip" in msg and re.search(r"(?i)truncated|corrupt", msg)
    assert "nothing was saved" in msg and "by hand" in msg
    _assert_nothing_saved(dest)


@pytest.mark.parametrize(
    "mode,name", [("w", "a.tar"), ("w:gz", "a.tar.gz"), ("w:bz2", "a.tbz2"), ("w:xz", "a.txz")]
)
def test_truncated_tar_is_not_saved(
    server: tuple[Path, str], tmp_path: Path, mode: str, name: str
) -> None:
    root, base = server
    _tar(root / name, [("top/a.bin", _payload()), ("top/b.bin", _payload(3000))], mode)
    dest = tmp_path / "dl" / name
    dest.parent.mkdir()

    with pytest.raises(DownloadError) as exc:
        download(f"{base}/cut/{name}", dest, progress=False)

    msg = str(exc.value)
    assert "tar" in msg and re.search(r"(?i)truncated|corrupt", msg)
    assert "nothing was saved" in msg and str(dest) in msg
    _assert_nothing_saved(dest)


def test_html_error_page_with_status_200_is_not_saved(
    server: tuple[Path, str], tmp_path: Path
) -> None:
    root, base = server
    (root / "heads.zip").write_text(
        "<!DOCTYPE html>\n<html><head><title>Sign in</title></head>"
        "<body>Please log in to download this file.</body></html>\n"
    )
    dest = tmp_path / "dl" / "heads.zip"
    dest.parent.mkdir()

    with pytest.raises(DownloadError) as exc:
        download(f"{base}/heads.zip", dest, progress=False)

    msg = str(exc.value)
    assert "HTML" in msg and f"{base}/heads.zip" in msg and str(dest) in msg
    assert "nothing was saved" in msg and "by hand" in msg
    _assert_nothing_saved(dest)


@pytest.mark.parametrize("kind", ["zip", "empty-zip", "tar", "tar.gz", "tar.bz2", "tar.xz"])
def test_good_archive_without_sha256_downloads(
    server: tuple[Path, str], tmp_path: Path, kind: str
) -> None:
    root, base = server
    src = root / f"a.{kind}"
    if kind == "zip":
        _zip(src, {"top/a.bin": _payload(), "top/b.txt": b"b"})
    elif kind == "empty-zip":
        _zip(src, {})
    else:
        mode = {"tar": "w", "tar.gz": "w:gz", "tar.bz2": "w:bz2", "tar.xz": "w:xz"}[kind]
        _tar(src, [("top/a.bin", _payload()), ("top/b.txt", b"b")], mode)
    dest = tmp_path / "dl" / src.name
    assert download(f"{base}/{src.name}", dest, progress=False) == dest
    assert dest.read_bytes() == src.read_bytes()
    assert [p.name for p in dest.parent.iterdir()] == [src.name]


def test_file_url_without_sha256_must_be_an_archive(tmp_path: Path) -> None:
    src = tmp_path / "page.zip"
    src.write_bytes(b"<html><body>404 Not Found</body></html>")
    dest = tmp_path / "dl" / "page.zip"
    dest.parent.mkdir()
    with pytest.raises(DownloadError, match="HTML"):
        download(src.as_uri(), dest, progress=False)
    _assert_nothing_saved(dest)


def test_file_url_copies(tmp_path: Path) -> None:
    src = tmp_path / "mirror dir" / "data.zip"
    src.parent.mkdir()
    src.write_bytes(b"payload")
    dest = tmp_path / "dl" / "data.zip"
    download(src.as_uri(), dest, sha256=_sha(src), progress=False)
    assert dest.read_bytes() == b"payload"

    missing = (tmp_path / "nope.zip").as_uri()
    with pytest.raises(DownloadError) as exc:
        download(missing, tmp_path / "dl" / "nope.zip", progress=False)
    assert missing in str(exc.value) and str(tmp_path / "dl" / "nope.zip") in str(exc.value)
    assert not (tmp_path / "dl" / "nope.zip").exists()


def test_existing_matching_dest_is_not_downloaded_again(tmp_path: Path, monkeypatch) -> None:
    dest = tmp_path / "data.zip"
    dest.write_bytes(b"already here")

    def boom(*args: object, **kwargs: object) -> None:
        raise AssertionError("network must not be touched")

    monkeypatch.setattr(dl.requests, "get", boom)
    assert download("http://127.0.0.1:9/data.zip", dest, sha256=_sha(dest)) == dest
    assert download("http://127.0.0.1:9/data.zip", dest) == dest  # no digest: presence suffices
    assert dest.read_bytes() == b"already here"


def test_existing_mismatching_dest_is_replaced(server: tuple[Path, str], tmp_path: Path) -> None:
    root, base = server
    (root / "data.bin").write_bytes(b"fresh")
    dest = tmp_path / "data.bin"
    dest.write_bytes(b"stale")
    download(f"{base}/data.bin", dest, sha256=_sha(root / "data.bin"), progress=False)
    assert dest.read_bytes() == b"fresh"


# --------------------------------------------------------------------------- extraction


@pytest.mark.parametrize(
    "mode,suffix", [("w", ".tar"), ("w:gz", ".tgz"), ("w:bz2", ".tar.bz2"), ("w:xz", ".tar.xz")]
)
def test_tar_variants_sniffed_by_content(tmp_path: Path, mode: str, suffix: str) -> None:
    archive = _tar(tmp_path / f"a{suffix}", [("top/x.txt", b"x"), ("top/y/z.txt", b"z")], mode)
    disguised = archive.rename(tmp_path / "download.bin")  # extension must not matter
    entries = extract(disguised, tmp_path / "out")
    assert entries == [tmp_path / "out" / "top"]
    assert (tmp_path / "out/top/y/z.txt").read_bytes() == b"z"


def test_unknown_archive_type(tmp_path: Path) -> None:
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"this is not an archive" * 50)
    with pytest.raises(DownloadError, match="junk.zip"):
        extract(junk, tmp_path / "out")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind", ["zip", "tar.gz", "html"])
def test_corrupt_archive_on_disk_says_to_delete_it(tmp_path: Path, kind: str) -> None:
    archive = tmp_path / "downloads" / f"data.{kind}"
    archive.parent.mkdir()
    if kind == "zip":
        _zip(archive, {"top/a.bin": _payload()})
    elif kind == "tar.gz":
        _tar(archive, [("top/a.bin", _payload())], "w:gz")
    else:
        archive.write_text("<!doctype html><html><body>Error</body></html>")
    archive.write_bytes(archive.read_bytes()[: archive.stat().st_size * 2 // 3])

    with pytest.raises(DownloadError) as exc:
        extract(archive, tmp_path / "out")

    msg = str(exc.value)
    assert str(archive) in msg
    assert "delete" in msg.lower() and "re-run" in msg
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_extract_replaces_existing_dest(tmp_path: Path) -> None:
    archive = _zip(tmp_path / "a.zip", {"new.txt": b"new"})
    dest = tmp_path / "out"
    (dest / "old").mkdir(parents=True)
    (dest / "old" / "old.txt").write_text("old")
    assert extract(archive, dest) == [dest / "new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zip", "out"]


def test_archive_inside_dest_is_refused(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    archive = _zip(tmp_path / "out" / "a.zip", {"x.txt": b"x"})
    with pytest.raises(DownloadError, match="inside"):
        extract(archive, tmp_path / "out")
    assert archive.exists()


def _assert_refused(archive: Path, tmp_path: Path, member: str) -> None:
    """Extraction must raise naming archive and member and change nothing on disk."""
    before = _snapshot(tmp_path)
    dest = tmp_path / "work" / "out" / "dest"
    with pytest.raises(UnsafeArchiveError) as exc:
        extract(archive, dest)
    assert str(archive) in str(exc.value)
    assert member in str(exc.value)
    assert _snapshot(tmp_path) == before
    assert not dest.exists()


def _unsafe_zip_cases(tmp_path: Path) -> list[tuple[dict[str, bytes], str]]:
    return [
        ({"ok.txt": b"fine", "../evil.txt": b"evil"}, "../evil.txt"),
        ({"ok.txt": b"fine", str(tmp_path / "evil-abs.txt"): b"evil"}, "evil-abs.txt"),
        ({"C:/evil.txt": b"evil"}, "C:/evil.txt"),
        ({"a/..\\..\\evil.txt": b"evil"}, "evil.txt"),
    ]


@pytest.mark.parametrize("case", range(4))
def test_unsafe_zip_refused(tmp_path: Path, case: int) -> None:
    (tmp_path / "work").mkdir()
    members, member = _unsafe_zip_cases(tmp_path)[case]
    archive = _zip(tmp_path / "work" / "evil.zip", members)
    _assert_refused(archive, tmp_path, member)
    assert not (tmp_path / "evil-abs.txt").exists()


def _unsafe_tar_cases(tmp_path: Path) -> list[tuple[list, str]]:
    dev = tarfile.TarInfo("dev/null-ish")
    dev.type = tarfile.CHRTYPE
    fifo = tarfile.TarInfo("pipe")
    fifo.type = tarfile.FIFOTYPE
    return [
        # relative symlink escaping dest, then a file written through it
        ([("ok.txt", b"ok"), _link("link", "../../.."), ("link/evil.txt", b"e")], "link"),
        # absolute symlink
        ([_link("abs", str(tmp_path)), ("abs/evil.txt", b"e")], "abs"),
        # chained symlinks that look harmless lexically: a -> d/b/.. with d/b -> ..
        ([_link("d/b", ".."), _link("a", "d/b/.."), ("a/evil.txt", b"e")], "'a'"),
        # hardlink to outside
        ([_link("hard", "../outside.txt", tarfile.LNKTYPE)], "hard"),
        ([("ok.txt", b"ok"), dev], "dev/null-ish"),
        ([fifo], "pipe"),
        ([("../evil.txt", b"e")], "../evil.txt"),
        ([(str(tmp_path / "evil-abs.txt"), b"e")], "evil-abs.txt"),
    ]


@pytest.mark.parametrize("case", range(8))
def test_unsafe_tar_refused(tmp_path: Path, case: int) -> None:
    (tmp_path / "work").mkdir()
    members, member = _unsafe_tar_cases(tmp_path)[case]
    archive = _tar(tmp_path / "work" / "evil.tar", members)
    _assert_refused(archive, tmp_path, member)


def test_tar_internal_symlink_allowed(tmp_path: Path) -> None:
    archive = _tar(
        tmp_path / "ok.tar.gz",
        [("top/real/f.txt", b"f"), _link("top/alias", "real"), _link("top/up", "../top/real")],
        "w:gz",
    )
    extract(archive, tmp_path / "out")
    assert (tmp_path / "out/top/alias/f.txt").read_bytes() == b"f"
    assert os.readlink(tmp_path / "out/top/alias") == "real"


def _seven_scenes_like(path: Path) -> Path:
    """heads.zip with heads/seq-01.zip (own top folder), heads/seq-02.tar.gz (none)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("seq-01/", b"")
        zf.writestr("seq-01/frame-000000.color.png", b"png0")
        zf.writestr("seq-01/frame-000000.pose.txt", b"pose0")
    seq01 = buf.getvalue()
    seq02 = path.parent / "seq-02.tar.gz"
    _tar(seq02, [("frame-000000.color.png", b"png2")], "w:gz")
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("heads/seq-01.zip", seq01)
        zf.write(seq02, "heads/seq-02.tar.gz")
        zf.writestr("heads/TestSplit.txt", b"sequence1\n")
    seq02.unlink()
    return path


def test_nested_extraction_layout(server: tuple[Path, str], tmp_path: Path) -> None:
    root, base = server
    archive = _seven_scenes_like(root / "heads.zip")
    dest_zip = tmp_path / "dl" / "heads.zip"
    download(f"{base}/heads.zip", dest_zip, sha256=_sha(archive), progress=False)
    dest = tmp_path / "7scenes"

    entries = extract(dest_zip, dest, nested=True)

    assert entries == [dest / "heads"]
    assert (dest / "heads/seq-01/frame-000000.color.png").read_bytes() == b"png0"
    assert (dest / "heads/seq-01/frame-000000.pose.txt").read_bytes() == b"pose0"
    assert (dest / "heads/seq-02/frame-000000.color.png").read_bytes() == b"png2"
    assert (dest / "heads/TestSplit.txt").exists()
    assert not (dest / "heads/seq-01/seq-01").exists()
    assert sorted(p.name for p in (dest / "heads").iterdir()) == [
        "TestSplit.txt",
        "seq-01",
        "seq-02",
    ]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_nested_without_flag_keeps_inner_archives(tmp_path: Path) -> None:
    archive = _seven_scenes_like(tmp_path / "heads.zip")
    extract(archive, tmp_path / "out")
    assert (tmp_path / "out/heads/seq-01.zip").is_file()
    assert not (tmp_path / "out/heads/seq-01").exists()


def test_nested_unsafe_inner_archive_refused(tmp_path: Path) -> None:
    inner = io.BytesIO()
    with zipfile.ZipFile(inner, "w") as zf:
        zf.writestr(zipfile.ZipInfo("../../evil.txt"), b"evil")
    (tmp_path / "work").mkdir()
    outer = tmp_path / "work" / "outer.zip"
    with zipfile.ZipFile(outer, "w") as zf:
        zf.writestr("top/ok.txt", b"ok")
        zf.writestr("top/inner.zip", inner.getvalue())
    before = _snapshot(tmp_path)
    with pytest.raises(UnsafeArchiveError, match="evil.txt"):
        extract(outer, tmp_path / "work" / "out", nested=True)
    assert _snapshot(tmp_path) == before
