"""Pydantic validation with readable errors, shared by pipeline configs, plugin options and
catalog files: every error names the file, key path, value and what is allowed.

This module is the bottom of the kernel (it imports only :mod:`gentlegrasp.errors`), so that
:mod:`gentlegrasp.config`, :mod:`gentlegrasp.plugins` and :mod:`gentlegrasp.world.catalog` can all
use it without importing each other.
"""

from __future__ import annotations

import difflib
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import ConfigError

__all__ = ["StrictModel", "format_validation_error", "validate_model"]


class StrictModel(BaseModel):
    """Base for option models: unknown keys are errors, values are not silently coerced."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def _loc_str(prefix: str, loc: tuple[Any, ...]) -> str:
    parts = [prefix] if prefix else []
    for p in loc:
        if isinstance(p, int):
            parts[-1:] = [f"{parts[-1]}[{p}]"] if parts else [f"[{p}]"]
        else:
            parts.append(str(p))
    return ".".join(parts)


def format_validation_error(exc: ValidationError, model: type[BaseModel], *, where: str) -> str:
    """Turn a pydantic error into lines ``where.key: message (got VALUE)``."""
    file, sep, keyprefix = where.partition(": ")
    if not sep:
        file, keyprefix = "", where
    lines = []
    fields = list(model.model_fields)
    for err in exc.errors():
        loc = tuple(err.get("loc", ()))
        path = _loc_str(keyprefix, loc)
        head = f"{file}: {path}" if file else path
        if err["type"] == "extra_forbidden":
            key = str(loc[-1]) if loc else "?"
            close = difflib.get_close_matches(key, fields, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            lines.append(f"{head}: unknown option{hint} Allowed: {', '.join(fields)}.")
        elif err["type"] == "missing":
            lines.append(f"{head}: required option is missing")
        else:
            got = err.get("input")
            lines.append(f"{head}: {err['msg']} (got {got!r})")
    return "\n".join(lines)


def validate_model(model: type[BaseModel], data: Any, *, where: str = "") -> BaseModel:
    """Validate ``data`` against ``model``; raise :class:`ConfigError` with a readable message."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{where}: expected a mapping of options, got {type(data).__name__} {data!r}"
        )
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, model, where=where)) from None
