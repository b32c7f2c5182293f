"""The project's error types for known input problems.

A workflow step that meets one of these ends with one clear line naming the file, key or
image (:func:`descloc.utils.logs.step_logging`); any other exception is a bug and keeps its full
traceback in the job's log.
"""

from __future__ import annotations


class InputError(ValueError):
    """A known problem with the input (a file, a configuration key, an image, a dataset):
    the message names it and says what to do."""


class MissingInputError(InputError, FileNotFoundError):
    """A file or folder a step needs does not exist (the message names the path)."""


class DownloadError(InputError, RuntimeError):
    """A download, checksum or extraction step failed."""


__all__ = ["DownloadError", "InputError", "MissingInputError"]
