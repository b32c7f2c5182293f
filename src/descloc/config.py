"""Configuration: schema validation with defaults, per-dataset parameters, source paths.

The workflow calls :func:`load_config` when it is parsed, so an unknown key, a wrong type or
an unknown format stops it at once with a message that names the key.
"""

from __future__ import annotations

import copy
import hashlib
import math
import os
import posixpath
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from jsonschema import Draft202012Validator, validators
from jsonschema.exceptions import ValidationError

from descloc.errors import InputError

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "workflow" / "schemas" / "config.schema.yaml"


class ConfigError(InputError):
    """A configuration problem; the message names the key or path."""


def _with_defaults(cls: type) -> type:
    validate_properties = cls.VALIDATORS["properties"]

    def set_defaults(validator: Any, properties: Any, instance: Any, schema: Any) -> Iterator[Any]:
        if isinstance(instance, dict):
            for prop, sub in properties.items():
                if isinstance(sub, dict) and "default" in sub:
                    instance.setdefault(prop, copy.deepcopy(sub["default"]))
        yield from validate_properties(validator, properties, instance, schema)

    return validators.extend(cls, {"properties": set_defaults})


_DefaultFilling = _with_defaults(Draft202012Validator)


def _strip_defaults(schema: Any) -> Any:
    if isinstance(schema, dict):
        return {k: _strip_defaults(v) for k, v in schema.items() if k != "default"}
    if isinstance(schema, list):
        return [_strip_defaults(v) for v in schema]
    return schema


def _key(path: Any) -> str:
    return ".".join(str(p) for p in path) or "<top level>"


def _describe(err: ValidationError, prefix: str = "") -> str:
    where = _key([*([prefix] if prefix else []), *err.absolute_path])
    if err.validator == "additionalProperties":
        extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
        known = ", ".join(sorted(err.schema.get("properties", {})))
        return f"unknown key {where}.{extra[0] if extra else '?'} (known keys: {known})"
    if err.validator == "oneOf" and where.endswith("source"):
        return f"{where}: give path, download (or both), or generate"
    if err.validator == "oneOf" and where.endswith("scan_initial"):
        return (
            f"{where}: give scale, rotation_wxyz and translation, or model_points and "
            "scan_points (not both forms)"
        )
    if err.validator == "propertyNames":
        return f"{where}: invalid dataset name {err.instance!r} (use a-z, 0-9, _)"
    return f"{where}: {err.message}"


def _validate(validator: Any, instance: Any, prefix: str, source: str) -> None:
    errors = sorted(validator.iter_errors(instance), key=lambda e: list(e.absolute_path))
    if errors:
        # the deepest error is the most specific one; at one depth, an unknown key (a typo)
        err = max(
            errors,
            key=lambda e: (len(list(e.absolute_path)), e.validator == "additionalProperties"),
        )
        raise ConfigError(f"Invalid configuration ({source}): {_describe(err, prefix)}")


def _non_finite(value: Any, path: list[Any]) -> tuple[str, float] | None:
    """The first float of ``value`` (mappings and lists walked in order) that is NaN or
    infinite, as its dotted key and the value; None if every one is finite. The schema
    cannot say it: NaN passes every minimum and maximum, infinity every minimum."""
    if isinstance(value, float) and not math.isfinite(value):
        return _key(path), value
    if isinstance(value, Mapping):
        items: Iterator[tuple[Any, Any]] = iter(value.items())
    elif isinstance(value, list | tuple):
        items = enumerate(value)
    else:
        return None
    for k, v in items:
        found = _non_finite(v, [*path, k])
        if found is not None:
            return found
    return None


def load_schema(path: Path = SCHEMA_PATH) -> dict[str, Any]:
    # libyaml's safe loader where PyYAML has it: the same mapping, 7x faster (0.17 s -> 0.02 s
    # for this schema, read at every load_config)
    with open(path) as f:
        schema: dict[str, Any] = yaml.load(f, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    return schema


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` laid on ``base``, mappings merged key by key (a dataset's ``overrides`` on
    ``params``, a later config file on an earlier one)."""
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


@dataclass(frozen=True)
class Config:
    """A validated configuration with defaults filled in."""

    raw: dict[str, Any]
    base_dir: Path  # what relative paths in the configuration are relative to

    @property
    def datasets(self) -> list[str]:
        return list(self.raw["datasets"])

    @property
    def seed(self) -> int:
        return int(self.raw["seed"])

    @property
    def data_root(self) -> Path:
        return (self.base_dir / self.raw["data_root"]).resolve()

    @property
    def resources_dir(self) -> Path:
        """Downloads, relative to the working directory (like results/)."""
        return Path("resources")

    def dataset(self, name: str) -> dict[str, Any]:
        if name not in self.raw["datasets"]:
            raise ConfigError(f"Unknown dataset {name!r} (configured: {', '.join(self.datasets)})")
        entry: dict[str, Any] = self.raw["datasets"][name]
        return entry

    def params(self, name: str) -> dict[str, Any]:
        """Stage parameters of dataset ``name``: defaults, then ``params``, then overrides."""
        return merge(self.raw["params"], self.dataset(name)["overrides"])

    def source_kind(self, name: str) -> str:
        """'path', 'download' or 'generate': with both a path and downloads, 'path' where
        that folder exists (a local copy, e.g. ../shared/data), else 'download'."""
        source = self.dataset(name)["source"]
        if "generate" in source:
            return "generate"
        if "path" in source and ("download" not in source or self.source_path(name).is_dir()):
            return "path"
        return "download"

    def source_path(self, name: str) -> Path:
        """The local folder of a ``path`` dataset (absolute, or relative to data_root)."""
        p = Path(os.path.expanduser(self.dataset(name)["source"]["path"]))
        return p if p.is_absolute() else self.data_root / p

    def downloads(self, name: str) -> list[dict[str, Any]]:
        """The archives of a ``download`` dataset, each with url, sha256 and filename.

        ``filename`` is the item's own, else the last component of the URL's path (no query).
        Names are unique within a dataset, ignoring case: a name taken from a URL that an
        explicit ``filename`` or an earlier download already has gets ``-`` and the first 8
        hex digits of the SHA-256 of its URL before its archive suffix (``data.zip`` ->
        ``data-1a2b3c4d.zip``). ConfigError, naming the key: a name that is empty, starts with
        ``.`` or holds ``/``, ``\\`` or NUL; two explicit filenames that coincide.
        """
        import urllib.parse

        suffixes = (".tar.gz", ".tar.bz2", ".tar.xz", ".tgz", ".tbz2", ".txz", ".tar", ".zip")
        key = f"datasets.{name}.source.download"
        entries = self.dataset(name)["source"]["download"]

        def problem(filename: str) -> str | None:
            if filename in ("", ".", ".."):
                return "is empty, '.' or '..'"
            if filename.startswith("."):
                return "starts with '.'"
            if any(c in filename for c in "/\\\x00"):
                return "contains '/', '\\' or a NUL byte"
            return None

        explicit: dict[str, int] = {}
        for i, entry in enumerate(entries):
            filename = entry.get("filename")
            if filename is None:
                continue
            why = problem(filename)
            if why:
                raise ConfigError(f"{key}.{i}.filename: {filename!r} {why}")
            first = explicit.setdefault(filename.casefold(), i)
            if first != i:
                raise ConfigError(
                    f"{key}.{i}.filename: {filename!r} is also the filename of {key}.{first} "
                    f"(names are compared ignoring case); give each download of dataset "
                    f"{name!r} its own filename"
                )
        taken = set(explicit)
        items = []
        for i, entry in enumerate(entries):
            url = entry["url"]
            filename = entry.get("filename")
            if filename is None:
                filename = urllib.parse.urlsplit(url).path.rstrip("/").rsplit("/", 1)[-1]
                why = problem(filename)
                if why:
                    raise ConfigError(
                        f"{key}.{i}.url: the file name {filename!r} taken from {url!r} {why}; "
                        f"give this download a `filename`"
                    )
                if filename.casefold() in taken:
                    suffix = next(
                        (x for x in suffixes if filename.lower().endswith(x) and filename != x),
                        os.path.splitext(filename)[1],
                    )
                    stem = filename[: len(filename) - len(suffix)]
                    tag = hashlib.sha256(url.encode()).hexdigest()[:8]
                    filename = f"{stem}-{tag}{filename[len(stem) :]}"
                    if filename.casefold() in taken:
                        raise ConfigError(
                            f"{key}.{i}.url: {url!r} gives the same file name as another "
                            f"download of dataset {name!r} (is it listed twice?); give it a "
                            f"`filename`"
                        )
                taken.add(filename.casefold())
            items.append({"url": url, "sha256": entry["sha256"], "filename": filename})
        return items

    def has_ground_truth(self, name: str) -> bool:
        """Whether dataset ``name`` comes with ground-truth poses, hence errors and tables,
        as its ingestion will find: a plain folder (format ``folder``) has none, a ``photos``
        folder has them where it holds ``ground_truth.csv``, every other format has them.
        Known when the workflow is parsed, so the DAG can stop before the error tables."""
        fmt = self.dataset(name)["format"]
        if fmt == "folder":
            return False
        if fmt == "photos" and self.source_kind(name) == "path":
            return (self.dataset_root(name) / "ground_truth.csv").is_file()
        return True

    def source_listing(self, name: str) -> str:
        """What a local (``path``) dataset's folder holds, as one digest: the SHA-256 of every
        file's relative path and size, sorted ("" for downloaded or generated datasets,
        whose folders are other rules' outputs). Rule ``ingest`` takes it as a parameter,
        so that adding, removing or resizing a photo re-ingests the dataset (and re-runs
        what follows), while a copy of the same folder with new modification times does not.
        A file edited in place to the same size is not seen: ``--forcerun ingest``."""
        if self.source_kind(name) != "path":
            return ""
        root = self.dataset_root(name)
        digest = hashlib.sha256()
        entries = []
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames.sort()
            for f in filenames:
                path = Path(dirpath) / f
                try:
                    size = path.stat().st_size
                except OSError:  # a dangling link: ingestion will name it
                    size = -1
                entries.append(f"{path.relative_to(root).as_posix()}\t{size}")
        for entry in sorted(entries):
            digest.update(entry.encode() + b"\n")
        return digest.hexdigest()

    def dataset_root(self, name: str, *, scene_dir: Path | None = None) -> Path:
        """The folder a format reader reads for dataset ``name``."""
        kind = self.source_kind(name)
        source = self.dataset(name)["source"]
        inner = source["root"]
        if kind == "path":
            # with downloads too, root is inside the archives; path is the dataset folder
            return self.source_path(name) / ("." if "download" in source else inner)
        if kind == "download":
            return self.resources_dir / name / "extracted" / inner
        if scene_dir is None:
            raise ConfigError(f"Dataset {name!r} is generated: its scene folder must be given")
        return scene_dir


#: config sections renamed so that a stage has one name (rule, step, package, section):
#: the old name -> the new one. The old names are read, with a warning, for one release.
RENAMED_SECTIONS: dict[str, str] = {"pairs": "train_pairs"}


def _renamed(section_map: Any, where: str, source: str) -> None:
    """Rename in place the RENAMED_SECTIONS of ``section_map`` (``params`` or a dataset's
    ``overrides``), each with a FutureWarning naming where it was; both names given is a
    ConfigError."""
    if not isinstance(section_map, dict):
        return  # the schema says what is wrong with it
    for old, new in RENAMED_SECTIONS.items():
        if old not in section_map:
            continue
        if new in section_map:
            raise ConfigError(
                f"Invalid configuration ({source}): {where}: both {old!r} and {new!r}; "
                f"{old!r} is the old name of {new!r}: keep {new!r} only"
            )
        warnings.warn(
            f"configuration ({source}): {where}.{old} is deprecated: the section is now "
            f"{where}.{new} (the old name is read until the next release)",
            FutureWarning,
            stacklevel=3,
        )
        section_map[new] = section_map.pop(old)


def load_config(
    config: Mapping[str, Any],
    *,
    base_dir: str | os.PathLike[str],
    source: str = "config",
    schema_path: Path = SCHEMA_PATH,
) -> Config:
    """Validate ``config`` (a dict, e.g. Snakemake's) against the schema and fill defaults."""
    schema = load_schema(schema_path)
    raw = copy.deepcopy(dict(config))
    # every number, in params and in every dataset's overrides alike, must be finite
    found = _non_finite(raw, [])
    if found is not None:
        key, value = found
        raise ConfigError(
            f"Invalid configuration ({source}): {key}: {value} is not a finite number "
            "(.nan and .inf are not allowed; give a number)"
        )
    _renamed(raw.get("params"), "params", source)
    for name, entry in (raw.get("datasets") or {}).items():
        if isinstance(entry, dict):
            _renamed(entry.get("overrides"), f"datasets.{name}.overrides", source)
    _validate(_DefaultFilling(schema), raw, "", source)
    overrides_validator = Draft202012Validator(_strip_defaults(schema["$defs"]["params"]))
    for name, entry in raw["datasets"].items():
        _validate(overrides_validator, entry["overrides"], f"datasets.{name}.overrides", source)
        if entry["format"] == "synthetic" and "generate" not in entry["source"]:
            raise ConfigError(
                f"Invalid configuration ({source}): datasets.{name}.source: "
                "format synthetic needs `generate: true`"
            )
        if entry["format"] != "synthetic" and "generate" in entry["source"]:
            raise ConfigError(
                f"Invalid configuration ({source}): datasets.{name}.source.generate: "
                f"only format synthetic is generated, not {entry['format']}"
            )
        root = entry["source"]["root"]
        inner = posixpath.normpath(root.replace("\\", "/"))
        if posixpath.isabs(inner) or inner == ".." or inner.startswith("../"):
            raise ConfigError(
                f"Invalid configuration ({source}): datasets.{name}.source.root: {root!r} "
                "leaves the folder it is in (the extracted archives, or source.path): give a "
                "relative folder inside it"
            )
    unknown = [t for t in raw["targets"] if t not in raw["datasets"]]
    if unknown:
        raise ConfigError(
            f"Invalid configuration ({source}): targets names unknown dataset {unknown[0]!r}"
        )
    cfg = Config(raw=raw, base_dir=Path(base_dir).resolve())
    for name, entry in raw["datasets"].items():
        if "download" in entry["source"]:
            try:
                cfg.downloads(name)  # unique, safe file names, checked at parse time
            except ConfigError as exc:
                raise ConfigError(f"Invalid configuration ({source}): {exc}") from None
    for name in raw["datasets"]:
        p = cfg.params(name)
        if p["localize"]["keypoint_positions"] == "observations" and (
            p["matcher"]["shortlist"] != "observations"
        ):
            raise ConfigError(
                f"Invalid configuration ({source}): datasets.{name}: "
                "localize.keypoint_positions observations needs matcher.shortlist "
                f"observations, not {p['matcher']['shortlist']} (or set "
                "localize.keypoint_positions to triangulated or cloud, the paper's)"
            )
    return cfg


def missing_source(cfg: Config, name: str) -> str | None:
    """Why a local dataset cannot be read (its path is missing), or None if it can."""
    if cfg.source_kind(name) != "path":
        return None
    path = cfg.source_path(name)
    if not path.exists():
        return (
            f"Dataset {name!r}: source.path {path} does not exist "
            f"(data_root is {cfg.data_root}; set it with --config data_root=DIR)"
        )
    root = cfg.dataset_root(name)
    if not root.is_dir():
        return f"Dataset {name!r}: source.root {root} is not a folder"
    return None


def load_config_files(
    paths: list[str | os.PathLike[str]],
    *,
    base_dir: str | os.PathLike[str],
    schema_path: Path = SCHEMA_PATH,
) -> Config:
    """:func:`load_config` of YAML files merged in order, each one's keys over the earlier
    ones' (mappings merged recursively, anything else replaced), as Snakemake merges its
    ``configfile:`` and ``--configfile`` files. A missing or malformed file is a ConfigError
    naming it."""
    merged: dict[str, Any] = {}
    for path in paths:
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"No configuration file at {path}")
        try:
            with open(path) as fh:
                data = yaml.safe_load(fh) or {}
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML ({err})") from None
        if not isinstance(data, Mapping):
            raise ConfigError(f"{path}: expected a mapping at the top level")
        merged = merge(merged, data)
    source = " + ".join(str(p) for p in paths)
    return load_config(merged, base_dir=base_dir, source=source, schema_path=schema_path)
