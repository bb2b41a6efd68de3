"""The bounded YAML reader for every user YAML file (pipeline, detect and evaluation configs,
catalog files, ``items add --stiffness``): at most :data:`~gentlegrasp.io.MAX_FILE_BYTES`
bytes, :data:`~gentlegrasp.io.MAX_DEPTH` levels of nesting and :data:`MAX_NODES` values after
alias expansion; duplicate mapping keys are errors. Every problem is one :class:`ConfigError`
line naming the file (and line). Re-exported by :mod:`gentlegrasp.config`; a module of its own
so that :mod:`gentlegrasp.world.catalog` can use it without importing the config models."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError
from .io import MAX_DEPTH, read_text_file
from .validation import clip, parse_error_text, short_repr

__all__ = ["MAX_NODES", "load_yaml_file", "load_yaml_text"]

#: Most YAML nodes after alias expansion ("billion laughs" protection).
MAX_NODES = 100_000
# ---------------------------------------------------------------------------- bounded file input
# libyaml's parser when present: the pure-Python one needs ~20 s for a 1 MiB list of numbers.
_SafeLoader: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _StrictLoader(_SafeLoader):  # type: ignore[misc, valid-type]
    """SafeLoader that refuses duplicate mapping keys (YAML says keys are unique; PyYAML keeps
    the last silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: dict[Any, yaml.Node] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            try:
                first = seen.get(key)
            except TypeError:
                continue  # unhashable key: SafeLoader reports it below
            if first is not None:
                m = key_node.start_mark
                raise ConfigError(
                    f"{getattr(self, 'gg_path', '<yaml>')}: duplicate key {short_repr(key)} at "
                    f"line {m.line + 1} (first given at line {first.start_mark.line + 1}); "
                    "each key may appear once"
                )
            seen[key] = key_node
        return super().construct_mapping(node, deep=deep)


def _yaml_error(p: str, exc: yaml.YAMLError, text: str = "") -> ConfigError:
    mark = getattr(exc, "problem_mark", None)
    at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    if isinstance(exc, yaml.reader.ReaderError):  # a forbidden character: no mark, a position
        line = text[: exc.position].count("\n") + 1
        col = exc.position - (text.rfind("\n", 0, exc.position) + 1) + 1
        at = f" at line {line}, column {col}"
        return ConfigError(
            f"{p}: YAML syntax error{at}: unacceptable character {exc.character!r} "
            "(control characters are not allowed)"
        )
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    context = getattr(exc, "context", None)
    start = getattr(exc, "context_mark", None)
    if context and start is not None and mark is not None and _before(start, mark):
        # where the construct the parser was in starts (an unclosed quote or bracket): the
        # problem mark alone pointed past the mistake, at the end of the file
        return ConfigError(
            f"{p}: YAML syntax error at line {start.line + 1}, column {start.column + 1} "
            f"({clip(str(context), 80)} that starts there): {clip(str(problem), 160)}{at}"
        )
    what = f"{problem} ({context})" if context else str(problem)
    return ConfigError(f"{p}: YAML syntax error{at}: {clip(what, 240)}")


def _before(a: yaml.Mark, b: yaml.Mark) -> bool:
    """Whether mark ``a`` is earlier in the text than mark ``b``."""
    return (a.line, a.column) < (b.line, b.column)


def _check_events(p: str, text: str) -> None:
    """Refuse nesting deeper than MAX_DEPTH (the composer recurses per level) and more than
    MAX_NODES values, before anything is composed (the parser itself is iterative)."""
    depth = nodes = 0
    for ev in yaml.parse(text, Loader=_StrictLoader):
        if isinstance(ev, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                m = ev.start_mark
                raise ConfigError(
                    f"{p}: nested deeper than {MAX_DEPTH} levels at line {m.line + 1}, "
                    f"column {m.column + 1}"
                )
        elif isinstance(ev, yaml.CollectionEndEvent):
            depth -= 1
            continue
        elif not isinstance(ev, yaml.NodeEvent):
            continue
        nodes += 1
        if nodes > MAX_NODES:
            raise ConfigError(f"{p}: more than {MAX_NODES} values; this is not a config file")


def _check_expansion(p: str, root: yaml.Node) -> None:
    """Refuse recursive aliases and documents that alias-expand beyond MAX_NODES nodes."""
    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        nid = id(node)
        children: list[yaml.Node]
        if isinstance(node, yaml.MappingNode):
            children = [n for kv in node.value for n in kv]
        elif isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        else:
            children = []
        if done:
            active.discard(nid)
            total = 1 + sum(size[id(c)] for c in children)
            if total > MAX_NODES:
                m = node.start_mark
                raise ConfigError(
                    f"{p}: expands to more than {MAX_NODES} values through aliases "
                    f"(at line {m.line + 1}); write the values out or use fewer aliases"
                )
            size[nid] = total
            continue
        if nid in size:
            continue
        active.add(nid)
        stack.append((node, True))
        for c in children:
            if id(c) in active:
                m = c.start_mark
                raise ConfigError(f"{p}: recursive alias at line {m.line + 1}")
            if id(c) not in size:
                stack.append((c, False))


def load_yaml_file(path: str | Path, *, what: str = "config file") -> Any:
    """Read one YAML document safely and return plain Python data (``None`` when empty).

    Bounded: at most :data:`MAX_FILE_BYTES` bytes, :data:`MAX_DEPTH` levels of nesting and
    :data:`MAX_NODES` nodes after alias expansion; duplicate keys are refused. Every problem is
    a one-line :class:`ConfigError` naming the file (and line where known). ``what`` names the
    kind of file in messages (e.g. ``"detect config"``).
    """
    return load_yaml_text(read_text_file(path, what=what), where=str(path), what=what)


def load_yaml_text(text: str, *, where: str, what: str = "config file") -> Any:
    """Parse YAML ``text`` with the bounds of :func:`load_yaml_file` (nesting, alias expansion,
    duplicate keys; the caller bounds its length); messages start with ``where`` (a file name or
    an option such as ``--stiffness``)."""
    p = where
    try:
        _check_events(p, text)
        loader = _StrictLoader(text)
        loader.gg_path = p  # type: ignore[attr-defined]
        try:
            root = loader.get_single_node()
            if root is None:
                return None
            _check_expansion(p, root)
            return loader.construct_document(root)
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise _yaml_error(p, exc, text) from None
    except RecursionError:
        raise ConfigError(f"{p}: nested too deeply (at most {MAX_DEPTH} levels)") from None
    except (ValueError, OverflowError, TypeError) as exc:  # e.g. an int of 5000 digits, bad date
        raise ConfigError(f"{p}: invalid value in the {what}: {parse_error_text(exc)}") from None
