"""Dataset download over HTTP(S) or file:// with a SHA-256 check (extraction: archives.py).

:func:`download` writes to a temporary sibling and renames it onto the destination only once
the data matches the given SHA-256 or, without one, is a complete zip or tar archive
(:func:`descloc.datasets.archives.archive_problem`); a failure raises :class:`DownloadError`
naming the URL, the destination and how to place the file there by hand. The temporary of a
download that was killed is removed by the next download of that file.
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import urllib.parse
import urllib.request
from pathlib import Path

import requests
from tqdm import tqdm

from descloc.datasets.archives import archive_problem, sniff_non_archive
from descloc.errors import DownloadError
from descloc.utils.io import TEMP_PART, atomic_path, remove_leftovers

logger = logging.getLogger(__name__)

_CHUNK = 1 << 20
_SHA256_RE = re.compile(r"^[0-9a-f]{64}$")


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
    complete, readable zip or tar (gz/bz2/xz) archive
    (:func:`descloc.datasets.archives.archive_problem`); otherwise
    DownloadError says what the data looks like and nothing is left at ``dest``."""
    dest = Path(dest)
    expected = _normalize_digest(sha256) if sha256 is not None else None
    remove_leftovers(dest, rf"{TEMP_PART}\.tmp")  # a killed download's (utils.io.atomic_path)
    stale_note = ""
    if dest.is_file():
        if expected is None:
            logger.info("%s already exists (no SHA-256 given); skipping download of %s", dest, url)
            return dest
        actual = sha256_file(dest)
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
            looks = sniff_non_archive(tmp)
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


def _progress_bar(total: int | None, dest: Path, progress: bool) -> tqdm:
    """A byte counter for the download of ``dest`` (``total`` bytes, where known)."""
    return tqdm(
        total=total,
        unit="B",
        unit_scale=True,
        unit_divisor=1024,
        desc=dest.name,
        disable=not progress,
    )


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
                _progress_bar(total, dest, progress) as bar,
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
        _progress_bar(os.fstat(fin.fileno()).st_size, dest, progress) as bar,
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


def sha256_file(path: Path) -> str:
    """Return the hex SHA-256 of a file."""
    sha = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            sha.update(chunk)
    return sha.hexdigest()


def _abs(path: Path) -> str:
    """Absolute, normalized form of ``path`` (without resolving symlinks)."""
    return os.path.abspath(path)
