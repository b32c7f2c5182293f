"""Dataset download (HTTP(S) or file://) with SHA-256 checks, and safe zip/tar extraction."""

from __future__ import annotations

import bz2
import gzip
import hashlib
import logging
import lzma
import os
import re
import shutil
import tarfile
import tempfile
import urllib.parse
import urllib.request
import uuid
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import requests
from tqdm import tqdm

from descloc.errors import InputError
from descloc.utils.io import atomic_path

logger = logging.getLogger(__name__)

_CHUNK = 1 << 20
_MAX_NESTING = 8
_MAX_SYMLINK_HOPS = 40
_ARCHIVE_SUFFIXES = (".tar.gz", ".tar.bz2", ".tar.xz", ".tgz", ".tbz2", ".txz", ".tar", ".zip")
_DRIVE_RE = re.compile(r"^[A-Za-z]:")
_SHA256_RE = re.compile(r"^[0-9a-f]{64}$")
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


class DownloadError(InputError, RuntimeError):
    """A download, checksum or extraction step failed."""


class UnsafeArchiveError(DownloadError):
    """An archive member would escape the destination or is not a plain file/dir/safe link."""


class _CorruptArchiveError(DownloadError):
    """An archive cannot be read (unknown type, truncated, bad CRC)."""


# --------------------------------------------------------------------------- download


def download(
    url: str,
    dest: Path,
    *,
    sha256: str | None = None,
    timeout: float = 60.0,
    progress: bool = True,
) -> Path:
    """Fetch ``url`` to ``dest`` atomically; skip if present.

    Before the rename onto ``dest`` the data must match ``sha256`` or, without one, be a
    complete, readable zip or tar (gz/bz2/xz) archive (:func:`archive_problem`); otherwise
    DownloadError says what the data looks like and nothing is left at ``dest``."""
    dest = Path(dest)
    expected = _normalize_digest(sha256) if sha256 is not None else None
    stale_note = ""
    if dest.is_file():
        if expected is None:
            logger.info("%s already exists (no SHA-256 given); skipping download of %s", dest, url)
            return dest
        actual = _sha256_file(dest)
        if actual == expected:
            logger.info("%s already exists with matching SHA-256; skipping download", dest)
            return dest
        logger.warning(
            "%s exists but its SHA-256 is %s, expected %s; downloading it again",
            dest,
            actual,
            expected,
        )
        stale_note = f" (the existing file there has SHA-256 {actual}, which does not match)"

    logger.info("downloading %s -> %s", url, dest)
    with atomic_path(dest) as tmp:
        if urllib.parse.urlsplit(url).scheme.lower() == "file":
            digest = _fetch_file(url, dest, tmp, expected, progress, stale_note)
        else:
            digest = _fetch_http(url, dest, tmp, expected, timeout, progress, stale_note)
        if expected is not None and digest != expected:
            looks = _sniff_non_archive(tmp)
            raise DownloadError(
                f"SHA-256 mismatch for {url} (saved as {_abs(dest)}): expected {expected}, "
                f"got {digest}{f' (the downloaded data is {looks})' if looks else ''}; "
                f"the downloaded file was removed."
            )
        if expected is None:
            problem = archive_problem(tmp)
            if problem is not None:
                raise DownloadError(
                    _manual_message(
                        url,
                        dest,
                        f"the downloaded data is {problem}, not a complete zip or tar archive; "
                        f"nothing was saved under {_abs(dest)}",
                        expected,
                        stale_note,
                    )
                )
    logger.info("saved %s (SHA-256 %s)", dest, digest)
    return dest


def verify_sha256(path: Path, sha256: str) -> None:
    """Raise DownloadError unless the SHA-256 of ``path`` equals ``sha256``."""
    expected = _normalize_digest(sha256)
    actual = _sha256_file(Path(path))
    if actual != expected:
        raise DownloadError(f"SHA-256 mismatch for {path}: expected {expected}, got {actual}")


def _fetch_http(
    url: str,
    dest: Path,
    tmp: Path,
    expected: str | None,
    timeout: float,
    progress: bool,
    stale_note: str,
) -> str:
    """Stream an HTTP(S) URL into ``tmp`` and return its SHA-256."""
    sha = hashlib.sha256()
    written = 0
    try:
        with requests.get(url, stream=True, timeout=timeout) as resp:
            resp.raise_for_status()
            encoded = resp.headers.get("Content-Encoding", "identity").lower() not in (
                "",
                "identity",
            )
            total = None if encoded else _content_length(resp)
            with (
                open(tmp, "wb") as fh,
                tqdm(
                    total=total,
                    unit="B",
                    unit_scale=True,
                    unit_divisor=1024,
                    desc=dest.name,
                    disable=not progress,
                ) as bar,
            ):
                for chunk in resp.iter_content(chunk_size=_CHUNK):
                    fh.write(chunk)
                    sha.update(chunk)
                    written += len(chunk)
                    bar.update(len(chunk))
    except requests.HTTPError as exc:
        status = exc.response.status_code if exc.response is not None else "?"
        reason = exc.response.reason if exc.response is not None else str(exc)
        raise DownloadError(
            _manual_message(url, dest, f"HTTP {status} {reason}", expected, stale_note)
        ) from exc
    except requests.RequestException as exc:
        raise DownloadError(
            _manual_message(url, dest, f"{type(exc).__name__}: {exc}", expected, stale_note)
        ) from exc
    if total is not None and written != total:
        raise DownloadError(
            _manual_message(
                url, dest, f"incomplete download ({written} of {total} bytes)", expected, stale_note
            )
        )
    return sha.hexdigest()


def _fetch_file(
    url: str, dest: Path, tmp: Path, expected: str | None, progress: bool, stale_note: str
) -> str:
    """Copy a file:// URL into ``tmp`` and return its SHA-256."""
    parts = urllib.parse.urlsplit(url)
    if parts.netloc not in ("", "localhost"):
        raise DownloadError(
            _manual_message(
                url, dest, "remote file:// hosts are not supported", expected, stale_note
            )
        )
    src = Path(urllib.request.url2pathname(parts.path))
    sha = hashlib.sha256()
    try:
        fin = open(src, "rb")  # closed by the with-block below
    except OSError as exc:
        raise DownloadError(
            _manual_message(url, dest, f"{type(exc).__name__}: {exc}", expected, stale_note)
        ) from exc
    with (
        fin,
        open(tmp, "wb") as fout,
        tqdm(
            total=os.fstat(fin.fileno()).st_size,
            unit="B",
            unit_scale=True,
            unit_divisor=1024,
            desc=dest.name,
            disable=not progress,
        ) as bar,
    ):
        while chunk := fin.read(_CHUNK):
            fout.write(chunk)
            sha.update(chunk)
            bar.update(len(chunk))
    return sha.hexdigest()


def _manual_message(
    url: str, dest: Path, reason: str, expected: str | None, stale_note: str = ""
) -> str:
    """Explain a failed download and how to place the file by hand."""
    msg = (
        f"Could not download {url}: {reason}\n"
        f"You can download it by hand (e.g. in a browser) and place it at exactly\n"
        f"  {_abs(dest)}\n"
        f"then re-run.{stale_note}"
    )
    if expected is not None:
        msg += f" The file must have SHA-256 {expected}."
    return msg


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
    looks = _sniff_non_archive(path)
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


def _sniff_non_archive(path: Path) -> str | None:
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


def _content_length(resp: requests.Response) -> int | None:
    """Return the Content-Length header as int, or None when absent/invalid."""
    value = resp.headers.get("Content-Length", "").strip()
    return int(value) if value.isdigit() else None


def _normalize_digest(sha256: str) -> str:
    """Lower-case and validate a hex SHA-256 digest."""
    digest = sha256.strip().lower()
    if not _SHA256_RE.match(digest):
        raise ValueError(f"not a hex SHA-256 digest: {sha256!r}")
    return digest


def _sha256_file(path: Path) -> str:
    """Return the hex SHA-256 of a file."""
    sha = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            sha.update(chunk)
    return sha.hexdigest()


def _abs(path: Path) -> str:
    """Absolute, normalized form of ``path`` (without resolving symlinks)."""
    return os.path.abspath(path)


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
        f"{exc}\nDelete {_abs(archive)} and re-run to download it again "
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
    looks = _sniff_non_archive(path)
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
