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


def test_duplicate_name_is_a_conflict_naming_both(registry: Registry):
    """Neither plugin wins by load order: the shared name is unusable (an error naming both
    plugins), the newcomer's other names stay, and removing one plugin resolves it."""

    class Dup:
        @hookimpl
        def register_backends(self, register):
            register("other_ok", object)
            register("fake", object)

    rec = registry.register_plugin(Dup(), name="dup-plugin")
    assert rec.error is None and rec.failed and rec.status == "conflict"
    assert "fake-world" in rec.conflicts[0] and "dup-plugin" in rec.conflicts[0]
    assert registry.records["fake-world"].conflicts == rec.conflicts
    assert "other_ok" in registry.names("backends")
    with pytest.raises(ConfigError) as e:
        registry.get("backends", "fake", where="cfg.yaml: backend.type")
    msg = str(e.value)
    assert msg.startswith("cfg.yaml: backend.type: backend 'fake' is registered by 2 plugins")
    assert "fake-world" in msg and "dup-plugin" in msg
    assert "GENTLEGRASP_DISABLE_PLUGINS=dup-plugin" in msg
    registry.unregister_plugin("dup-plugin")
    assert registry.get("backends", "fake").plugin == "fake-world"
    assert registry.records["fake-world"].conflicts == [] and registry.records["fake-world"].ok


def test_same_plugin_registering_a_name_twice_fails(registry: Registry):
    class Twice:
        @hookimpl
        def register_sensors(self, register):
            register("twice", object)
            register("twice", object)

    rec = registry.register_plugin(Twice(), name="twice")
    assert "registered twice" in rec.error and "twice" not in registry.names("sensors")


def test_misspelled_or_undecorated_hook_is_a_warning(registry: Registry):
    class Typo:
        @hookimpl
        def register_stiffness_estimator(self, register):  # missing "s"
            register("never", object)

        def register_backends(self, register):  # no @hookimpl
            register("never_either", object)

    rec = registry.register_plugin(Typo(), name="typo")
    assert rec.status == "warning" and rec.error is None
    assert any(
        "unknown hook 'register_stiffness_estimator'" in w
        and "did you mean 'register_stiffness_estimators'" in w
        for w in rec.warnings
    ), rec.warnings
    assert any("'register_backends' is not decorated with @hookimpl" in w for w in rec.warnings)
    # a correct plugin has no warnings
    assert registry.records["fake-world"].warnings == []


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
