"""Tests for descloc.datasets.archives: safe zip/tar extraction, nested archives."""

from __future__ import annotations

import io
import os
import tarfile
import zipfile
from pathlib import Path

import pytest
from fixtures.archive_files import make_tar, make_zip, payload, sha256_of

from descloc.datasets.archives import UnsafeArchiveError, extract
from descloc.datasets.fetch import DownloadError, download

# --------------------------------------------------------------------------- helpers


def _link(name: str, target: str, kind: bytes = tarfile.SYMTYPE) -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type = kind
    info.linkname = target
    return info


def _snapshot(root: Path) -> set[str]:
    """All paths (files, dirs, links) under ``root``, relative."""
    return {str(p.relative_to(root)) for p in root.rglob("*")}


# --------------------------------------------------------------------------- extraction


@pytest.mark.parametrize(
    "mode,suffix", [("w", ".tar"), ("w:gz", ".tgz"), ("w:bz2", ".tar.bz2"), ("w:xz", ".tar.xz")]
)
def test_tar_variants_sniffed_by_content(tmp_path: Path, mode: str, suffix: str) -> None:
    archive = make_tar(tmp_path / f"a{suffix}", [("top/x.txt", b"x"), ("top/y/z.txt", b"z")], mode)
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
        make_zip(archive, {"top/a.bin": payload()})
    elif kind == "tar.gz":
        make_tar(archive, [("top/a.bin", payload())], "w:gz")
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
    archive = make_zip(tmp_path / "a.zip", {"new.txt": b"new"})
    dest = tmp_path / "out"
    (dest / "old").mkdir(parents=True)
    (dest / "old" / "old.txt").write_text("old")
    assert extract(archive, dest) == [dest / "new.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.zip", "out"]


def test_archive_inside_dest_is_refused(tmp_path: Path) -> None:
    (tmp_path / "out").mkdir()
    archive = make_zip(tmp_path / "out" / "a.zip", {"x.txt": b"x"})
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
    archive = make_zip(tmp_path / "work" / "evil.zip", members)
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
    archive = make_tar(tmp_path / "work" / "evil.tar", members)
    _assert_refused(archive, tmp_path, member)


def test_tar_internal_symlink_allowed(tmp_path: Path) -> None:
    archive = make_tar(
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
    make_tar(seq02, [("frame-000000.color.png", b"png2")], "w:gz")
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
    download(f"{base}/heads.zip", dest_zip, sha256=sha256_of(archive), progress=False)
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


@pytest.mark.parametrize(
    "names",
    [["top/a", "top/a/b"], ["top/a/b", "top/a"], ["top/a", "top/a/"], ["top/a/", "top/a"]],
    ids=["file-then-under-it", "under-it-then-file", "file-then-folder", "folder-then-file"],
)
@pytest.mark.parametrize("kind", ["zip", "tar"])
def test_a_member_that_is_both_file_and_folder_is_an_input_error(
    tmp_path: Path, kind: str, names: list[str]
) -> None:
    """An archive with a file ``a`` and a file ``a/b`` (or a folder ``a/``) cannot be
    extracted: a DownloadError naming both members, before anything is written (was an
    OSError traceback from the middle of the extraction)."""
    (tmp_path / "work").mkdir()
    if kind == "zip":
        archive = make_zip(tmp_path / "work" / "clash.zip", {n: b"x" for n in names})
    else:
        members: list = []
        for n in names:
            if n.endswith("/"):
                info = tarfile.TarInfo(n.rstrip("/"))
                info.type = tarfile.DIRTYPE
                members.append(info)
            else:
                members.append((n, b"x"))
        archive = make_tar(tmp_path / "work" / "clash.tar", members)
    before = _snapshot(tmp_path)
    dest = tmp_path / "work" / "out"
    with pytest.raises(DownloadError) as err:
        extract(archive, dest)
    msg = str(err.value)
    assert str(archive) in msg and "'top/a'" in msg and "is a file" in msg, msg
    assert _snapshot(tmp_path) == before and not dest.exists()


def test_a_killed_extraction_s_temporary_folders_are_removed_by_the_next(tmp_path: Path) -> None:
    """An extraction killed mid-way (SIGKILL: no clean-up) leaves its hidden temporary
    folder, or the old destination moved aside, beside the destination; the next extraction
    into it removes them, and leaves another destination's alone."""
    archive = make_zip(tmp_path / "a.zip", {"top/x.txt": b"x"})
    work = tmp_path / "work"
    stale = [work / ".out.k2x_9qab.tmp", work / ".out.old-0a1b2c3d"]
    others = [work / ".out2.abcdefgh.tmp", work / ".other.old-0a1b2c3d", work / ".out.keep"]
    for p in stale + others:
        (p / "top").mkdir(parents=True)
        (p / "top" / "half.bin").write_bytes(b"half")
    assert extract(archive, work / "out") == [work / "out" / "top"]
    assert sorted(p.name for p in work.iterdir()) == sorted(["out", *(p.name for p in others)])
