"""Pydantic validation with readable errors, shared by pipeline configs, plugin options and
catalog files: every error names the file, key path, value and what is allowed, with echoed
values cut short (:func:`short_repr`, :func:`clip`).

This module is the bottom of the kernel (it imports only :mod:`gentlegrasp.errors`), so that
:mod:`gentlegrasp.config`, :mod:`gentlegrasp.plugins` and :mod:`gentlegrasp.world.catalog` can all
use it without importing each other.
"""

from __future__ import annotations

import collections
import difflib
import math
import re
import reprlib
import typing
from collections import abc
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, ValidationInfo, field_validator

from .errors import ConfigError

__all__ = [
    "StrictModel",
    "clip",
    "format_validation_error",
    "parse_error_text",
    "shorten",
    "short_repr",
    "validate_model",
]

_repr = reprlib.Repr()
_repr.maxstring = 60
_repr.maxother = 60
_repr.maxlist = _repr.maxtuple = _repr.maxset = _repr.maxdict = 6
_repr.maxlevel = 3


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)`` bounded in cost and length (for echoing user input in one-line errors)."""
    r = _repr.repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


def clip(text: str, limit: int = 160) -> str:
    """``text`` cut to ``limit`` characters (``...`` marks the cut)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."


def shorten(text: str) -> str:
    """``text`` as an error line echoes a value: its first 60 characters and its length when it
    is longer than 80 (a million ``--heights`` values made a 6.9 MB line, review 16 D8; a
    5,000-digit flag value, review 23 D10)."""
    return f"{text[:60]}... ({len(text)} characters)" if len(text) > 80 else text


#: Python's message for an integer literal past its digit limit (``sys.get_int_max_str_digits``)
_INT_DIGITS = re.compile(
    r"Exceeds the limit \((\d+) digits\) for integer string conversion(?:: value has (\d+) digits)?"
)


def parse_error_text(exc: BaseException) -> str:
    """What a parser's ``ValueError`` says, for a one-line error (cut by :func:`clip`): Python's
    integer digit limit (a 5,000-digit integer in a YAML or JSON file: "... use
    sys.set_int_max_str_digits() to increase the limit", review 23 D10) reads as the value and
    what is allowed, without the interpreter's advice."""
    text = str(exc)
    m = _INT_DIGITS.search(text)
    if m is not None:
        has = f"{m.group(2)} digits" if m.group(2) else f"more than {m.group(1)} digits"
        return f"an integer of {has}; expected at most {m.group(1)} digits"
    return clip(text)


class StrictModel(BaseModel):
    """Base for option models: unknown keys are errors, values are not silently coerced; a
    boolean is refused where a number is expected (pydantic's lax mode reads ``top_k: true`` as
    1 and ``false`` as 0), and so is a quoted number (``width: "128"``, which lax mode reads as
    128), also inside lists / tuples / dict values of numbers (see :func:`_bool_for_number`).
    Fields annotated ``bool``, ``Any`` or a union with ``bool`` keep taking booleans, fields
    that take a ``str`` keep taking strings.

    Not pydantic's strict mode: it would also refuse a YAML list for a ``tuple`` field and a
    string for a ``Path``, which configs rely on."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_number(cls, v: Any, info: ValidationInfo) -> Any:
        if info.field_name is not None and isinstance(v, bool | str | list | tuple | dict):
            field = cls.model_fields.get(info.field_name)
            found = _bool_for_number(field.annotation, v) if field is not None else None
            if found is not None:
                at, kind, b = found
                where_ = f" at {at}" if at else ""
                if isinstance(b, str):
                    raise ValueError(
                        f"expected {kind}{where_}, got the string {short_repr(b)}; write the "
                        "number without quotes"
                    )
                raise ValueError(f"expected {kind}{where_}, got the boolean {str(b).lower()}")
        return v


def _unwrap(tp: Any) -> Any:
    """``X`` of ``Annotated[X, ...]``."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) is typing.Union or type(tp).__name__ == "UnionType"


def _takes_bool(tp: Any) -> bool:
    """Whether a boolean is a valid value of ``tp`` itself (``bool``, ``Any``, ``object``, a
    ``Literal`` with a boolean)."""
    if tp in (bool, Any, object):
        return True
    return typing.get_origin(tp) is typing.Literal and any(
        isinstance(a, bool) for a in typing.get_args(tp)
    )


def _number_kind(tp: Any) -> str | None:
    """``"an integer"`` / ``"a number"`` when pydantic would read a boolean given for ``tp`` as
    a number (``int``, ``float``, or a union with one of them and no member taking a boolean,
    e.g. ``int | None``); None otherwise."""
    tp = _unwrap(tp)
    members = [_unwrap(a) for a in typing.get_args(tp)] if _is_union(tp) else [tp]
    if any(_takes_bool(m) for m in members):
        return None
    if float in members:
        return "a number"
    return "an integer" if int in members else None


_YAML_NUMBER_TAGS = frozenset({"tag:yaml.org,2002:int", "tag:yaml.org,2002:float"})
_resolver: Any = None


def _plain_yaml_number(text: str) -> bool:
    """Whether YAML (PyYAML's 1.1 rules) reads ``text`` written without quotes as a number:
    then a string of that text was quoted in the file (or came from JSON, where it is quoted
    too). ``1e-4`` is text to YAML 1.1 (its floats need a dot and a signed exponent), so an
    unquoted ``lr: 1e-4`` stays what pydantic makes of it."""
    global _resolver
    if _resolver is None:
        import yaml

        _resolver = (yaml.ScalarNode, yaml.resolver.Resolver())
    node, res = _resolver
    return res.resolve(node, text, (True, False)) in _YAML_NUMBER_TAGS


def _quoted_number_kind(tp: Any, v: str) -> str | None:
    """``"an integer"`` / ``"a number"`` when ``v`` is a number in quotes (``"128"``, ``"62.5"``,
    which pydantic's lax mode reads as the number; :func:`_plain_yaml_number`) and ``tp`` takes
    only numbers (``int``, ``float``, optionally ``None``); None otherwise (a ``str`` member
    takes it, and text that is no number gets pydantic's own "valid number" message)."""
    members = [_unwrap(a) for a in typing.get_args(tp)] if _is_union(tp) else [tp]
    if not all(m in (int, float, type(None)) for m in members) or len(v) > 100:
        return None
    if not _plain_yaml_number(v.strip()):  # unquoted text (`1e-4`, `inf`), or no number
        return None
    if float in members:
        return "a number"
    return "an integer" if int in members else None


#: Container origins whose members pydantic validates one by one (``list[int]``,
#: ``Sequence[float]``, ``Mapping[str, int]``...): a boolean member is read as a number there too.
_SEQUENCES = frozenset(
    {list, tuple, set, frozenset, collections.deque}
    | {abc.Sequence, abc.MutableSequence, abc.Set, abc.MutableSet, abc.Collection, abc.Iterable}
)
_MAPPINGS = frozenset(
    {dict, collections.OrderedDict, collections.defaultdict, abc.Mapping, abc.MutableMapping}
)
_SCALARS = (str, bytes, int, float, bool, type(None))

#: :func:`_scan`'s verdicts besides a found boolean: ``v`` fits ``tp`` without reading a boolean
#: as a number (or it cannot be told), or ``tp`` cannot take ``v`` at all.
_FITS, _MISFIT = "fits", "misfit"


def _refuses(tp: Any, v: Any) -> bool:
    """Whether pydantic refuses ``v`` (a boolean, list, tuple or dict) for the non-union ``tp``
    whatever its members (a scalar type for a container, a container for a boolean, a sequence
    for a dict...); False where it may take it (``Any``, a model for a dict, a custom type)."""
    origin = typing.get_origin(tp) or tp
    if isinstance(v, bool):
        return tp in (str, bytes, type(None)) or origin in _SEQUENCES | _MAPPINGS
    if tp in _SCALARS or origin is typing.Literal:
        return True
    if isinstance(v, dict):
        return origin in _SEQUENCES
    return origin in _MAPPINGS or (isinstance(tp, type) and issubclass(tp, BaseModel))


def _members(tp: Any, v: Any, at: str) -> list[tuple[str, Any, Any]] | None:
    """``(position, annotation, value)`` of each member of ``v`` when ``tp`` is a parametrised
    container that takes a ``v`` of its kind (a mapping for a dict, a sequence or set for a list
    or tuple; a fixed tuple pairs each position with its own type); None otherwise."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in _MAPPINGS and len(args) == 2 and isinstance(v, dict):
        return [(f"{at}.{k}", args[1], x) for k, x in v.items()]
    if not args or not isinstance(v, list | tuple):
        return None
    if origin is tuple and Ellipsis not in args:
        return [(f"{at}[{i}]", a, x) for i, (a, x) in enumerate(zip(args, v, strict=False))]
    if origin in _SEQUENCES:
        return [(f"{at}[{i}]", args[0], x) for i, x in enumerate(v)]
    return None


def _scan(tp: Any, v: Any, at: str) -> tuple[str, str, bool] | str:
    """``(position, kind, value)`` of the first boolean in ``v`` that pydantic would read as a
    number for ``tp`` (:func:`_number_kind`), else :data:`_FITS` or :data:`_MISFIT`. A union
    reads a boolean as a number only when no member fits ``v`` as it is and some member reads
    it so (``list[int] | tuple[int, int]`` with ``[true]``; not ``list[int] | list[bool]``)."""
    tp = _unwrap(tp)
    if isinstance(v, str):
        kind = _quoted_number_kind(tp, v)
        return (at, kind, v) if kind is not None else _FITS
    if isinstance(v, bool):
        kind = _number_kind(tp)
        if kind is not None:
            return (at, kind, v)
        options = [_unwrap(m) for m in typing.get_args(tp)] if _is_union(tp) else [tp]
        return _MISFIT if all(_refuses(m, v) for m in options) else _FITS
    if _is_union(tp):
        verdicts = [_member_scan(_unwrap(m), v, at) for m in typing.get_args(tp)]
        if _FITS in verdicts:
            return _FITS
        return next((f for f in verdicts if isinstance(f, tuple)), _MISFIT)
    members = _members(tp, v, at)
    if members is None:
        return _MISFIT if _refuses(tp, v) else _FITS
    verdicts = [
        _scan(a, x, pos) if isinstance(x, bool | str | list | tuple | dict) else _FITS
        for pos, a, x in members
    ]
    found = next((f for f in verdicts if isinstance(f, tuple)), None)
    if found is not None:
        return found
    return _MISFIT if _MISFIT in verdicts else _FITS


def _member_scan(tp: Any, v: Any, at: str) -> tuple[str, str, bool] | str:
    """:func:`_scan` of a union member; a :class:`StrictModel` member given a dict fits it only
    with known keys and no boolean for a number (else it refuses it, saying so itself when no
    other member takes the dict, and pydantic goes on to the next member)."""
    if not (isinstance(tp, type) and issubclass(tp, StrictModel) and isinstance(v, dict)):
        return _scan(tp, v, at)
    fields = tp.model_fields
    if any(k not in fields for k in v):
        return _MISFIT
    verdicts = [_scan(fields[k].annotation, x, at) for k, x in v.items()]
    return _FITS if all(f == _FITS for f in verdicts) else _MISFIT


def _bool_for_number(tp: Any, v: Any, at: str = "") -> tuple[str, str, bool] | None:
    """``(position, kind, value)`` of the first boolean in ``v`` that stands where ``tp`` wants a
    number (:func:`_number_kind`), looking into lists / sets / tuples / sequences and mapping
    values, ``collections.abc`` ones included, and into each member of a union of them
    (:func:`_scan`; position ``""`` for ``v`` itself, else ``[1]``, ``[0][2]``, ``.key``); None
    when there is none."""
    found = _scan(tp, v, at)
    return found if isinstance(found, tuple) else None


def _loc_str(prefix: str, loc: tuple[Any, ...]) -> str:
    parts = [prefix] if prefix else []
    for p in loc:
        if isinstance(p, int):
            parts[-1:] = [f"{parts[-1]}[{p}]"] if parts else [f"[{p}]"]
        else:
            parts.append(str(p))
    return ".".join(parts)


def _model_in(tp: Any) -> type[BaseModel] | None:
    """The first pydantic model inside an annotation (``X``, ``X | None``, ``list[X]``...)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return tp
    for arg in typing.get_args(tp):
        m = _model_in(arg)
        if m is not None:
            return m
    return None


def _dict_value_model(tp: Any) -> type[BaseModel] | None:
    """``X`` for a mapping of names to a model (``dict[str, X]``, also ``... | None``)."""
    if typing.get_origin(tp) in (dict, abc.Mapping):
        args = typing.get_args(tp)
        return _model_in(args[1]) if len(args) == 2 else None
    for arg in typing.get_args(tp):
        if arg is not type(None) and (m := _dict_value_model(arg)) is not None:
            return m
    return None


def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The (nested) model that holds the keys at ``loc`` (``()`` is ``model`` itself); None
    where ``loc`` is no model (a list, a mapping of names to models such as a demo config's
    ``compare``, whose next part is a name, not an option)."""
    cur: type[BaseModel] | None = model
    entry: type[BaseModel] | None = None  # the model of the names of the mapping just entered
    for part in loc:
        if entry is not None:  # ``part`` is a name of that mapping
            cur, entry = entry, None
            continue
        if cur is None:
            return None
        if isinstance(part, int):
            continue
        f = cur.model_fields.get(str(part))
        if f is None:
            return None
        entry = _dict_value_model(f.annotation)
        cur = None if entry is not None else _model_in(f.annotation)
    return cur if entry is None else None


def _allowed(m: type[BaseModel] | None) -> str:
    """`` (allowed: a, b)`` listing the options of ``m``; "" where ``loc`` is no model."""
    return f" (allowed: {', '.join(m.model_fields)})" if m is not None else ""


def _nested_hint(owner: type[BaseModel] | None, key: str) -> str:
    """``"; 'ngf' is an option of 'model': write `model: {ngf: ...}`."`` when ``key``, unknown
    at this level, is an option of a section nested one level down (a training config's
    ``model``, a pipeline config's ``scene``); "" otherwise."""
    found = [
        name
        for name, f in (owner.model_fields if owner is not None else {}).items()
        if _dict_value_model(f.annotation) is None
        and (inner := _model_in(f.annotation)) is not None
        and inner is not owner
        and key in inner.model_fields
    ]
    if not found:
        return ""
    if len(found) > 1:
        return f"; {key!r} is an option of {', '.join(found)}: put it inside one of them."
    return f"; {key!r} is an option of {found[0]!r}: write `{found[0]}: {{{key}: ...}}`."


def _field_prefix(msg: str, owner: type[BaseModel] | None) -> tuple[str, str]:
    """``("heights", "expected ...")`` for a model validator's message ``"heights: expected
    ..."`` that starts with a field of ``owner``; ``("", msg)`` otherwise."""
    key, sep, rest = msg.partition(": ")
    if sep and owner is not None and key in owner.model_fields:
        return key, rest
    return "", msg


#: pydantic's error types of a number outside its bounds (``finite_number``, of a field with
#: ``allow_inf_nan=False``, already says "Input should be a finite number").
_RANGE_ERRORS = frozenset({"greater_than", "greater_than_equal", "less_than", "less_than_equal"})


def _one_error(err: dict[str, Any], model: type[BaseModel], file: str, keyprefix: str) -> str:
    loc = tuple(err.get("loc", ()))
    path = _loc_str(keyprefix.rstrip(": ").strip(), loc)
    head = f"{file}: {path}" if file and path else (file or path or "<config>")
    etype = err["type"]
    if etype == "extra_forbidden":
        key = str(loc[-1]) if loc else "?"
        owner = _model_at(model, loc[:-1])
        fields = list(owner.model_fields) if owner is not None else []
        close = difflib.get_close_matches(key[:100], fields, n=1)
        hint = _nested_hint(owner, key) or (f"; did you mean {close[0]!r}?" if close else ".")
        return f"{head}: unknown option{hint} Allowed: {', '.join(fields) or '(none)'}."
    if etype == "missing":
        return f"{head}: required option is missing"
    if etype == "invalid_key":
        parent = _loc_str(keyprefix.rstrip(": ").strip(), loc[:-1])
        where_ = f"{file}: {parent}" if file and parent else (file or parent or "<config>")
        owner = _model_at(model, loc[:-1])
        allowed = ", ".join(owner.model_fields) if owner is not None else "names"
        if owner is not None and owner.model_config.get("extra") == "allow":
            # a stage {type: NAME, ...options}: the options are the plugin's (review 39 D6:
            # "allowed here: type" for compare.LABEL and scorer)
            section = str(loc[0]) if loc else "stage"
            kind = "scorer" if section in ("scorer", "compare") else section
            allowed = f"{allowed} and the {kind}'s options"
        return (
            f"{where_}: key {short_repr(err.get('input'))} is not a name; keys must be strings "
            f"(allowed here: {allowed})"
        )
    if etype in ("model_type", "model_attributes_type", "dict_type"):
        owner = _model_at(model, loc)
        return (
            f"{head}: expected a mapping{' of options' if owner is not None else ''}"
            f"{_allowed(owner)}, got {type(err.get('input')).__name__} "
            f"{short_repr(err.get('input'))}"
        )
    msg = str(err.get("msg", "invalid value"))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
        key, rest = _field_prefix(msg, _model_at(model, loc))
        if key:  # a model validator's "heights: ..." -> scorer.heights: ..., as for a field
            path = _loc_str(keyprefix.rstrip(": ").strip(), (*loc, key))
            head = f"{file}: {path}" if file else path
            msg = rest
    got = err.get("input")
    if isinstance(got, float) and math.isnan(got) and etype in _RANGE_ERRORS:
        # NaN fails every bound: "less than or equal to 125 (got nan)" read as if it were large
        return f"{head}: expected a finite number (got nan)"
    if isinstance(got, dict | list | tuple) and etype in ("value_error", "too_long", "too_short"):
        return f"{head}: {msg}"
    if etype == "value_error" and (
        isinstance(got, bool)
        and "the boolean" in msg
        or isinstance(got, str)
        and "the string" in msg
    ):
        return f"{head}: {msg}"  # StrictModel's "expected a number, got the boolean true"
    if etype == "value_error" and isinstance(got, str) and got and msg.startswith(f"{got}: "):
        return f"{head}: {msg}"  # a validator's "PATH: ..." names the value already (review 27)
    return f"{head}: {msg} (got {short_repr(got)})"


def format_validation_error(
    exc: ValidationError, model: type[BaseModel], *, where: str, owner: str = ""
) -> str:
    """Turn a pydantic error into one line ``where.key: message (got VALUE)``.

    ``where`` is ``"FILE: KEYPREFIX"`` (either part may be empty). Unknown keys list the keys
    allowed at that level of nesting, with a did-you-mean. When several values are wrong, the
    first is described and the others' key paths are listed in one parenthesised group, which
    ends with ``owner`` where given (what the options belong to: ``estimator 'flat', plugin
    flat (gentlegrasp-flat 0.1.0)``): ``... Allowed: a, b (also missing: c; estimator 'flat',
    plugin ...)``, one group and no ``. (`` (review 31 D3).
    """
    return _format_errors(exc.errors(), model, where=where, owner=owner)


def _format_errors(
    errors: list[Any], model: type[BaseModel], *, where: str, owner: str = ""
) -> str:
    """:func:`format_validation_error` of pydantic's error dicts ``errors``."""
    file, sep, keyprefix = where.partition(": ")
    if not sep:
        file, keyprefix = "", where
    errs = _typo_first(errors, model)
    first = _one_error(errs[0], model, file, keyprefix)
    groups: dict[str, list[str]] = {"also missing": [], "unknown key": [], "more": []}
    for e in errs[1:]:
        kind = {"missing": "also missing", "extra_forbidden": "unknown key"}.get(e["type"], "more")
        groups[kind].append(_loc_str(keyprefix.strip(), tuple(e.get("loc", ()))) or "?")
    parts = []
    for kind, paths in groups.items():
        uniq = list(dict.fromkeys(paths))
        if not uniq:
            continue
        listed = ", ".join(uniq[:5]) + (", ..." if len(uniq) > 5 else "")
        if kind == "more":
            parts.append(f"and {len(paths)} more invalid: {listed}")
        else:
            parts.append(
                f"{kind}{'s' if kind == 'unknown key' and len(uniq) > 1 else ''}: {listed}"
            )
    if owner:
        parts.append(owner)
    if not parts:
        return first
    if first.endswith(".") and not first.endswith(".."):  # "Allowed: a, b." -> "Allowed: a, b ("
        first = first[:-1]
    return f"{first} ({'; '.join(parts)})"


def _typo_first(errs: list[Any], model: type[BaseModel]) -> list[Any]:
    """A misspelt key shows as an unknown key plus a missing one: put the unknown key first (its
    did-you-mean names the missing key) and drop the missing one it explains."""
    missing = {tuple(e.get("loc", ())): i for i, e in enumerate(errs) if e["type"] == "missing"}
    for i, e in enumerate(errs):
        loc = tuple(e.get("loc", ()))
        if e["type"] != "extra_forbidden" or not loc:
            continue
        owner = _model_at(model, loc[:-1])
        fields = list(owner.model_fields) if owner is not None else []
        close = difflib.get_close_matches(str(loc[-1])[:100], fields, n=1)
        j = missing.get((*loc[:-1], close[0])) if close else None
        if j is not None:
            return [e, *(x for k, x in enumerate(errs) if k not in (i, j))]
    return list(errs)


def validate_model(
    model: type[BaseModel], data: Any, *, where: str = "", owner: str = ""
) -> BaseModel:
    """Validate ``data`` against ``model``; raise :class:`ConfigError` with a readable message
    (``owner``: what the options belong to, in the message's one parenthesised group; see
    :func:`format_validation_error`)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(
            f"{where.rstrip(': ') or '<config>'}: expected a mapping of options "
            f"{_allowed(model).lstrip()}, got {type(data).__name__} {short_repr(data)}"
            + (f" ({owner})" if owner else "")
        )
    extra = _unknown_keys(model, data) if _has_lax(model) else []
    try:
        out = model.model_validate(data)
    except ValidationError as exc:
        errors = [*exc.errors(), *extra]
        raise ConfigError(_format_errors(errors, model, where=where, owner=owner)) from None
    if extra:
        raise ConfigError(_format_errors(extra, model, where=where, owner=owner))
    return out


# ------------------------------------------------- unknown keys of a plain pydantic model
# A plugin's options model may be a plain ``pydantic.BaseModel``, whose default (``extra=
# "ignore"``) drops unknown keys silently: a typo (``openingg: 0.05``) would leave the default in
# place. validate_model refuses such keys as ``extra="forbid"`` does, at every level of nesting
# (models, lists / tuples / dict values of models); a model that sets ``extra`` itself
# ("allow": it reads ``model_extra``; "ignore": it drops them on purpose) or rewrites its input
# in a ``mode="before"`` / ``"wrap"`` model validator is left to pydantic.


def _rewrites(model: type[BaseModel]) -> bool:
    """Whether a ``mode="before"`` / ``"wrap"`` model validator of ``model`` sees its input
    first (and may rename a legacy key, or reshape nested options): its raw keys say nothing."""
    validators = model.__pydantic_decorators__.model_validators.values()
    return any(v.info.mode in ("before", "wrap") for v in validators)


def _lax(model: type[BaseModel]) -> bool:
    """Whether pydantic would drop unknown keys of ``model`` silently *by default*: ``extra``
    left unset (a model that says ``extra="ignore"`` or ``"allow"`` chose it), and no model
    validator rewriting its input (:func:`_rewrites`)."""
    return model.model_config.get("extra") is None and not _rewrites(model)


def _nested(tp: Any) -> tuple[str, Any] | None:
    """How options nest in a field annotated ``tp``: ``("one", M)`` for ``M`` / ``M | None``,
    ``("many", M)`` for ``list[M]`` / ``tuple[M, ...]`` / sets (also ``| None``), ``("dict",
    M)`` for ``dict[K, M]`` (its values are options, its keys names), ``("fixed", (M1, M2,
    ...))`` for a fixed ``tuple[M1, M2]`` (an entry None where it is no model); None otherwise
    (a union of two models is ambiguous)."""
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return ("one", tp)
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is tuple and args and Ellipsis not in args and len(args) > 1:
        inner = [_nested(a) for a in args]
        models = tuple(n[1] if n is not None and n[0] == "one" else None for n in inner)
        return ("fixed", models) if any(m is not None for m in models) else None
    if origin in (list, tuple, set, frozenset):
        args = tuple(a for a in args if a is not Ellipsis)
        inner = _nested(args[0]) if len(args) == 1 else None
        return ("many", inner[1]) if inner is not None and inner[0] == "one" else None
    if origin is dict and len(args) == 2:
        inner = _nested(args[1])
        return ("dict", inner[1]) if inner is not None and inner[0] == "one" else None
    if origin is typing.Union or type(tp).__name__ == "UnionType":
        found = [n for n in map(_nested, args) if n is not None]
        return found[0] if len(found) == 1 else None
    return None


def _models(n: tuple[str, Any]) -> list[type[BaseModel]]:
    """The models a :func:`_nested` result holds."""
    return [m for m in n[1] if m is not None] if n[0] == "fixed" else [n[1]]


_LAX_CACHE: dict[type[BaseModel], bool] = {}


def _has_lax(model: type[BaseModel], _seen: frozenset[type] = frozenset()) -> bool:
    """Whether ``model`` or a model nested in it (see :func:`_nested`) is lax (cached)."""
    if model in _LAX_CACHE:
        return _LAX_CACHE[model]
    lax = _lax(model) or any(
        m not in _seen and _has_lax(m, _seen | {model})
        for n in (_nested(f.annotation) for f in model.model_fields.values())
        if n is not None
        for m in _models(n)
    )
    if not _seen:
        _LAX_CACHE[model] = lax
    return lax


def _input_keys(model: type[BaseModel]) -> dict[str, str] | None:
    """Input key -> field name of ``model`` (names and aliases); None when an alias is a path
    (``AliasPath``), which this check does not follow."""
    cfg = model.model_config
    by_name = cfg.get("populate_by_name") or cfg.get("validate_by_name")
    keys: dict[str, str] = {}
    for name, f in model.model_fields.items():
        va = f.validation_alias
        aliases = [a for a in (f.alias,) if a]
        if isinstance(va, str):
            aliases.append(va)
        elif va is not None:
            choices = getattr(va, "choices", None)
            if choices is None or not all(isinstance(c, str) for c in choices):
                return None
            aliases += choices
        if not aliases or by_name:
            keys[name] = name
        keys.update(dict.fromkeys(aliases, name))
    return keys


def _unknown_keys(model: type[BaseModel], data: Any, loc: tuple[Any, ...] = ()) -> list[Any]:
    """``extra_forbidden`` errors (as pydantic reports them) for the keys of ``data`` that a lax
    model (see :func:`_lax`), at any level of nesting, would drop silently."""
    if not isinstance(data, dict) or _rewrites(model):
        return []
    keys = _input_keys(model)
    errs: list[Any] = []
    for k, v in data.items():
        name = keys.get(k) if isinstance(k, str) and keys is not None else k
        if name is None:
            if _lax(model):
                errs.append({"type": "extra_forbidden", "loc": (*loc, k), "input": v})
            continue
        f = model.model_fields.get(name) if isinstance(name, str) else None
        n = _nested(f.annotation) if f is not None else None
        if n is None:
            continue
        if n[0] == "one":
            errs += _unknown_keys(n[1], v, (*loc, k))
        elif n[0] == "dict" and isinstance(v, dict):
            for key, x in v.items():
                errs += _unknown_keys(n[1], x, (*loc, k, key))
        elif n[0] == "fixed" and isinstance(v, list | tuple):
            for i, (m, x) in enumerate(zip(n[1], v, strict=False)):
                errs += _unknown_keys(m, x, (*loc, k, i)) if m is not None else []
        elif n[0] == "many" and isinstance(v, list | tuple | set | frozenset):
            for i, x in enumerate(v):
                errs += _unknown_keys(n[1], x, (*loc, k, i))
    return errs
