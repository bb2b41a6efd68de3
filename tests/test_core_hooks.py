"""Hook specs are documented, and plugins register through them like third-party code."""

from __future__ import annotations

import inspect

import pytest

from gentlegrasp import hookimpl, hookspecs
from gentlegrasp.errors import ConfigError
from gentlegrasp.plugins import FAMILIES, Registry


def _hook_functions():
    return [
        (name, fn)
        for name, fn in inspect.getmembers(hookspecs, inspect.isfunction)
        if hasattr(fn, "gentlegrasp_spec")
    ]


def test_every_hook_is_documented():
    hooks = _hook_functions()
    names = {n for n, _ in hooks}
    assert names == {*FAMILIES.values(), "register_commands"}
    for name, fn in hooks:
        doc = inspect.getdoc(fn) or ""
        assert len(doc.split()) >= 15, f"hook {name} lacks reference documentation"


def test_register_collects_named_factories(registry: Registry):
    assert "fake" in registry.names("backends")
    assert registry.names("stiffness_estimators") == ["constant", "ground_truth"]
    rec = registry.records["fake-world"]
    assert rec.ok and rec.registered["grasp_scorers"] == ["highest"]


def test_register_and_unregister_in_finally():
    reg = Registry().load(entry_points=False)

    class Extra:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("extra", object)

    reg.register_plugin(Extra(), name="extra")
    try:
        assert "extra" in reg.names("grasp_scorers")
    finally:
        reg.unregister_plugin("extra")
    assert "extra" not in reg.names("grasp_scorers")
    assert reg.pm.get_plugin("extra") is None


def test_duplicate_name_is_an_error_naming_both(registry: Registry):
    class Dup:
        @hookimpl
        def register_backends(self, register):
            register("other_ok", object)
            register("fake", object)

    rec = registry.register_plugin(Dup(), name="dup-plugin")
    assert rec.error is not None
    assert "fake" in rec.error and "fake-world" in rec.error and "dup-plugin" in rec.error
    # nothing of the failed plugin stays registered, the first plugin keeps its name
    assert "other_ok" not in registry.names("backends")
    assert registry.get("backends", "fake").plugin == "fake-world"


def test_register_validates_arguments(registry: Registry):
    class Bad:
        @hookimpl
        def register_sensors(self, register):
            register("Bad Name!", object)

    rec = registry.register_plugin(Bad(), name="bad-name")
    assert "invalid sensors name" in rec.error

    class NotCallable:
        @hookimpl
        def register_sensors(self, register):
            register("nc", 42)

    assert "not callable" in registry.register_plugin(NotCallable(), name="nc").error


def test_hookimpl_with_unknown_argument_fails_validation():
    reg = Registry()

    class Wrong:
        @hookimpl
        def register_backends(self, register, extra_arg):
            pass

    rec = reg.register_plugin(Wrong(), name="wrong")
    assert rec.error is not None and "validation failed" in rec.error


def test_unknown_name_suggests_the_closest(registry: Registry):
    with pytest.raises(ConfigError) as e:
        registry.get("stiffness_estimators", "constnt", where="cfg.yaml: estimator.type")
    msg = str(e.value)
    assert "cfg.yaml: estimator.type" in msg
    assert "did you mean 'constant'" in msg
    assert "ground_truth" in msg
