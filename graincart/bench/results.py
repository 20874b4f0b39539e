"""Benchmark results files: one JSON document per (policy, scenario, seed, episode).

Schema, version :data:`SCHEMA_VERSION` (every field required, no others allowed)::

    schema_version     int, == SCHEMA_VERSION
    graincart_version  str, the package version that produced the run
    policy             {name: str, kind: str (e.g. "planner", "ppo", "residual"),
                        path: str | null (model file; null for a policy without one),
                        train_seed: int >= 0 | null (the training run's seed; null for a
                        policy that was not trained, e.g. the planner)}
    scenario           {name: str, version: int | str, env_kwargs: object (JSON-serialisable)}
    seed               int >= 0, the env seed
    episode            int >= 0, the episode index under that seed
    metrics            {key: number | null} with exactly the keys of metrics.METRICS
    compute            {planner_ms_per_step: number >= 0 | null,
                        policy_ms_per_step: number >= 0 | null,
                        plan_s: number >= 0 | null}; per step: the planner's tracking
                        (reference + Samson) and the learned network (with its
                        normaliser); plan_s: the formation plan's solve time, once per
                        scenario. null = no planner / no learned policy in the loop (a
                        residual policy has all three)
    command            [str, ...], the exact command line that produced the run
    created            str, ISO 8601 time with a UTC offset
    host               {python: str, platform: str}

JSON has no NaN or infinity: :func:`write_result` writes every non-finite float as ``null``, so a
``null`` metric means "undefined" (see :mod:`graincart.bench.metrics`) or "non-finite" (e.g. an
infinite clearance). :func:`read_results` rejects ``NaN``/``Infinity`` tokens. Files are written
atomically, pretty-printed with sorted keys.

Version 2 files (before ``policy.train_seed``) are read as version 3 with ``train_seed`` null;
version 3 files (before the unload-cycle metrics, :data:`graincart.bench.metrics.CYCLE_KEYS`)
as version 4 with those metrics null.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
from collections.abc import Callable, Iterable, Mapping
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from graincart.atomic import atomic_path
from graincart.bench.metrics import CYCLE_KEYS, METRICS

SCHEMA_VERSION = 4


class ResultsError(ValueError):
    """A result is invalid or unreadable; the message names the file and the field."""


def _describe(value: Any) -> str:
    """``value`` and its type, for error messages."""
    return f"{value!r} ({type(value).__name__})"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _non_empty_str(value: Any) -> str | None:
    return None if isinstance(value, str) and value else "must be a non-empty str"


def _optional_str(value: Any) -> str | None:
    return None if value is None else _non_empty_str(value)


def _non_negative_int(value: Any) -> str | None:
    return None if _is_int(value) and value >= 0 else "must be an int >= 0"


def _optional_non_negative_int(value: Any) -> str | None:
    return None if value is None else _non_negative_int(value)


def _optional_number(value: Any) -> str | None:
    return None if value is None or _is_number(value) else "must be a number or null"


def _optional_non_negative_number(value: Any) -> str | None:
    ok = value is None or (_is_number(value) and value >= 0)
    return None if ok else "must be a number >= 0 or null"


def _schema_version(value: Any) -> str | None:
    ok = _is_int(value) and value == SCHEMA_VERSION
    return None if ok else f"must be {SCHEMA_VERSION} (the only version this reader supports)"


def _scenario_version(value: Any) -> str | None:
    return None if _is_int(value) or isinstance(value, str) else "must be an int or a str"


def _json_object(value: Any) -> str | None:
    ok = isinstance(value, Mapping) and all(isinstance(key, str) for key in value)
    return None if ok else "must be an object with str keys"


def _command(value: Any) -> str | None:
    ok = isinstance(value, list) and value and all(isinstance(arg, str) for arg in value)
    return None if ok else "must be a non-empty list of str"


def _iso_time(value: Any) -> str | None:
    try:
        aware = datetime.fromisoformat(value).tzinfo is not None
    except (TypeError, ValueError):
        aware = False
    return None if aware else "must be an ISO 8601 time with a UTC offset"


Check = Callable[[Any], "str | None"]
"""A field check: returns what is wrong with a value, or None if it is valid."""

SCHEMA: dict[str, Check | dict[str, Check]] = {
    "schema_version": _schema_version,
    "graincart_version": _non_empty_str,
    "policy": {
        "name": _non_empty_str,
        "kind": _non_empty_str,
        "path": _optional_str,
        "train_seed": _optional_non_negative_int,
    },
    "scenario": {"name": _non_empty_str, "version": _scenario_version, "env_kwargs": _json_object},
    "seed": _non_negative_int,
    "episode": _non_negative_int,
    "metrics": dict.fromkeys(METRICS, _optional_number),
    "compute": {
        "planner_ms_per_step": _optional_non_negative_number,
        "policy_ms_per_step": _optional_non_negative_number,
        "plan_s": _optional_non_negative_number,
    },
    "command": _command,
    "created": _iso_time,
    "host": {"python": _non_empty_str, "platform": _non_empty_str},
}
"""The schema as field checks; a nested dict is a JSON object with exactly those fields."""


def _validate_object(obj: Any, schema: Mapping[str, Any], prefix: str, source: str) -> None:
    """Check ``obj`` against ``schema``; ``prefix`` is its dotted field path for messages."""
    where = f"field {prefix[:-1]!r}" if prefix else "the document"
    if not isinstance(obj, Mapping):
        raise ResultsError(f"{source}: {where} must be an object, got {_describe(obj)}")
    missing = [prefix + key for key in schema if key not in obj]
    if missing:
        raise ResultsError(f"{source}: missing field(s) {missing}")
    unknown = sorted(prefix + str(key) for key in obj if key not in schema)
    if unknown:
        raise ResultsError(f"{source}: unknown field(s) {unknown} (schema v{SCHEMA_VERSION})")
    for key, check in schema.items():
        if isinstance(check, Mapping):
            _validate_object(obj[key], check, f"{prefix}{key}.", source)
            continue
        problem = check(obj[key])
        if problem:
            raise ResultsError(
                f"{source}: field {prefix + key!r} {problem}, got {_describe(obj[key])}"
            )


def validate_result(result: Mapping[str, Any], *, source: str = "result") -> None:
    """Raise :class:`ResultsError` naming ``source`` and the field if ``result`` breaks the schema.

    In memory, non-finite floats count as numbers (:func:`write_result` writes them as null).
    """
    _validate_object(result, SCHEMA, "", source)


def _json_safe(value: Any) -> Any:
    """``value`` with NumPy scalars/arrays as Python values and non-finite floats as None.

    Anything else unknown to JSON is left as is, so :func:`json.dump` rejects it.
    """
    if isinstance(value, Mapping):
        return {key: _json_safe(item) for key, item in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_json_safe(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def graincart_version() -> str:
    """The installed package's version, or "unknown" when run from an uninstalled checkout."""
    try:
        return metadata.version("graincart")
    except metadata.PackageNotFoundError:
        return "unknown"


def build_result(
    *,
    policy: Mapping[str, Any],
    scenario: Mapping[str, Any],
    seed: int,
    episode: int,
    metrics: Mapping[str, float | int | None],
    compute: Mapping[str, float | None],
    command: list[str] | None = None,
) -> dict[str, Any]:
    """A validated result for one episode, filling in versions, host, time and command line.

    ``policy`` without ``train_seed`` gets ``train_seed: None`` (a policy that was not trained).
    ``command`` defaults to this process's command line (``sys.orig_argv``).
    """
    policy = {"train_seed": None, **policy}
    result = _json_safe(
        {
            "schema_version": SCHEMA_VERSION,
            "graincart_version": graincart_version(),
            "policy": policy,
            "scenario": scenario,
            "seed": seed,
            "episode": episode,
            "metrics": metrics,
            "compute": compute,
            "command": list(sys.orig_argv if command is None else command),
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "host": {"python": platform.python_version(), "platform": platform.platform()},
        }
    )
    validate_result(result)
    return result


def write_result(path: str | os.PathLike, result: Mapping[str, Any]) -> Path:
    """Validate ``result`` and write it to ``path`` atomically; returns the path.

    Writes a temporary file in the same directory, fsyncs it and ``os.replace``-s it onto
    ``path``, so ``path`` is either its old content or the complete new document; on any error
    the temporary file is removed. Creates missing parent directories.
    """
    path = Path(path)
    document = _json_safe(result)
    validate_result(document, source=str(path))
    with atomic_path(path) as temp, temp.open("w", encoding="utf-8") as stream:
        try:
            json.dump(document, stream, indent=2, sort_keys=True, allow_nan=False)
        except TypeError as error:
            raise ResultsError(f"{path}: result is not JSON-serialisable: {error}") from error
        stream.write("\n")
    return path


def _reject_constant(token: str) -> None:
    raise ValueError(f"non-standard JSON constant {token} (write non-finite values as null)")


def _result_files(source: str | os.PathLike | Iterable[str | os.PathLike]) -> list[Path]:
    """The files named by ``source``: a ``*.json`` tree under a directory, a file, or several
    of those."""
    items = [source] if isinstance(source, str | os.PathLike) else source
    files = []
    for item in map(Path, items):
        files += sorted(item.rglob("*.json")) if item.is_dir() else [item]
    return files


def _upgraded(document: Any) -> Any:
    """A version 2 document as version 3 (``policy.train_seed`` null), a version 3 one as
    version 4 (the unload-cycle metrics null); others as they are."""
    if isinstance(document, dict) and document.get("schema_version") == 2:
        policy = document.get("policy")
        if isinstance(policy, dict) and "train_seed" not in policy:
            document = {**document, "schema_version": 3, "policy": {**policy, "train_seed": None}}
    if isinstance(document, dict) and document.get("schema_version") == 3:
        metrics = document.get("metrics")
        if isinstance(metrics, dict):
            metrics = {**dict.fromkeys(CYCLE_KEYS), **metrics}
            document = {**document, "schema_version": 4, "metrics": metrics}
    return document


def run_key(result: Mapping[str, Any]) -> tuple:
    """What identifies a run: (policy name, training seed, scenario, seed, episode)."""
    policy = result["policy"]
    return (
        policy["name"],
        policy["train_seed"],
        result["scenario"]["name"],
        result["seed"],
        result["episode"],
    )


def read_results(source: str | os.PathLike | Iterable[str | os.PathLike]) -> list[dict[str, Any]]:
    """Read and validate results from a directory (all ``*.json`` below it), a file, or a list
    of directories and files.

    Raises :class:`ResultsError` naming the file for invalid JSON, a schema violation, or two
    files holding the same run (:func:`run_key`).
    """
    results = []
    file_by_run: dict[tuple, Path] = {}
    for file in _result_files(source):
        try:
            with file.open(encoding="utf-8") as stream:
                result = json.load(stream, parse_constant=_reject_constant)
        except ValueError as error:  # json.JSONDecodeError is a ValueError
            raise ResultsError(f"{file}: invalid JSON: {error}") from error
        result = _upgraded(result)
        validate_result(result, source=str(file))
        run = run_key(result)
        if run in file_by_run:
            raise ResultsError(
                f"{file}: duplicates (policy, train seed, scenario, seed, episode) {run} of "
                f"{file_by_run[run]}"
            )
        file_by_run[run] = file
        results.append(result)
    return results
