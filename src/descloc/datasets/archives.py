"""Safe zip/tar extraction of downloaded datasets, and the checks that an archive is complete.

:func:`extract` checks every member before anything is written (no absolute, drive-letter or
'..' names, no device files or FIFOs, no symlink or hardlink leading outside the destination,
also through other symlinks of the archive), extracts into a temporary sibling of the
destination and only then replaces the destination (removing first what an extraction into
it that was killed left beside it); with ``nested=True`` the archives found
inside (by their suffix) are extracted next to themselves, recursively. An archive's type is
sniffed from its content, not from its name. :func:`archive_problem` says what is wrong with a
file that should be a complete zip or tar (gz/bz2/xz); :func:`descloc.datasets.fetch.download`
checks downloads without a SHA-256 with it. Errors are
:class:`~descloc.errors.DownloadError` (one error type for getting a dataset onto disk).
"""

from __future__ import annotations

import bz2
import gzip
import logging
import lzma
import os
import re
import shutil
import tarfile
import tempfile
import uuid
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from descloc.errors import DownloadError
from descloc.utils.io import TEMP_PART, remove_leftovers

logger = logging.getLogger(__name__)

_CHUNK = 1 << 20  # bytes read at once when reading a compressed stream through
_MAX_NESTING = 8
_MAX_SYMLINK_HOPS = 40
_ARCHIVE_SUFFIXES = (".tar.gz", ".tar.bz2", ".tar.xz", ".tgz", ".tbz2", ".txz", ".tar", ".zip")
_DRIVE_RE = re.compile(r"^[A-Za-z]:")
_CORRUPT_ERRORS = (
    zipfile.BadZipFile,
    tarfile.TarError,
    EOFError,
    zlib.error,
    lzma.LZMAError,
    gzip.BadGzipFile,
)
# compressed-tar magic numbers -> (description, opener)
_COMPRESSED: dict[bytes, tuple[str, Callable[..., Any]]] = {
    b"\x1f\x8b": ("gzip-compressed tar", gzip.open),
    b"BZh": ("bzip2-compressed tar", bz2.open),
    b"\xfd7zXZ\x00": ("xz-compressed tar", lzma.open),
}


class UnsafeArchiveError(DownloadError):
    """An archive member would escape the destination or is not a plain file/dir/safe link."""


class _CorruptArchiveError(DownloadError):
    """An archive cannot be read (unknown type, truncated, bad CRC)."""


# --------------------------------------------------------------------------- archive checks


def archive_problem(path: Path) -> str | None:
    """What is wrong with ``path`` as an archive, or None if it is a complete, readable zip or
    tar (plain, gz, bz2, xz): every zip member's CRC and every tar member is read through, and
    a compressed tar's stream to its end."""
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(8)
    if not head:
        return "empty (0 bytes)"
    for magic, (what, opener) in _COMPRESSED.items():
        if head.startswith(magic):
            return _tar_problem(path, what, opener)
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06", b"PK\x07\x08")):
        return _zip_problem(path)
    if _has_tar_magic(path) or tarfile.is_tarfile(path):
        return _tar_problem(path, "tar", open)
    if zipfile.is_zipfile(path):  # e.g. a zip with data in front (self-extracting)
        return _zip_problem(path)
    looks = sniff_non_archive(path)
    return looks or f"not a zip or tar archive (it starts with {_head_repr(path)})"


def _zip_problem(path: Path) -> str | None:
    """None if the zip's central directory and every member's CRC are readable."""
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except (*_CORRUPT_ERRORS, OSError, ValueError, RuntimeError, NotImplementedError) as exc:
        return f"a truncated or corrupt zip archive ({exc})"
    if bad is not None:
        return f"a corrupt zip archive (member {bad!r} fails its CRC check)"
    return None


def _tar_problem(path: Path, what: str, opener: Callable[..., Any]) -> str | None:
    """None if every tar member, the end-of-archive block and (compressed) the whole stream
    read cleanly."""
    try:
        with opener(path, "rb") as raw:
            with tarfile.open(fileobj=raw, mode="r:") as tf:
                for _member in tf:
                    pass
                end = tf.offset
            raw.seek(end)
            block = raw.read(tarfile.BLOCKSIZE)
            if len(block) < tarfile.BLOCKSIZE or block.count(0) != tarfile.BLOCKSIZE:
                return f"a truncated or corrupt {what} archive (it ends without the tar end marker)"
            while raw.read(_CHUNK):
                pass
    except (*_CORRUPT_ERRORS, OSError) as exc:
        return f"a truncated or corrupt {what} archive ({exc})"
    return None


def _has_tar_magic(path: Path) -> bool:
    """True if ``path`` has the POSIX/GNU tar magic of a first header block."""
    with open(path, "rb") as fh:
        fh.seek(257)
        return fh.read(5) == b"ustar"


def sniff_non_archive(path: Path) -> str | None:
    """Name what an obviously wrong download is (empty, HTML, XML, JSON), else None."""
    with open(path, "rb") as fh:
        head = fh.read(1024)
    if not head:
        return "empty (0 bytes)"
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n").lower()
    if text.startswith(b"<") and (b"<!doctype html" in text or b"<html" in text):
        return "an HTML page (an error or sign-in page served instead of the file?)"
    if text.startswith(b"<?xml"):
        return "an XML document (an error message served instead of the file?)"
    if text.startswith((b"{", b"[")) and b'"' in text:
        return "a JSON document (an error message served instead of the file?)"
    return None


def _head_repr(path: Path, n: int = 32) -> str:
    """The first ``n`` bytes of ``path``, for a message."""
    with open(path, "rb") as fh:
        return repr(fh.read(n))


# --------------------------------------------------------------------------- extraction


def extract(archive: Path, dest_dir: Path, *, nested: bool = False) -> list[Path]:
    """Safely extract a zip/tar ``archive`` into ``dest_dir`` (replaced atomically)."""
    archive = Path(archive)
    dest_dir = Path(dest_dir)
    if not archive.is_file():
        raise DownloadError(f"archive not found: {archive}")
    if _is_within(archive.resolve(), dest_dir.resolve()):
        raise DownloadError(
            f"archive {archive} lies inside the extraction directory {dest_dir}, "
            f"which would be replaced; extract it elsewhere"
        )
    try:
        kind = _archive_kind(archive)
    except _CorruptArchiveError as exc:
        raise DownloadError(_delete_advice(archive, exc)) from exc
    made: list[Path] = []

    def make_tmp() -> Path:
        """Create the temporary sibling of ``dest_dir`` (only once all members passed checks)."""
        dest_dir.parent.mkdir(parents=True, exist_ok=True)
        made.append(
            Path(tempfile.mkdtemp(prefix=f".{dest_dir.name}.", suffix=".tmp", dir=dest_dir.parent))
        )
        return made[0]

    # what a killed extraction into dest_dir left: its temporary folder, the old dest_dir
    remove_leftovers(dest_dir, rf"{TEMP_PART}\.tmp", r"old-[0-9a-f]{8}")
    logger.info("extracting %s -> %s", archive, dest_dir)
    try:
        try:
            _extract_checked(archive, make_tmp, kind)
        except _CorruptArchiveError as exc:
            raise DownloadError(_delete_advice(archive, exc)) from exc
        if nested:
            _extract_nested(made[0])
        _replace_dir(made[0], dest_dir)
    except BaseException:
        for tmp in made:
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    return sorted(dest_dir.iterdir())


def _delete_advice(archive: Path, exc: Exception) -> str:
    """``exc``'s message plus what to do about a bad archive on disk."""
    return (
        f"{exc}\nDelete {os.path.abspath(archive)} and re-run to download it again "
        f"(or place a good copy there by hand)."
    )


def _archive_kind(path: Path) -> str:
    """Return 'zip' or 'tar' by sniffing the content; DownloadError otherwise."""
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head in (b"PK\x03\x04", b"PK\x05\x06"):
        return "zip"
    if tarfile.is_tarfile(path):
        return "tar"
    if zipfile.is_zipfile(path):
        return "zip"
    looks = sniff_non_archive(path)
    raise _CorruptArchiveError(
        f"{path}: {f'not an archive but {looks}' if looks else 'unknown archive type'} "
        f"(expected zip, tar, tar.gz, tar.bz2 or tar.xz)"
    )


def _extract_checked(
    archive: Path, make_out: Callable[[], Path], kind: str
) -> list[tuple[list[str], bool]]:
    """Check every member, then extract into the dir ``make_out()`` creates; return members."""
    try:
        if kind == "zip":
            with zipfile.ZipFile(archive) as zf:
                infos = zf.infolist()
                members = [(_check_name(archive, i.filename), i.is_dir()) for i in infos]
                _check_clashes(archive, [(p, "dir" if d else "file") for p, d in members])
                zf.extractall(make_out())
            return members
        with tarfile.open(archive, "r:*") as tf:
            tinfos = tf.getmembers()
            members = _check_tar_members(archive, tinfos)
            if hasattr(tarfile, "data_filter"):
                tf.extractall(make_out(), members=tinfos, filter="data")
            else:  # pragma: no cover - Python without PEP 706 filters
                tf.extractall(make_out(), members=tinfos)
            return members
    except UnsafeArchiveError:
        raise
    except tarfile.FilterError as exc:
        raise UnsafeArchiveError(f"unsafe member in archive {archive}: {exc}") from exc
    except _CORRUPT_ERRORS as exc:
        raise _CorruptArchiveError(f"corrupt or unreadable archive {archive}: {exc}") from exc


def _check_name(archive: Path, name: str) -> list[str]:
    """Return the path components of member ``name``; refuse absolute/drive/'..' names."""
    if "\x00" in name:
        raise UnsafeArchiveError(f"archive {archive}: member {name!r} contains a NUL byte")
    norm = name.replace("\\", "/")
    if norm.startswith("/"):
        raise UnsafeArchiveError(f"archive {archive}: member {name!r} has an absolute path")
    if _DRIVE_RE.match(norm):
        raise UnsafeArchiveError(f"archive {archive}: member {name!r} has a drive letter")
    parts = [p for p in norm.split("/") if p not in ("", ".")]
    if ".." in parts:
        raise UnsafeArchiveError(f"archive {archive}: member {name!r} contains '..'")
    return parts


def _check_tar_members(archive: Path, infos: list[tarfile.TarInfo]) -> list[tuple[list[str], bool]]:
    """Validate all tar members (names, types, link targets) before anything is extracted."""
    members: list[tuple[list[str], bool]] = []
    links: dict[tuple[str, ...], str] = {}
    seen: dict[tuple[str, ...], int] = {}
    for info in infos:
        parts = _check_name(archive, info.name)
        if not (info.isreg() or info.isdir() or info.issym() or info.islnk()):
            raise UnsafeArchiveError(
                f"archive {archive}: member {info.name!r} is a device file, FIFO or other "
                f"special entry"
            )
        key = tuple(parts)
        seen[key] = seen.get(key, 0) + 1
        if info.issym():
            links[key] = info.linkname
        members.append((parts, info.isdir()))
    _check_clashes(
        archive,
        [
            (parts, "dir" if info.isdir() else "link" if info.issym() else "file")
            for info, (parts, _) in zip(infos, members, strict=True)
        ],
    )
    for key in links:
        if seen[key] > 1:
            raise UnsafeArchiveError(
                f"archive {archive}: symlink member {'/'.join(key)!r} appears more than once"
            )
    for info, (parts, _) in zip(infos, members, strict=True):
        if _resolve(archive, info.name, parts[:-1], links) is None:
            raise UnsafeArchiveError(
                f"archive {archive}: member {info.name!r} is written through a symlink that "
                f"points outside the destination"
            )
        if info.issym() or info.islnk():
            target = info.linkname.replace("\\", "/")
            kind = "symlink" if info.issym() else "hardlink"
            if target.startswith("/") or _DRIVE_RE.match(target) or "\x00" in target:
                raise UnsafeArchiveError(
                    f"archive {archive}: {kind} member {info.name!r} points to absolute path "
                    f"{info.linkname!r}"
                )
            base = parts[:-1] if info.issym() else []
            if _resolve(archive, info.name, base + target.split("/"), links) is None:
                raise UnsafeArchiveError(
                    f"archive {archive}: {kind} member {info.name!r} -> {info.linkname!r} "
                    f"points outside the destination"
                )
    return members


def _check_clashes(archive: Path, members: list[tuple[list[str], str]]) -> None:
    """Refuse a member that is a file (or hardlink) where another member is a folder of
    that name or lies below it: ``a`` and ``a/b``, or ``a`` and ``a/``. Such an archive
    cannot be extracted (the second one fails on the first, or a folder silently stays a
    file). A symlink's name may be a path prefix: members are written through it, which
    :func:`_check_tar_members` checks."""
    files: dict[tuple[str, ...], str] = {}
    for parts, kind in members:
        if kind == "file" and parts:
            files.setdefault(tuple(parts), "/".join(parts))
    for parts, kind in members:
        below = parts if kind == "dir" else parts[:-1]
        for n in range(1, len(below) + 1):
            name = files.get(tuple(below[:n]))
            if name is not None:
                other = "/".join(parts) + ("/" if kind == "dir" else "")
                raise DownloadError(
                    f"archive {archive}: member {name!r} is a file, and member {other!r} "
                    f"needs a folder of that name; the archive cannot be extracted "
                    f"(a broken archive: get another copy)"
                )


def _resolve(
    archive: Path,
    member: str,
    parts: list[str],
    links: dict[tuple[str, ...], str],
    hops: list[int] | None = None,
) -> list[str] | None:
    """Resolve archive-relative ``parts`` through the archive's symlinks; None if it escapes."""
    hops = [0] if hops is None else hops
    out: list[str] = []
    for part in parts:
        if part in ("", "."):
            continue
        if part == "..":
            if not out:
                return None
            out.pop()
            continue
        out.append(part)
        target = links.get(tuple(out))
        if target is None:
            continue
        hops[0] += 1
        if hops[0] > _MAX_SYMLINK_HOPS:
            raise UnsafeArchiveError(f"archive {archive}: symlink loop at member {member!r}")
        target = target.replace("\\", "/")
        if target.startswith("/") or _DRIVE_RE.match(target):
            return None
        resolved = _resolve(archive, member, out[:-1] + target.split("/"), links, hops)
        if resolved is None:
            return None
        out = resolved
    return out


def _extract_nested(root: Path) -> None:
    """Extract archives found under ``root`` next to themselves, recursively, removing them."""
    queue = [(p, 1) for p in _find_archives(root)]
    while queue:
        inner, depth = queue.pop(0)
        if depth > _MAX_NESTING:
            raise DownloadError(f"archives nested more than {_MAX_NESTING} deep at {inner}")
        out = _extract_inner(inner)
        queue.extend((p, depth + 1) for p in _find_archives(out))


def _extract_inner(inner: Path) -> Path:
    """Extract one nested archive into a folder named after its stem; return that folder."""
    stem = _archive_stem(inner.name)
    assert stem is not None
    target = inner.parent / stem
    if target.exists() or target.is_symlink():
        raise DownloadError(f"cannot extract nested archive {inner}: {target} already exists")
    kind = _archive_kind(inner)
    tmp = Path(tempfile.mkdtemp(prefix=f".{stem}.", suffix=".tmp", dir=inner.parent))
    try:
        members = _extract_checked(inner, lambda: tmp, kind)
        src = tmp / stem
        if not (_single_top(members, stem) and src.is_dir() and not src.is_symlink()):
            src = tmp
        os.replace(src, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    inner.unlink()
    logger.info("extracted nested archive %s -> %s", inner, target)
    return target


def _single_top(members: list[tuple[list[str], bool]], stem: str) -> bool:
    """True if every member lies under one top-level folder named ``stem``."""
    tops: set[str] = set()
    for parts, is_dir in members:
        if not parts:
            continue
        if len(parts) == 1 and not is_dir:
            return False
        tops.add(parts[0])
    return tops == {stem}


def _find_archives(root: Path) -> list[Path]:
    """List regular (non-symlink) files under ``root`` with an archive suffix."""
    found: list[Path] = []
    if not root.is_dir():
        return found
    for dirpath, _dirnames, filenames in os.walk(root):
        for name in filenames:
            path = Path(dirpath, name)
            if _archive_stem(name) is not None and not path.is_symlink():
                found.append(path)
    return sorted(found)


def _archive_stem(name: str) -> str | None:
    """Strip a known archive suffix from ``name``; None if it has none."""
    lower = name.lower()
    for suffix in _ARCHIVE_SUFFIXES:
        if lower.endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return None


def _replace_dir(src: Path, dst: Path) -> None:
    """Move directory ``src`` onto ``dst``, replacing whatever ``dst`` was."""
    if not (dst.exists() or dst.is_symlink()):
        os.replace(src, dst)
        return
    backup = dst.with_name(f".{dst.name}.old-{uuid.uuid4().hex[:8]}")
    os.replace(dst, backup)
    try:
        os.replace(src, dst)
    except BaseException:
        os.replace(backup, dst)
        raise
    if backup.is_dir() and not backup.is_symlink():
        shutil.rmtree(backup)
    else:
        backup.unlink()


def _is_within(path: Path, root: Path) -> bool:
    """True if ``path`` equals or lies below ``root``."""
    return path == root or root in path.parents
