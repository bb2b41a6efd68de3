"""Plugin discovery and the registry of named factories.

Plugins come from two places, registered the same way: the core's default plugins (module paths
in :data:`DEFAULT_PLUGINS`) and every entry point of the ``gentlegrasp`` group. Entry points are
loaded one at a time: a plugin that fails to import, register or validate is recorded with its
distribution, version and error and never stops the others (pluggy's own
``load_setuptools_entrypoints`` aborts on the first failure). ``GENTLEGRASP_DISABLE_PLUGINS``
holds a comma-separated list of plugin (entry-point) or distribution names to skip.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata as md
import os
import re
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy
from pydantic import BaseModel

from . import hookspecs
from .errors import ConfigError, PluginError
from .validation import validate_model

__all__ = [
    "DEFAULT_PLUGINS",
    "DISABLE_ENV",
    "ENTRY_POINT_GROUP",
    "FAMILIES",
    "PluginRecord",
    "Registration",
    "Registry",
    "get_registry",
]

ENTRY_POINT_GROUP = "gentlegrasp"
DISABLE_ENV = "GENTLEGRASP_DISABLE_PLUGINS"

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
    commands: list[str] = field(default_factory=list)
    error: str | None = None
    disabled: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None and not self.disabled

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "module": self.module,
            "builtin": self.builtin,
            "status": "disabled" if self.disabled else ("error" if self.error else "ok"),
            "registered": {fam: sorted(names) for fam, names in self.registered.items() if names},
            "commands": sorted(self.commands),
            "error": self.error,
        }


def _disabled_names() -> set[str]:
    raw = os.environ.get(DISABLE_ENV, "")
    return {n.strip() for n in raw.split(",") if n.strip()}


def _short_error(exc: BaseException) -> str:
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" (at {last[0].filename}:{last[0].lineno})" if last else ""
    return f"{type(exc).__name__}: {exc}{where}"


class Registry:
    """Holds the pluggy PluginManager, the plugin records and the named factories per family."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.records: dict[str, PluginRecord] = {}
        self._entries: dict[str, dict[str, Registration]] = {fam: {} for fam in FAMILIES}

    # ------------------------------------------------------------------ loading
    def load(self, *, defaults: bool = True, entry_points: bool = True) -> Registry:
        """Register the default plugins and then every ``gentlegrasp`` entry point."""
        disabled = _disabled_names()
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
            for ep in sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
                dist = getattr(ep, "dist", None)
                rec = PluginRecord(
                    name=ep.name,
                    distribution=dist.metadata["Name"] if dist is not None else None,
                    version=dist.version if dist is not None else None,
                    module=ep.value,
                )
                if ep.name in self.records:
                    rec.error = f"plugin name {ep.name!r} is already taken by {self.records[ep.name].module}"
                    self.records[f"{ep.name}@{rec.distribution}"] = rec
                    continue
                if ep.name in disabled or (rec.distribution and rec.distribution in disabled):
                    rec.disabled = True
                    self.records[ep.name] = rec
                    continue
                try:
                    obj = ep.load()
                except BaseException as exc:  # noqa: BLE001 - a broken plugin must not stop others
                    if isinstance(exc, KeyboardInterrupt):
                        raise
                    rec.error = f"import failed: {_short_error(exc)}"
                    self.records[rec.name] = rec
                    continue
                self.register_plugin(obj, record=rec)
        return self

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
            record.error = f"validation failed: {exc}"
            return record
        added: list[tuple[str, str]] = []
        try:
            for fam, hook in FAMILIES.items():
                record.registered[fam] = []
                for impl in getattr(self.pm.hook, hook).get_hookimpls():
                    if impl.plugin is not plugin:
                        continue
                    impl.function(register=self._register_cb(fam, record, added))
        except Exception as exc:  # noqa: BLE001
            for fam, n in added:
                self._entries[fam].pop(n, None)
            record.registered = {}
            record.error = (
                str(exc)
                if isinstance(exc, PluginError)
                else f"registration failed: {_short_error(exc)}"
            )
            self.pm.unregister(plugin)
        return record

    def unregister_plugin(self, name: str) -> None:
        """Remove a plugin and everything it registered (used by tests)."""
        rec = self.records.pop(name, None)
        plugin = self.pm.get_plugin(name)
        if plugin is not None:
            self.pm.unregister(plugin)
        for fam in FAMILIES:
            for n in [n for n, r in self._entries[fam].items() if r.plugin == name]:
                del self._entries[fam][n]
        del rec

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
            existing = self._entries[family].get(name)
            if existing is not None:
                other = self.records.get(existing.plugin)
                other_desc = (
                    f"{existing.plugin} ({other.distribution})" if other else existing.plugin
                )
                raise PluginError(
                    f"duplicate {family} name {name!r}: registered by {other_desc} and by "
                    f"{record.name} ({record.distribution})"
                )
            if not description and factory.__doc__:
                description = factory.__doc__.strip().splitlines()[0]
            self._entries[family][name] = Registration(
                family, name, factory, config, description, record.name
            )
            record.registered[family].append(name)
            added.append((family, name))

        return register

    # ------------------------------------------------------------------ commands
    def add_commands(self, cli: Any) -> None:
        """Let every loaded plugin add CLI sub-commands; a failing plugin is recorded, not fatal."""
        for impl in self.pm.hook.register_commands.get_hookimpls():
            name = self.pm.get_name(impl.plugin)
            rec = self.records.get(name)
            before = set(getattr(cli, "commands", {}))
            try:
                impl.function(cli=cli)
            except Exception as exc:  # noqa: BLE001
                if rec is not None:
                    rec.error = f"register_commands failed: {_short_error(exc)}"
                continue
            if rec is not None:
                rec.commands = sorted(set(getattr(cli, "commands", {})) - before)

    # ------------------------------------------------------------------ lookup
    def names(self, family: str) -> list[str]:
        return sorted(self._entries[_check_family(family)])

    def get(self, family: str, name: str, *, where: str = "") -> Registration:
        """The registration of ``name``; an unknown name lists the registered ones."""
        entries = self._entries[_check_family(family)]
        if name in entries:
            return entries[name]
        raise ConfigError(
            unknown_name_message(where, family, name, list(entries), self.failed_plugins())
        )

    def create(
        self, family: str, name: str, options: dict[str, Any] | None = None, *, where: str = ""
    ) -> Any:
        return self.get(family, name, where=where).build(options, where=where)

    def failed_plugins(self) -> list[PluginRecord]:
        return [r for r in self.records.values() if r.error]

    def registrations(self, family: str) -> list[Registration]:
        return [self._entries[_check_family(family)][n] for n in self.names(family)]


def unknown_name_message(
    where: str, family: str, name: object, known: Iterable[str], failed: Iterable[PluginRecord] = ()
) -> str:
    known = sorted(known)
    kind = family[:-1].replace("_", " ")
    msg = f"{where}: unknown {kind} {name!r}" if where else f"unknown {kind} {name!r}"
    close = difflib.get_close_matches(str(name), known, n=1)
    if close:
        msg += f"; did you mean {close[0]!r}?"
    msg += f" Registered: {', '.join(known) if known else '(none)'}."
    bad = [r.name for r in failed]
    if bad:
        msg += f" (Plugins that failed to load: {', '.join(bad)}; see `gentlegrasp plugins`.)"
    return msg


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


def get_registry(*, reload: bool = False) -> Registry:
    """The process-wide registry, loaded on first use."""
    global _REGISTRY
    if _REGISTRY is None or reload:
        _REGISTRY = Registry().load()
    return _REGISTRY
