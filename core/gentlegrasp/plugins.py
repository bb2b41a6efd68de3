"""Plugin discovery and the registry of named factories.

Plugins come from two places, registered the same way: the core's default plugins (module paths
in :data:`DEFAULT_PLUGINS`) and every entry point of the ``gentlegrasp`` group. Entry points are
loaded one at a time: a plugin that fails to import, register or validate is recorded with its
distribution, version and error and never stops the others (pluggy's own
``load_setuptools_entrypoints`` aborts on the first failure). ``GENTLEGRASP_DISABLE_PLUGINS``
holds a comma-separated list of plugin (entry-point) or distribution names to skip.

Safety rules:

- gentlegrasp's own entry points load first, so a third-party entry point of the same name
  (``fge``) loads beside the bundled one (as ``fge@DIST``) instead of knocking it out.
- A factory name registered by two plugins is a *conflict*: neither wins silently; using the name
  (``validate``, ``run``) is an error naming both plugins and their distributions.
- A ``@hookimpl`` whose name is not a hook (a typo) is a warning on the plugin's record.
- ``register_commands`` may add commands but not replace or remove existing ones (the core's
  ``plugins`` / ``validate`` / ``run`` or another plugin's).
- An import that takes longer than :data:`SLOW_IMPORT_S` prints a warning naming the plugin and
  ``GENTLEGRASP_DISABLE_PLUGINS``; one that takes longer than ``GENTLEGRASP_PLUGIN_TIMEOUT``
  seconds (default :data:`DEFAULT_IMPORT_TIMEOUT_S`) is abandoned and recorded as an error.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib
import importlib.metadata as md
import inspect
import math
import os
import re
import signal
import sys
import threading
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy
from pydantic import BaseModel

from . import hookspecs
from .errors import ConfigError, PluginError, Terminated
from .validation import validate_model

__all__ = [
    "DEFAULT_PLUGINS",
    "DISABLE_ENV",
    "TIMEOUT_ENV",
    "ENTRY_POINT_GROUP",
    "FAMILIES",
    "PluginRecord",
    "Registration",
    "Registry",
    "get_registry",
    "warn_failed_plugins",
]

ENTRY_POINT_GROUP = "gentlegrasp"
DISABLE_ENV = "GENTLEGRASP_DISABLE_PLUGINS"
TIMEOUT_ENV = "GENTLEGRASP_PLUGIN_TIMEOUT"
#: Seconds after which a plugin import prints a "still importing" warning.
SLOW_IMPORT_S = 3.0
#: Seconds after which a plugin import is abandoned (override with GENTLEGRASP_PLUGIN_TIMEOUT).
DEFAULT_IMPORT_TIMEOUT_S = 30.0
#: The distribution whose entry points load first (the bundled plugins).
CORE_DISTRIBUTION = "gentlegrasp"

#: Families of named factories and the hook that fills each.
FAMILIES: dict[str, str] = {
    "sensors": "register_sensors",
    "stiffness_estimators": "register_stiffness_estimators",
    "grasp_scorers": "register_grasp_scorers",
    "backends": "register_backends",
    "item_sets": "register_items",
}

#: The core's own plugins, registered exactly like third-party ones.
DEFAULT_PLUGINS: tuple[str, ...] = (
    "gentlegrasp.default_plugins.estimators",
    "gentlegrasp.default_plugins.sensors",
)

_NAME_RE = re.compile(r"^[a-z][a-z0-9_\-]*$")


@dataclass(frozen=True)
class Registration:
    """One named factory: ``factory(config)`` (or ``factory()`` when ``config`` is None)."""

    family: str
    name: str
    factory: Callable[..., Any]
    config: type[BaseModel] | None
    description: str
    plugin: str

    def build(self, options: dict[str, Any] | None = None, *, where: str = "") -> Any:
        """Validate ``options`` with the config model and call the factory.

        ``where`` prefixes error messages (e.g. ``"config.yaml: scorer"``).
        """
        options = dict(options or {})
        if self.config is None:
            if options:
                raise ConfigError(
                    f"{where}: {self.family[:-1].replace('_', ' ')} {self.name!r} takes no options, "
                    f"got {sorted(options)}"
                )
            return self.factory()
        model = validate_model(self.config, options, where=where)
        return self.factory(model)


@dataclass
class PluginRecord:
    """What is known about one plugin, loaded or not."""

    name: str
    distribution: str | None
    version: str | None
    module: str
    builtin: bool = False
    registered: dict[str, list[str]] = field(default_factory=dict)
    descriptions: dict[str, dict[str, str]] = field(default_factory=dict)
    commands: list[str] = field(default_factory=list)
    error: str | None = None
    disabled: bool = False
    warnings: list[str] = field(default_factory=list)
    conflicts: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.error is None and not self.disabled and not self.conflicts

    @property
    def failed(self) -> bool:
        """Failed to load, or shares a factory name with another plugin."""
        return self.error is not None or bool(self.conflicts)

    @property
    def status(self) -> str:
        if self.disabled:
            return "disabled"
        if self.error:
            return "error"
        if self.conflicts:
            return "conflict"
        return "warning" if self.warnings else "ok"

    @property
    def label(self) -> str:
        """``NAME (DISTRIBUTION VERSION)`` for messages."""
        dist = " ".join(x for x in (self.distribution, self.version) if x)
        return f"{self.name} ({dist})" if dist else self.name

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "module": self.module,
            "builtin": self.builtin,
            "status": self.status,
            "registered": {fam: sorted(names) for fam, names in self.registered.items() if names},
            "descriptions": {
                fam: dict(sorted(d.items())) for fam, d in self.descriptions.items() if d
            },
            "commands": sorted(self.commands),
            "error": self.error,
            "conflicts": list(self.conflicts),
            "warnings": list(self.warnings),
        }


def _disabled_names() -> set[str]:
    raw = os.environ.get(DISABLE_ENV, "")
    return {n.strip() for n in raw.split(",") if n.strip()}


def _short_error(exc: BaseException) -> str:
    """``TYPE: reason (at FILE:LINE)``, FILE:LINE in the plugin's own code: a SyntaxError's
    own file and line (its traceback ends in importlib's frozen compile step), else the last
    frame outside ``<frozen ...>`` importlib."""
    if isinstance(exc, SyntaxError) and exc.filename and exc.lineno:
        # str() is "MSG (main.py, line 35)": the reason only, the full path in the location
        return f"{type(exc).__name__}: {_one_line(exc.msg or str(exc))} (at {exc.filename}:{exc.lineno})"
    frames = traceback.extract_tb(exc.__traceback__) if exc.__traceback__ else []
    own = [f for f in frames if not f.filename.startswith("<frozen ")] or frames
    where = f" (at {own[-1].filename}:{own[-1].lineno})" if own else ""
    return f"{type(exc).__name__}: {_one_line(str(exc))}{where}"


def _one_line(text: str) -> str:
    """``text``'s lines joined with ``"; "`` (pluggy's validation message takes three lines,
    which broke the ``plugins`` listing and the one-line errors)."""
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _defined_at(fn: object) -> str:
    """`` (at FILE:LINE)`` where the function ``fn`` is defined, "" when unknown."""
    code = getattr(inspect.unwrap(fn), "__code__", None) if callable(fn) else None
    return f" (at {code.co_filename}:{code.co_firstlineno})" if code is not None else ""


def _check_hook_parameter(impl: Any, param: str) -> None:
    """Refuse a hook implementation that does not take ``param`` (``def register_sensors():``)
    before calling it: the call's ``TypeError`` would point at the core's line that calls it,
    not at the plugin's function."""
    if param not in impl.argnames:
        name = impl.function.__name__
        raise PluginError(
            f"registration failed: the hook {name}() takes no parameter {param!r}; define it "
            f"as `def {name}({param}):`{_defined_at(impl.function)}"
        )


class Registry:
    """Holds the pluggy PluginManager, the plugin records and the named factories per family."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.records: dict[str, PluginRecord] = {}
        self._entries: dict[str, dict[str, Registration]] = {fam: {} for fam in FAMILIES}
        self._conflicts: dict[str, dict[str, list[Registration]]] = {fam: {} for fam in FAMILIES}
        #: Registrations refused because their name is reserved (a scorer preset's).
        self._refused: dict[str, dict[str, list[Registration]]] = {fam: {} for fam in FAMILIES}

    # ------------------------------------------------------------------ loading
    def load(self, *, defaults: bool = True, entry_points: bool = True) -> Registry:
        """Register the default plugins and then every ``gentlegrasp`` entry point."""
        disabled = _disabled_names()
        if entry_points:
            _import_timeout()  # a junk GENTLEGRASP_PLUGIN_TIMEOUT: one error, not every plugin
        if defaults:
            for modpath in DEFAULT_PLUGINS:
                name = modpath.rsplit(".", 1)[-1]
                rec = PluginRecord(
                    name=f"gentlegrasp.{name}",
                    distribution="gentlegrasp",
                    version=_dist_version("gentlegrasp"),
                    module=modpath,
                    builtin=True,
                )
                if rec.name in disabled or name in disabled:
                    rec.disabled = True
                    self.records[rec.name] = rec
                    continue
                self._load_module(rec)
        if entry_points:
            eps = []
            for ep in md.entry_points(group=ENTRY_POINT_GROUP):
                dist = getattr(ep, "dist", None)
                dname = dist.metadata["Name"] if dist is not None else None
                eps.append((dname != CORE_DISTRIBUTION, ep.name, dname or "", ep, dist))
            for _, _, dname, ep, dist in sorted(eps, key=lambda t: t[:3]):
                name = ep.name
                if name in self.records:  # same entry-point name from another distribution
                    name = f"{ep.name}@{dname or ep.value}"
                    if name in self.records:
                        continue  # the same distribution seen twice on sys.path
                rec = PluginRecord(
                    name=name,
                    distribution=dname or None,
                    version=dist.version if dist is not None else None,
                    module=ep.value,
                )
                if {ep.name, name} & disabled or (
                    rec.distribution and rec.distribution in disabled
                ):
                    rec.disabled = True
                    self.records[name] = rec
                    continue
                # a plugin's print() at import or registration goes to stderr: on stdout it
                # broke `plugins --json` and any command whose output is piped
                with contextlib.redirect_stdout(sys.stderr):
                    try:
                        obj = _timed_import(ep.load, rec)
                    except BaseException as exc:  # noqa: BLE001 - a broken plugin must not stop others
                        if isinstance(exc, KeyboardInterrupt | Terminated):
                            raise  # Ctrl-C / SIGTERM during a hanging import: the command ends
                        rec.error = (
                            str(exc)
                            if isinstance(exc, _ImportTimeout)
                            else f"import failed: {_short_error(exc)}"
                        )
                        self.records[rec.name] = rec
                        continue
                    self.register_plugin(obj, record=rec)
            self._warn_unknown_disabled(disabled, eps)
        return self

    def _warn_unknown_disabled(self, disabled: set[str], eps: list[tuple[Any, ...]]) -> None:
        """Warn (stderr) about GENTLEGRASP_DISABLE_PLUGINS names that match no plugin: a typo
        there silently disabled nothing."""
        known = set(self.records) | {m.rsplit(".", 1)[-1] for m in DEFAULT_PLUGINS}
        known |= {t[1] for t in eps} | {t[2] for t in eps if t[2]}
        unknown = sorted(disabled - known)
        import multiprocessing

        if unknown and multiprocessing.parent_process() is None:  # not again in each worker
            names = sorted(n for n in self.records if "@" not in n)
            print(
                f"warning: {DISABLE_ENV} names no plugin: {', '.join(map(repr, unknown))} "
                f"(plugin names: {', '.join(names)})",
                file=sys.stderr,
            )

    def _load_module(self, rec: PluginRecord) -> None:
        try:
            obj = importlib.import_module(rec.module)
        except Exception as exc:  # noqa: BLE001
            rec.error = f"import failed: {_short_error(exc)}"
            self.records[rec.name] = rec
            return
        self.register_plugin(obj, record=rec)

    def register_plugin(
        self, plugin: object, *, name: str | None = None, record: PluginRecord | None = None
    ) -> PluginRecord:
        """Register one plugin object (module, class or instance with hookimpls).

        Returns its record; on failure the record carries the error and nothing of the plugin
        stays registered.
        """
        if record is None:
            pname = name or getattr(plugin, "__name__", None) or type(plugin).__name__
            record = PluginRecord(
                name=pname,
                distribution=None,
                version=None,
                module=getattr(plugin, "__name__", repr(plugin)),
            )
        self.records[record.name] = record
        try:
            self.pm.register(plugin, name=record.name)
        except (ValueError, pluggy.PluginValidationError) as exc:
            hook = re.search(r"for hook '(\w+)'", str(exc))
            fn = getattr(plugin, hook.group(1), None) if hook else None
            record.error = f"validation failed: {_one_line(str(exc))}{_defined_at(fn)}"
            return record
        record.warnings.extend(self._hook_warnings(plugin))
        added: list[tuple[str, str]] = []
        try:
            for fam, hook in FAMILIES.items():
                record.registered[fam] = []
                for impl in getattr(self.pm.hook, hook).get_hookimpls():
                    if impl.plugin is not plugin:
                        continue
                    _check_hook_parameter(impl, "register")
                    impl.function(register=self._register_cb(fam, record, added))
        except Exception as exc:  # noqa: BLE001
            self._forget(record.name)
            record.registered = {}
            record.descriptions = {}
            record.conflicts = []
            record.error = (
                str(exc)
                if isinstance(exc, PluginError)
                else f"registration failed: {_short_error(exc)}"
            )
            self.pm.unregister(plugin)
        return record

    def _hook_warnings(self, plugin: object) -> list[str]:
        """Hook implementations that are never called: unknown hook names (typos) and functions
        named like a hook but not marked with ``@hookimpl``."""
        known = [*FAMILIES.values(), "register_commands"]
        out = []
        for caller in self.pm.get_hookcallers(plugin) or []:
            if not caller.has_spec():
                close = difflib.get_close_matches(caller.name, known, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                out.append(
                    f"unknown hook {caller.name!r}{hint} It is never called. Hooks: "
                    f"{', '.join(known)}."
                )
        marker = f"{hookspecs.PROJECT}_impl"
        for attr in dir(plugin):
            if attr.startswith("_") or not (
                attr in known or difflib.get_close_matches(attr, known, n=1, cutoff=0.9)
            ):
                continue
            fn = getattr(plugin, attr, None)
            if callable(fn) and not hasattr(fn, marker):
                out.append(f"{attr!r} is not decorated with @hookimpl; it is never called.")
        return out

    def _forget(self, plugin_name: str) -> None:
        """Drop every registration (and conflict entry) of ``plugin_name``."""
        for fam in FAMILIES:
            for n, regs in list(self._conflicts[fam].items()):
                regs[:] = [r for r in regs if r.plugin != plugin_name]
                if len(regs) <= 1:
                    del self._conflicts[fam][n]
                    for r in regs:
                        self._entries[fam][n] = r
                        self._clear_conflict(r.plugin, fam, n)
            for n in [n for n, r in self._entries[fam].items() if r.plugin == plugin_name]:
                del self._entries[fam][n]
            for n, regs in list(self._refused[fam].items()):
                regs[:] = [r for r in regs if r.plugin != plugin_name]
                if not regs:
                    del self._refused[fam][n]

    def _clear_conflict(self, plugin_name: str, family: str, name: str) -> None:
        rec = self.records.get(plugin_name)
        if rec is not None:
            rec.conflicts = [c for c in rec.conflicts if not c.startswith(f"{family} {name!r}")]

    def unregister_plugin(self, name: str) -> None:
        """Remove a plugin and everything it registered (used by tests)."""
        self._forget(name)
        self.records.pop(name, None)
        plugin = self.pm.get_plugin(name)
        if plugin is not None:
            self.pm.unregister(plugin)

    def _register_cb(
        self, family: str, record: PluginRecord, added: list[tuple[str, str]]
    ) -> Callable[..., None]:
        def register(
            name: str,
            factory: Callable[..., Any],
            config: type[BaseModel] | None = None,
            description: str = "",
        ) -> None:
            if not isinstance(name, str) or not _NAME_RE.match(name):
                raise PluginError(
                    f"invalid {family} name {name!r}: use lower-case letters, digits, '_' or '-'"
                )
            if not callable(factory):
                raise PluginError(f"{family} {name!r}: factory is not callable ({factory!r})")
            if config is not None and not (
                isinstance(config, type) and issubclass(config, BaseModel)
            ):
                raise PluginError(
                    f"{family} {name!r}: config must be a pydantic BaseModel subclass, got {config!r}"
                )
            if not description and factory.__doc__:
                description = factory.__doc__.strip().splitlines()[0]
            reg = Registration(family, name, factory, config, str(description), record.name)
            reserved = reserved_name(family, name)
            if reserved:  # listed, but never used: the name means the core's preset everywhere
                self._refused[family].setdefault(name, []).append(reg)
                record.conflicts.append(f"{family} {name!r} {reserved}; rename the scorer")
                record.registered[family].append(name)
                record.descriptions.setdefault(family, {})[name] = reg.description
                return
            existing = self._entries[family].get(name)
            if existing is not None and existing.plugin == record.name:
                raise PluginError(f"{family} {name!r} registered twice by {record.name}")
            if existing is not None:
                regs = self._conflicts[family].setdefault(name, [existing])
                regs.append(reg)
                owners = ", ".join(self._label(r.plugin) for r in regs)
                note = f"{family} {name!r} is registered by several plugins: {owners}"
                for r in regs:
                    rec = self.records.get(r.plugin)
                    if rec is not None:
                        rec.conflicts = [
                            c for c in rec.conflicts if not c.startswith(f"{family} {name!r}")
                        ]
                        rec.conflicts.append(note)
            else:
                self._entries[family][name] = reg
            record.registered[family].append(name)
            record.descriptions.setdefault(family, {})[name] = reg.description
            added.append((family, name))

        return register

    # ------------------------------------------------------------------ commands
    def add_commands(self, cli: Any) -> None:
        """Let every loaded plugin add CLI sub-commands; a failing plugin is recorded, not fatal.

        A plugin may add commands, also to an existing group (``evaluate stiffness``), but not
        replace or remove an existing one (the core's or an earlier plugin's): such a change is
        undone and recorded as the plugin's error. What it added is listed on its record as
        ``"NAME"`` or ``"GROUP NAME"``.
        """
        commands: dict[str, Any] = getattr(cli, "commands", {})
        owners = {c: "the core" for c in _command_paths(commands)}
        for impl in self.pm.hook.register_commands.get_hookimpls():
            name = self.pm.get_name(impl.plugin)
            rec = self.records.get(name)
            before = _command_tree(commands)
            try:
                _check_hook_parameter(impl, "cli")
                impl.function(cli=cli)
            except Exception as exc:  # noqa: BLE001
                if rec is not None:
                    rec.error = (
                        str(exc).replace("registration failed", "register_commands failed", 1)
                        if isinstance(exc, PluginError)
                        else f"register_commands failed: {_short_error(exc)}"
                    )
                _restore_commands(commands, before)
                continue
            after = _command_paths(commands)
            taken = sorted(c for c, obj in _flat(before).items() if after.get(c) is not obj)
            if taken:
                _restore_commands(commands, before, keep_new=True)
                after = _command_paths(commands)
                if rec is not None:
                    rec.error = "register_commands tried to replace " + ", ".join(
                        f"the command {c!r} of {owners[c]}" for c in taken
                    )
            new = sorted(set(after) - set(_flat(before)))
            for c in new:
                owners[c] = f"plugin {self._label(name)}"
            if rec is not None:
                rec.commands = new

    # ------------------------------------------------------------------ lookup
    def names(self, family: str) -> list[str]:
        return sorted(self._entries[_check_family(family)])

    def get(self, family: str, name: str, *, where: str = "") -> Registration:
        """The registration of ``name``; an unknown name lists the registered ones and a name
        that two plugins registered is an error naming both."""
        entries = self._entries[_check_family(family)]
        if name in self._conflicts[family]:
            regs = self._conflicts[family][name]
            kind = family[:-1].replace("_", " ")
            owners = " and ".join(self._label(r.plugin) for r in regs)
            skip = ",".join(r.plugin for r in regs[1:])
            raise ConfigError(
                f"{where}: {kind} {name!r} is registered by {len(regs)} plugins: {owners}; "
                f"uninstall all but one, or skip the others with {DISABLE_ENV}={skip}"
            )
        if isinstance(name, str) and name in entries:
            return entries[name]
        if isinstance(name, str) and name in self._refused[family]:
            regs = self._refused[family][name]
            owners = " and ".join(self._label(r.plugin) for r in regs)
            skip = ",".join(r.plugin for r in regs)
            raise ConfigError(
                f"{where}: {family[:-1].replace('_', ' ')} {name!r} {reserved_name(family, name)}; "
                f"the registration by plugin {owners} is refused (rename it there, or skip it "
                f"with {DISABLE_ENV}={skip})"
            )
        raise ConfigError(
            unknown_name_message(
                where,
                family,
                name,
                list(entries),
                [r for r in self.records.values() if r.error or r.warnings or r.disabled],
                presets=_presets_of(family),
            )
        )

    def _label(self, plugin_name: str) -> str:
        rec = self.records.get(plugin_name)
        return rec.label if rec is not None else plugin_name

    def describe(self, registration: Registration) -> str:
        """``plugin NAME (DISTRIBUTION VERSION)`` of a registration, for error messages."""
        return f"plugin {self._label(registration.plugin)}"

    def conflicts(self, family: str) -> dict[str, list[Registration]]:
        """Names of ``family`` registered by more than one plugin."""
        return {n: list(r) for n, r in self._conflicts[_check_family(family)].items()}

    def create(
        self, family: str, name: str, options: dict[str, Any] | None = None, *, where: str = ""
    ) -> Any:
        return self.get(family, name, where=where).build(options, where=where)

    def failed_plugins(self) -> list[PluginRecord]:
        """Plugins that failed to load or that share a factory name with another plugin."""
        return [r for r in self.records.values() if r.failed]

    def registrations(self, family: str) -> list[Registration]:
        return [self._entries[_check_family(family)][n] for n in self.names(family)]


def _subcommands(obj: Any) -> dict[str, Any] | None:
    """The sub-commands of a click group (its ``commands`` dict), None for a plain command."""
    subs = getattr(obj, "commands", None)
    return subs if isinstance(subs, dict) else None


def _command_tree(commands: dict[str, Any]) -> dict[str, tuple[Any, dict[str, Any] | None]]:
    """A snapshot of ``commands``: name -> (command, a copy of its sub-commands or None)."""
    return {c: (obj, dict(_subcommands(obj) or {}) or None) for c, obj in commands.items()}


def _flat(tree: dict[str, tuple[Any, dict[str, Any] | None]]) -> dict[str, Any]:
    """``"NAME"`` and ``"GROUP NAME"`` -> command, of a :func:`_command_tree` snapshot."""
    out = {c: obj for c, (obj, _) in tree.items()}
    for c, (_, subs) in tree.items():
        out.update({f"{c} {s}": o for s, o in (subs or {}).items()})
    return out


def _command_paths(commands: dict[str, Any]) -> dict[str, Any]:
    """``"NAME"`` and ``"GROUP NAME"`` (one level of groups) -> command, as they are now."""
    return _flat(_command_tree(commands))


def _restore_commands(
    commands: dict[str, Any],
    before: dict[str, tuple[Any, dict[str, Any] | None]],
    *,
    keep_new: bool = False,
) -> None:
    """Put the commands (and the groups' sub-commands) of ``before`` back; with ``keep_new``
    what was added beside them stays, else it is removed too."""
    added = {c: o for c, o in commands.items() if c not in before} if keep_new else {}
    commands.clear()
    commands.update({c: obj for c, (obj, _) in before.items()})
    commands.update(added)
    for _c, (obj, subs) in before.items():
        cur = _subcommands(obj)
        if cur is None:
            continue
        extra = {s: o for s, o in cur.items() if s not in (subs or {})} if keep_new else {}
        cur.clear()
        cur.update(subs or {})
        cur.update(extra)


def reserved_name(family: str, name: str) -> str:
    """Why ``name`` may not be registered in ``family`` ("" when it may): the scorer presets of
    :data:`gentlegrasp.evaluation.SCORER_PRESETS` whose stage is another scorer (``rerank`` is
    ``stiffness_fge`` with options; ``fge`` is the ``fge`` scorer itself, so not reserved) mean
    the preset in ``evaluate grasps``, ``demo``, ``validate`` and ``run`` alike. A plugin's
    scorer of that name would be shadowed in some commands and used in others."""
    if family != "grasp_scorers":
        return ""
    from .presets import SCORER_PRESETS

    preset = SCORER_PRESETS.get(name)
    if preset is None or preset["type"] == name:
        return ""
    return (
        f"is reserved: the scorer preset {name!r} ({preset['type']} with preset options) in "
        "`evaluate grasps`, `demo`, `validate` and `run`"
    )


def _presets_of(family: str) -> list[str]:
    """The preset names that every command takes where it takes a name of ``family`` (the
    scorer presets of :data:`gentlegrasp.presets.SCORER_PRESETS`; none for other families)."""
    if family != "grasp_scorers":
        return []
    from .presets import SCORER_PRESETS

    return list(SCORER_PRESETS)


def unknown_name_message(
    where: str,
    family: str,
    name: object,
    known: Iterable[str],
    failed: Iterable[PluginRecord] = (),
    *,
    presets: Iterable[str] = (),
) -> str:
    """``WHERE: unknown KIND 'NAME'; did you mean 'X'? Registered: ... [Presets: ...]`` (the
    did-you-mean looks among the registered names and ``presets``, the names a command also
    takes; a name is never suggested for itself), then what failed to load."""
    from .validation import clip, short_repr

    known = sorted(known)
    presets = list(presets)
    kind = family[:-1].replace("_", " ")
    shown = short_repr(name)
    msg = f"{where}: unknown {kind} {shown}" if where else f"unknown {kind} {shown}"
    candidates = [n for n in dict.fromkeys([*known, *presets]) if n != name]
    close = difflib.get_close_matches(clip(str(name), 100), candidates, n=1)
    msg += f"; did you mean {close[0]!r}?" if close else "."
    msg += f" Registered: {', '.join(known) if known else '(none)'}."
    if presets:
        msg += f" Presets: {', '.join(presets)}."
    failed = list(failed)
    off = sorted(r.name for r in failed if r.disabled)
    if off:
        msg += (
            f" (Disabled by {DISABLE_ENV}: {', '.join(off)}; a disabled plugin registers nothing.)"
        )
    bad = [f"{r.name}: {clip(r.error, 300)}" for r in failed if r.error and not r.disabled]
    if bad:
        msg += f" (Plugins that failed to load: {'; '.join(bad)}; see `gentlegrasp plugins`.)"
    warned = [r.name for r in failed if not r.error and not r.disabled and r.warnings]
    if warned:
        msg += f" (Plugins with warnings, e.g. a misspelled hook: {', '.join(warned)}; see `gentlegrasp plugins`.)"
    return msg


class _ImportTimeout(BaseException):
    """Raised into a plugin import that ran past its time (BaseException: a plugin's own
    ``except Exception`` cannot swallow it)."""


#: Largest GENTLEGRASP_PLUGIN_TIMEOUT accepted, in seconds (a day; the alarm timer overflows
#: on much larger values, which used to fail every plugin).
MAX_IMPORT_TIMEOUT_S = 86400.0


def _import_timeout() -> float:
    """Seconds from GENTLEGRASP_PLUGIN_TIMEOUT (unset or blank: the default); a value that is
    not a number in (0, 86400] is a :class:`~gentlegrasp.errors.UserError`, not silently the
    default."""
    raw = os.environ.get(TIMEOUT_ENV, "")
    if not raw.strip():
        return DEFAULT_IMPORT_TIMEOUT_S
    try:
        t = float(raw)
    except ValueError:
        t = math.nan
    if not 0 < t <= MAX_IMPORT_TIMEOUT_S:  # also NaN
        from .errors import UserError

        raise UserError(
            f"{TIMEOUT_ENV}={raw[:40]!r}: expected seconds, a number above 0 and at most "
            f"{MAX_IMPORT_TIMEOUT_S:g}; unset it for the default {DEFAULT_IMPORT_TIMEOUT_S:g}"
        )
    return t


def _timed_import(load: Callable[[], Any], rec: PluginRecord) -> Any:
    """Run ``load()`` (an entry point's import) with a "still importing" warning after
    :data:`SLOW_IMPORT_S` and, in the main thread where no other alarm is set, a hard timeout."""
    from . import _startup
    from .io import _terminate_raises

    skip = f"{DISABLE_ENV}={rec.name}"
    timeout = _import_timeout()
    delay = min(SLOW_IMPORT_S, timeout * 0.5)  # the warning comes before the timeout
    use_alarm = (
        hasattr(signal, "setitimer")
        and threading.current_thread() is threading.main_thread()
        and signal.getitimer(signal.ITIMER_REAL)[0] == 0
    )
    # the real numbers: GENTLEGRASP_PLUGIN_TIMEOUT=2 warns after 1 s and gives up after 2 s
    gives_up = f" (gives up after {timeout:g} s)" if use_alarm else ""

    def warn() -> None:
        print(
            f"warning: still importing plugin {rec.label} after {delay:g} s; "
            f"if it hangs, press Ctrl-C and skip it with {skip}{gives_up}",
            file=sys.stderr,
            flush=True,
        )

    timer = threading.Timer(delay, warn)
    timer.daemon = True
    old_handler = None
    if use_alarm:

        def on_alarm(signum: int, frame: Any) -> None:
            raise _ImportTimeout(
                f"import timed out after {timeout:g} s (hangs?); skip it with {skip} "
                f"or allow longer with {TIMEOUT_ENV}=SECONDS"
            )

        old_handler = signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout)
    timer.start()
    try:
        # SIGTERM / SIGHUP raise Terminated (`terminated`, 143 / 129, as Ctrl-C prints
        # `interrupted`): during a hanging import they ended the command without a line. In
        # the command's own process only: a pool worker that a failing run terminates while
        # it imports must just end (a Terminated there is an 'Exception in initializer'
        # traceback on the command's stderr)
        with _terminate_raises() if _startup.in_the_command() else contextlib.nullcontext():
            return load()
    finally:
        timer.cancel()
        if use_alarm:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, old_handler)


def _check_family(family: str) -> str:
    if family not in FAMILIES:
        raise ValueError(f"unknown plugin family {family!r}; expected one of {sorted(FAMILIES)}")
    return family


def _dist_version(name: str) -> str | None:
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None


_REGISTRY: Registry | None = None


def warn_failed_plugins() -> None:
    """One ``warning:`` line on stderr naming the plugins that failed to load or conflict
    (``validate``, ``run``, ``evaluate grasps``); nothing when there are none."""
    failed = get_registry().failed_plugins()
    if failed:
        print(
            f"warning: {len(failed)} plugin(s) failed to load or conflict: "
            f"{', '.join(r.name for r in failed)}; see `gentlegrasp plugins`",
            file=sys.stderr,
            flush=True,
        )


def get_registry(*, reload: bool = False) -> Registry:
    """The process-wide registry, loaded on first use."""
    global _REGISTRY
    if _REGISTRY is None or reload:
        _REGISTRY = Registry().load()
    return _REGISTRY
