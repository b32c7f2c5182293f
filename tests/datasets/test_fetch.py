"""Tests for descloc.datasets.fetch: downloads from a hermetic HTTP server on 127.0.0.1 and
file:// URLs, SHA-256 and archive checks before anything is saved."""

from __future__ import annotations

import re
import socket
from pathlib import Path

import pytest
from fixtures.archive_files import make_tar, make_zip, payload, sha256_of

from descloc.datasets import fetch as dl
from descloc.datasets.archives import extract
from descloc.datasets.fetch import DownloadError, download

# --------------------------------------------------------------------------- helpers


def _free_port_socket() -> socket.socket:
    """A bound but non-listening socket: connecting to its port is refused."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    return sock


# --------------------------------------------------------------------------- download


def test_download_verify_extract_roundtrip(server: tuple[Path, str], tmp_path: Path) -> None:
    root, base = server
    archive = make_zip(root / "data.zip", {"data/a.txt": b"alpha", "data/sub/b.txt": b"beta"})
    digest = sha256_of(archive)
    dest = tmp_path / "dl" / "data.zip"

    out = download(f"{base}/data.zip", dest, sha256=digest.upper(), progress=False)

    assert out == dest and dest.read_bytes() == archive.read_bytes()
    assert sha256_of(dest) == digest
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
    archive = make_zip(root / "data.zip", {"a.txt": b"alpha"})
    digest = sha256_of(archive)
    raw = bytearray(archive.read_bytes())
    raw[40] ^= 0xFF
    archive.write_bytes(bytes(raw))
    dest = tmp_path / "dl" / "data.zip"

    with pytest.raises(DownloadError) as exc:
        download(f"{base}/data.zip", dest, sha256=digest, progress=False)

    msg = str(exc.value)
    assert f"{base}/data.zip" in msg and str(dest) in msg
    assert digest in msg and sha256_of(archive) in msg
    assert not dest.exists()
    assert list(dest.parent.iterdir()) == []


def test_sha256_mismatch_message(tmp_path: Path) -> None:
    src = tmp_path / "f.bin"
    src.write_bytes(b"x")
    path = tmp_path / "dl" / "f.bin"
    wrong = "0" * 64
    with pytest.raises(DownloadError) as exc:
        download(src.as_uri(), path, sha256=wrong, progress=False)
    msg = str(exc.value)
    assert str(path) in msg and wrong in msg and sha256_of(src) in msg
    assert not path.exists()
    with pytest.raises(ValueError):
        download(src.as_uri(), path, sha256="not-a-digest", progress=False)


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


def _assert_nothing_saved(dest: Path) -> None:
    """Neither the final file nor a temporary sibling of it is left behind."""
    assert not dest.exists()
    assert list(dest.parent.iterdir()) == []


def test_body_cut_short_without_content_length_is_not_saved(
    server: tuple[Path, str], tmp_path: Path
) -> None:
    root, base = server
    make_zip(root / "data.zip", {"data/a.bin": payload(), "data/b.bin": payload(1000)})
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
    make_tar(root / name, [("top/a.bin", payload()), ("top/b.bin", payload(3000))], mode)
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
        make_zip(src, {"top/a.bin": payload(), "top/b.txt": b"b"})
    elif kind == "empty-zip":
        make_zip(src, {})
    else:
        mode = {"tar": "w", "tar.gz": "w:gz", "tar.bz2": "w:bz2", "tar.xz": "w:xz"}[kind]
        make_tar(src, [("top/a.bin", payload()), ("top/b.txt", b"b")], mode)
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
    download(src.as_uri(), dest, sha256=sha256_of(src), progress=False)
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
    assert download("http://127.0.0.1:9/data.zip", dest, sha256=sha256_of(dest)) == dest
    assert download("http://127.0.0.1:9/data.zip", dest) == dest  # no digest: presence suffices
    assert dest.read_bytes() == b"already here"


def test_existing_mismatching_dest_is_replaced(server: tuple[Path, str], tmp_path: Path) -> None:
    root, base = server
    (root / "data.bin").write_bytes(b"fresh")
    dest = tmp_path / "data.bin"
    dest.write_bytes(b"stale")
    download(f"{base}/data.bin", dest, sha256=sha256_of(root / "data.bin"), progress=False)
    assert dest.read_bytes() == b"fresh"


@pytest.mark.parametrize("present", [False, True], ids=["fetched", "already-there"])
def test_a_killed_download_s_temporary_file_is_removed_by_the_next(
    tmp_path: Path, present: bool
) -> None:
    """A download killed mid-way (SIGKILL: no clean-up) leaves its hidden temporary beside
    the destination, possibly gigabytes; the next download of that file removes it, and
    leaves the temporaries of other files (a parallel download) alone."""
    src = make_zip(tmp_path / "src.zip", {"d/a.txt": b"alpha"})
    dest = tmp_path / "dl" / "data.zip"
    dest.parent.mkdir()
    stale = [dest.with_name(".data.zip.k2x_9qab.tmp"), dest.with_name(".data.zip.00000000.tmp")]
    others = [
        dest.with_name(".data.zip.x.zip.abcdefgh.tmp"),
        dest.with_name(".other.zip.abcdefgh.tmp"),
    ]
    for p in stale + others:
        p.write_bytes(b"half a download")
    if present:
        dest.write_bytes(src.read_bytes())
    download(src.as_uri(), dest, sha256=sha256_of(src), progress=False)
    assert dest.read_bytes() == src.read_bytes()
    assert sorted(p.name for p in dest.parent.iterdir()) == sorted(
        ["data.zip", *(p.name for p in others)]
    )
