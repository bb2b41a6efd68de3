"""What the core asks of a plugin's objects and options, and where it says so: the Protocol
check sees every member (also annotation-only ones), ``validate`` refuses what ``run`` will
refuse when that is certain without building, the docs' hook table lists every member."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

import numpy as np
import pytest
from pydantic import BaseModel, ConfigDict, Field, model_validator

from gentlegrasp import CameraIntrinsics, Frame, hookimpl
from gentlegrasp.config import validate_config
from gentlegrasp.errors import ConfigError
from gentlegrasp.pipeline import Pipeline, StageError
from gentlegrasp.protocols import (
    Backend,
    GraspScorer,
    Sensor,
    StiffnessEstimator,
    known_missing,
    protocol_members,
)

REPO = Path(__file__).resolve().parent.parent
CFG = {
    "backend": {"type": "none"},
    "sensor": {"type": "no_intrinsics"},
    "scorer": {"type": "highest"},
    "execute": {"enabled": False},
}


def _frame() -> Frame:
    K = CameraIntrinsics.from_fov(32, 32, 69.0, 54.0)
    return Frame(np.zeros((32, 32, 3), np.uint8), np.full((32, 32), 0.5, np.float32), K, np.eye(4))


class NoIntrinsics:
    """Only ``capture``, as the reviewer's sensor: no ``__init__``, so no instance can have
    ``intrinsics``; known without building it."""

    needs_backend = False

    def capture(self, backend, T_world_cam=None):
        return _frame()


class NoIntrinsicsInit:
    """The same, with an ``__init__`` that might have set ``intrinsics``: known only once built."""

    needs_backend = False

    def __init__(self) -> None:
        self.frames = 1

    def capture(self, backend, T_world_cam=None):
        return _frame()


class WithIntrinsics(NoIntrinsicsInit):
    def __init__(self) -> None:
        self.intrinsics = _frame().intrinsics


class _Plugin:
    @hookimpl
    def register_sensors(self, register):
        register("no_intrinsics", NoIntrinsics)
        register("no_intrinsics_init", NoIntrinsicsInit)
        register("with_intrinsics", WithIntrinsics)


@pytest.fixture
def reg(registry):
    registry.register_plugin(_Plugin(), name="sens")
    return registry


def test_protocol_members_include_annotation_only_attributes():
    assert protocol_members(Sensor) == ["intrinsics", "capture"]
    assert protocol_members(Backend) == ["reset", "observation_pose", "render", "execute", "close"]
    assert protocol_members(StiffnessEstimator) == ["estimate"]
    assert protocol_members(GraspScorer) == ["score"]


def test_known_missing_only_when_certain():
    assert known_missing(Sensor, NoIntrinsics) == ["intrinsics"]
    assert known_missing(Sensor, NoIntrinsicsInit) == []  # __init__ may set it
    assert known_missing(Sensor, WithIntrinsics) == []
    assert known_missing(Sensor, lambda: None) == []  # a function: unknown until called


def test_validate_refuses_a_sensor_class_that_cannot_have_intrinsics(reg):
    with pytest.raises(StageError) as e:
        validate_config(CFG, source="sens.yaml", registry=reg)
    msg = str(e.value)
    assert e.value.exit_code == 1
    assert msg.startswith("sens.yaml: sensor 'no_intrinsics' (plugin sens): ")
    assert "does not satisfy Sensor (missing: intrinsics;" in msg


def test_run_names_an_annotation_only_member_that_is_missing(reg):
    cfg = validate_config({**CFG, "sensor": {"type": "no_intrinsics_init"}}, registry=reg)
    with pytest.raises(StageError) as e:
        Pipeline.from_config(cfg, registry=reg, source="sens.yaml")
    assert e.value.exit_code == 1
    assert "the factory built NoIntrinsicsInit, which does not satisfy Sensor" in str(e.value)
    assert "(missing: intrinsics;" in str(e.value)


def test_a_sensor_with_intrinsics_runs(reg):
    cfg = validate_config({**CFG, "sensor": {"type": "with_intrinsics"}}, registry=reg)
    with Pipeline.from_config(cfg, registry=reg) as pipe:
        assert pipe.run().chosen is not None


def _hook_table() -> dict[str, str]:
    text = (REPO / "docs" / "plugins.md").read_text()
    section = text.split("## Hooks", 1)[1].split("\n\n", 2)[1]
    rows = [r for r in section.splitlines() if r.startswith("| `register_")]
    return {re.match(r"\| `(register_\w+)", r).group(1): r for r in rows}


def test_docs_hook_table_lists_every_hook_and_protocol_member():
    from gentlegrasp.plugins import FAMILIES

    rows = _hook_table()
    assert set(rows) == {*FAMILIES.values(), "register_commands"}
    for hook, proto in (
        ("register_sensors", Sensor),
        ("register_stiffness_estimators", StiffnessEstimator),
        ("register_grasp_scorers", GraspScorer),
        ("register_backends", Backend),
    ):
        for member in protocol_members(proto):
            assert re.search(rf"\b{member}\b", rows[hook]), (hook, member)


# ------------------------------------------- unknown option keys of a plain pydantic model
class _Pad(BaseModel):
    width: float = 0.02


class PlainOptions(BaseModel):  # a plain model (the hook spec allows it): extra="ignore"
    opening: float = Field(default=0.08, gt=0, le=0.14)
    pads: list[_Pad] = Field(default_factory=list)
    names: dict[str, _Pad] = Field(default_factory=dict)  # keys are names, not options


class FreeOptions(BaseModel):  # extra="allow" on purpose: the plugin reads model_extra
    model_config = ConfigDict(extra="allow")
    opening: float = 0.08


class Scorer:
    def __init__(self, options) -> None:
        self.options = options

    def score(self, frame, stiffness, gripper):
        return []


class _PlainPlugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("plain", Scorer, config=PlainOptions)
        register("free", Scorer, config=FreeOptions)


@pytest.fixture
def plain(reg):
    reg.register_plugin(_PlainPlugin(), name="plain-plugin")
    return reg


def test_a_plain_model_refuses_a_misspelt_option_everywhere(plain):
    cfg = {**CFG, "sensor": {"type": "with_intrinsics"}}
    with pytest.raises(ConfigError) as e:
        validate_config({**cfg, "scorer": {"type": "plain", "openingg": 0.05}}, registry=plain)
    assert str(e.value) == (
        "<config>: scorer.openingg: unknown option; did you mean 'opening'? "
        "Allowed: opening, pads, names (scorer 'plain', plugin plain-plugin)"
    )
    with pytest.raises(ConfigError, match=r"scorer\.pads\[1\]\.widht: unknown option; did you"):
        validate_config(
            {**cfg, "scorer": {"type": "plain", "pads": [{}, {"widht": 0.01}]}}, registry=plain
        )
    with pytest.raises(ConfigError, match=r"^x\.openingg: unknown option"):  # the factory's check
        plain.create("grasp_scorers", "plain", {"openingg": 0.05}, where="x")
    # what the model allows still passes, and a typo next to a bad value is named too
    built = plain.create("grasp_scorers", "plain", {"opening": 0.05, "names": {"a": {}}})
    assert built.options.opening == 0.05 and built.options.names["a"].width == 0.02
    with pytest.raises(ConfigError, match=r"opening: Input should be .*unknown key: s\.top_kk"):
        plain.create("grasp_scorers", "plain", {"opening": 9, "top_kk": 1}, where="s")


def test_evaluate_refuses_a_misspelt_option_of_a_plain_model(plain, tmp_path):
    from gentlegrasp.evaluation import parse_stage

    f = tmp_path / "mine.yaml"
    f.write_text("type: plain\nopeningg: 0.05\n")
    with pytest.raises(ConfigError, match=r"mine.yaml: openingg: unknown option; did you mean"):
        parse_stage(str(f), "grasp_scorers", plain, option="--scorer")


def test_a_model_with_extra_allow_keeps_its_extra_keys(plain):
    built = plain.create("grasp_scorers", "free", {"colour": "red"})
    assert built.options.model_extra == {"colour": "red"}


class IgnoringOptions(BaseModel):  # extra="ignore" said on purpose: shared config keys dropped
    model_config = ConfigDict(extra="ignore")
    opening: float = 0.08


class LegacyOptions(BaseModel):  # renames an old key before validation
    opening: float = 0.08

    @model_validator(mode="before")
    @classmethod
    def _legacy_width(cls, data):
        if isinstance(data, dict) and "width" in data:
            data = {**data, "opening": data["width"]}
            del data["width"]
        return data


class NestedOptions(BaseModel):  # plain; options nested in dict values and a fixed tuple
    per_item: dict[str, _Pad] = Field(default_factory=dict)
    pair: tuple[_Pad, _Pad] = (_Pad(), _Pad())


class _ChosenPlugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("ignoring", Scorer, config=IgnoringOptions)
        register("legacy", Scorer, config=LegacyOptions)
        register("nested", Scorer, config=NestedOptions)


def test_what_a_model_chose_itself_is_respected(reg):
    """Review: an explicit extra="ignore" and a before-validator that renames a legacy key
    were refused as unknown options (the raw keys were walked as for an unset extra)."""
    reg.register_plugin(_ChosenPlugin(), name="chosen")
    assert reg.create("grasp_scorers", "ignoring", {"note": "shared"}).options.opening == 0.08
    assert reg.create("grasp_scorers", "legacy", {"width": 0.07}).options.opening == 0.07
    # (a model that rewrites its input is left to pydantic: its raw keys say nothing)


def test_typos_in_dict_values_and_fixed_tuples_are_refused(reg):
    reg.register_plugin(_ChosenPlugin(), name="chosen")
    with pytest.raises(ConfigError, match=r"^x\.per_item\.box\.widht: unknown option"):
        reg.create("grasp_scorers", "nested", {"per_item": {"box": {"widht": 2}}}, where="x")
    with pytest.raises(ConfigError, match=r"^x\.pair\[1\]\.widht: unknown option"):
        reg.create("grasp_scorers", "nested", {"pair": [{}, {"widht": 2}]}, where="x")
    built = reg.create("grasp_scorers", "nested", {"per_item": {"box": {"width": 0.03}}})
    assert built.options.per_item["box"].width == 0.03


# ------------------------------------- options `evaluate grasps` fills in from the run
class ModeOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["a", "b"] = "a"  # the plugin's own meaning of "mode"
    contact_source: str = "mine"


def _mode_scorer(options):
    return Scorer(options)


def _run_scorer(options):
    return Scorer(options)


_run_scorer.run_options = ("mode", "contact_source")


class _ModePlugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("own_mode", _mode_scorer, config=ModeOptions)
        register("run_mode", _run_scorer, config=FreeOptions)


def test_evaluate_fills_mode_and_contact_source_only_into_scorers_that_ask(registry, tmp_path):
    from gentlegrasp.evaluation import parse_stage

    registry.register_plugin(_ModePlugin(), name="modes")
    kw = {"option": "--scorer", "mode": "clutter", "contact_source": "depth"}
    own = parse_stage("own_mode", "grasp_scorers", registry, **kw)
    assert own.options == {}  # fields of the same names, not the run's: left alone
    f = tmp_path / "own.yaml"
    f.write_text("type: own_mode\nmode: b\n")
    assert parse_stage(str(f), "grasp_scorers", registry, **kw).options == {"mode": "b"}
    # a factory with run_options gets them (only those its model has: FreeOptions has neither
    # as a field, so nothing), the bundled FGE scorers declare both
    assert parse_stage("run_mode", "grasp_scorers", registry, **kw).options == {}
    import gentlegrasp_fge.plugin

    registry.register_plugin(gentlegrasp_fge.plugin, name="fge")
    for name in ("stiffness_fge", "stiffness_stability"):  # registered names, not presets
        st = parse_stage(name, "grasp_scorers", registry, **kw)
        assert st.options == {"mode": "clutter", "contact_source": "depth"}, name
        seg = {**kw, "contact_source": "segmentation"}
        st = parse_stage(name, "grasp_scorers", registry, **seg)
        assert st.options == {"mode": "single", "contact_source": "segmentation"}, name


class RunOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["single", "clutter"] = "single"
    contact_source: Literal["segmentation", "depth"] = "segmentation"


def _one_name(options):
    return Scorer(options)


_one_name.run_options = "mode"  # a string: one name, as `__slots__ = "x"`


def _bad(value):
    def factory(options):
        return Scorer(options)

    factory.run_options = value
    return factory


_BAD_RUN_OPTIONS = (5, ("mdoe",), "mode,contact_source", [b"mode"], {"mode": True})


class _RunOptionsPlugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("one_name", _one_name, config=RunOptions)
        register("no_config", _bad("mode"))  # no options model: nothing to fill in
        for i, value in enumerate(_BAD_RUN_OPTIONS):
            register(f"bad{i}", _bad(value), config=RunOptions)


def test_run_options_as_a_string_is_one_name_and_anything_else_is_refused(registry):
    """rev6 defect 7: ``run_options = "mode"`` was silently ignored (not a tuple)."""
    from gentlegrasp.evaluation import parse_stage

    registry.register_plugin(_RunOptionsPlugin(), name="ro")
    kw = {"option": "--scorer", "mode": "clutter", "contact_source": "depth"}
    assert parse_stage("one_name", "grasp_scorers", registry, **kw).options == {"mode": "clutter"}
    assert parse_stage("no_config", "grasp_scorers", registry, **kw).options == {}
    for i, value in enumerate(_BAD_RUN_OPTIONS):
        with pytest.raises(StageError) as e:
            parse_stage(f"b=bad{i}", "grasp_scorers", registry, **kw)
        assert e.value.exit_code == 1  # the plugin's bug, as a factory missing score()
        assert str(e.value) == (
            f"--scorer b: scorer 'bad{i}' (plugin ro): its factory's run_options = {value!r} "
            "is not one of 'mode', 'contact_source' or a tuple of them, e.g. run_options = "
            "('mode', 'contact_source') (docs/plugins.md)"
        )


def test_evaluate_warns_once_per_scorer_whose_run_named_options_it_does_not_fill(
    registry, tmp_path, capsys
):
    """rev6 defect 7: a scorer with ``mode`` / ``contact_source`` fields but no opt-in keeps
    its own defaults; `evaluate grasps` says so, once per scorer, and how to opt in."""
    import gentlegrasp_fge.plugin
    from gentlegrasp.evaluation._cli import build_args

    registry.register_plugin(gentlegrasp_fge.plugin, name="fge")
    registry.register_plugin(_ModePlugin(), name="modes")
    registry.register_plugin(_RunOptionsPlugin(), name="ro")
    (tmp_path / "own_b.yaml").write_text("type: own_mode\nmode: b\n")
    (tmp_path / "own_both.yaml").write_text("type: own_mode\nmode: b\ncontact_source: x\n")

    def warnings(*scorers: str, mode: str = "clutter") -> list[str]:
        capsys.readouterr()
        build_args(backend="fake", scorers=scorers, estimators=["constant"], mode=mode,
                   registry=registry)  # fmt: skip
        out, err = capsys.readouterr()
        assert out == ""
        return err.splitlines()

    fix = (
        "its factory does not say run_options, so they keep the plugin's defaults. Set "
        "run_options = ('mode', 'contact_source') on the factory to have them filled in, or "
        "run_options = () if they are the plugin's own (docs/plugins.md)"
    )
    assert warnings("own_mode", "x=own_mode", "fge", "run_mode", "one_name") == [
        "warning: scorer 'own_mode' (plugin modes) has the option(s) mode, contact_source, "
        f"which this run does not fill in (mode 'clutter', contact_source 'depth'): {fix}"
    ]  # one line for the two own_mode stages; fge, run_mode and one_name say run_options
    assert warnings(str(tmp_path / "own_b.yaml"), mode="single") == [
        "warning: --scorer own_b: scorer 'own_mode' (plugin modes) has the option(s) "
        f"contact_source, which this run does not fill in (contact_source 'segmentation'): {fix}"
    ]  # mode set by the user: not named
    assert warnings(str(tmp_path / "own_both.yaml")) == []  # both set by the user
    _mode_scorer.run_options = ()  # the plugin's own mode: opted out, silent
    try:
        assert warnings("own_mode") == []
    finally:
        del _mode_scorer.run_options


# ------------------------------------------------ scorer preset names are reserved
class _PresetNamePlugin:
    @hookimpl
    def register_grasp_scorers(self, register):
        register("rerank", Scorer, config=FreeOptions, description="my rerank")
        register("mine_ok", Scorer, config=FreeOptions)


@pytest.fixture
def presets(registry):
    import gentlegrasp_fge.plugin

    registry.register_plugin(gentlegrasp_fge.plugin, name="fge")
    rec = registry.register_plugin(_PresetNamePlugin(), name="pre")
    return registry, rec


def test_a_scorer_named_like_a_preset_is_refused_as_a_conflict(presets):
    reg, rec = presets
    assert rec.status == "conflict" and rec.failed and rec.error is None
    assert rec.conflicts == [
        "grasp_scorers 'rerank' is reserved: the scorer preset 'rerank' (stiffness_fge with "
        "preset options) in `evaluate grasps`, `demo`, `validate` and `run`; rename the scorer"
    ]
    assert rec.registered["grasp_scorers"] == ["rerank", "mine_ok"]  # listed as registered
    assert "rerank" not in reg.names("grasp_scorers") and "mine_ok" in reg.names("grasp_scorers")
    with pytest.raises(ConfigError) as e:
        reg.get("grasp_scorers", "rerank", where="--scorer")
    assert "the registration by plugin pre is refused" in str(e.value)
    assert "GENTLEGRASP_DISABLE_PLUGINS=pre" in str(e.value)
    reg.unregister_plugin("pre")  # nothing of it is left behind
    with pytest.raises(ConfigError, match="unknown grasp scorer 'rerank'"):
        reg.get("grasp_scorers", "rerank", where="--scorer")


def test_every_command_takes_a_preset_name_for_the_preset(presets, tmp_path):
    from gentlegrasp.demo import load_demo_config
    from gentlegrasp.evaluation import SCORER_PRESETS, parse_stage

    reg, _ = presets
    want = {k: v for k, v in SCORER_PRESETS["rerank"].items() if k != "type"}
    # validate / run
    cfg = validate_config(
        {"backend": {"type": "fake"}, "sensor": {"type": "fake_cam"},
         "estimator": {"type": "ground_truth"}, "scorer": {"type": "rerank", "rerank_pool": 4}},
        registry=reg,
    )  # fmt: skip
    assert cfg.scorer.type == "stiffness_fge"
    assert cfg.scorer.options == {**want, "rerank_pool": 4}
    # evaluate grasps
    st = parse_stage("rerank", "grasp_scorers", reg, option="--scorer", contact_source="depth")
    assert st.type == "stiffness_fge" and st.options.items() >= want.items()
    # demo (its scorer and a comparison)
    f = tmp_path / "demo.yaml"
    f.write_text(
        "backend: {type: fake}\nsensor: {type: fake_cam}\nestimator: {type: ground_truth}\n"
        "scorer: {type: rerank}\ncompare: {other: {type: rerank}}\n"
    )
    demo = load_demo_config(f, {}, reg)
    assert demo.scorer.type == demo.compare["other"].type == "stiffness_fge"


def test_plugins_command_reports_a_preset_name_as_a_conflict(tmp_path):
    from test_core_thirdparty import _cli, _make_dist

    site = tmp_path / "site"
    site.mkdir()
    src = """
        from gentlegrasp import hookimpl

        class S:
            def score(self, frame, stiffness, gripper):
                return []

        @hookimpl
        def register_grasp_scorers(register):
            register("stability", S)
    """
    _make_dist(site, "gg-preset", "gg_preset_plugin", src, ep_name="preset")
    r = _cli(site, "plugins")
    assert r.returncode == 1, r.stderr
    assert "preset  [conflict]  gg-preset 1.2.3" in r.stdout
    assert "conflict: grasp_scorers 'stability' is reserved: the scorer preset" in r.stdout
    assert "failed or conflict: preset (gg-preset 1.2.3); skip one with " in r.stderr
    assert "GENTLEGRASP_DISABLE_PLUGINS=NAME" in r.stderr


# ------------------------------------------- sub-commands a plugin adds to an existing group
def _root():
    import click

    @click.group()
    def root():
        pass

    @root.group("evaluate")
    def evaluate():
        pass

    @evaluate.command("grasps")
    def grasps():
        pass

    return root


def test_subcommands_added_to_a_group_are_listed_and_cannot_replace(registry):
    import click

    class Adds:
        @hookimpl
        def register_commands(self, cli):
            cli.commands["evaluate"].add_command(click.Command("mine"))
            cli.add_command(click.Command("hello"))

    class Replaces:
        @hookimpl
        def register_commands(self, cli):
            cli.commands["evaluate"].add_command(click.Command("grasps"))  # the core's
            cli.commands["evaluate"].add_command(click.Command("theirs"))

    class Fails:
        @hookimpl
        def register_commands(self, cli):
            cli.commands["evaluate"].add_command(click.Command("half"))
            raise RuntimeError("boom")

    root = _root()
    core_grasps = root.commands["evaluate"].commands["grasps"]
    adds = registry.register_plugin(Adds(), name="adds")
    repl = registry.register_plugin(Replaces(), name="repl")
    fails = registry.register_plugin(Fails(), name="fails")
    registry.add_commands(root)
    assert adds.commands == ["evaluate mine", "hello"] and adds.error is None
    assert (
        repl.error == "register_commands tried to replace the command 'evaluate grasps' of the core"
    )
    assert repl.commands == ["evaluate theirs"]  # what it added beside stays
    assert fails.error.startswith("register_commands failed: RuntimeError: boom")
    assert root.commands["evaluate"].commands["grasps"] is core_grasps
    assert sorted(root.commands["evaluate"].commands) == ["grasps", "mine", "theirs"]
    from gentlegrasp.cli import _plugin_lines

    assert "    command evaluate mine" in _plugin_lines(adds)


def test_the_slow_import_warning_says_the_real_times(tmp_path):
    from test_core_thirdparty import HANGS, _cli, _make_dist

    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "gg-hangs", "gg_hangs_plugin", HANGS, ep_name="hangs")
    r = _cli(s, "--help", env={"GENTLEGRASP_PLUGIN_TIMEOUT": "1.5"}, timeout=60)
    assert r.returncode == 0
    assert "still importing plugin hangs (gg-hangs 1.2.3) after 0.75 s;" in r.stderr
    assert "(gives up after 1.5 s)" in r.stderr


def test_evaluate_refuses_a_stage_class_that_cannot_satisfy_its_protocol(reg, tmp_path):
    from gentlegrasp.evaluation import parse_stage

    class P:
        @hookimpl
        def register_grasp_scorers(self, register):
            register("not_a_scorer", NoIntrinsics)

    reg.register_plugin(P(), name="p")
    tail = "its factory is the class NoIntrinsics, which does not satisfy GraspScorer (missing:"
    (tmp_path / "mine.yaml").write_text("type: not_a_scorer\n")
    # named as `evaluate grasps` names a failing stage (rev6 defect 8): the kind, and the
    # --scorer label first only when it differs from the type
    for value, who in (
        ("not_a_scorer", "scorer 'not_a_scorer' (plugin p)"),
        ("n=not_a_scorer", "--scorer n: scorer 'not_a_scorer' (plugin p)"),
        (str(tmp_path / "mine.yaml"), "--scorer mine: scorer 'not_a_scorer' (plugin p)"),
    ):
        with pytest.raises(StageError) as e:
            parse_stage(value, "grasp_scorers", reg, option="--scorer")
        assert e.value.exit_code == 1
        assert str(e.value).startswith(f"{who}: {tail} score;"), str(e.value)
    with pytest.raises(StageError, match=r"\(plugin sens\).*Sensor \(missing: intrinsics;"):
        parse_stage("no_intrinsics", "sensors", reg, option="--sensor")
