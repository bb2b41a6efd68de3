"""Scorer presets and the parsing of --scorer / --estimator values; the demo builds its scorers
from the same presets."""

from __future__ import annotations

import pytest

from gentlegrasp.demo import load_demo_config
from gentlegrasp.errors import ConfigError
from gentlegrasp.evaluation import parse_stage, scorer_preset
from gentlegrasp.plugins import get_registry


def test_presets_resolve_to_the_paper_scorers():
    reg = get_registry()
    fge = parse_stage("fge", "grasp_scorers", reg, option="--scorer", contact_source="segmentation")
    assert (fge.type, fge.options) == ("fge", {"contact_source": "segmentation", "mode": "single"})
    eq8 = parse_stage("eq8", "grasp_scorers", reg, option="--scorer", contact_source="segmentation")
    assert eq8.type == "stiffness_fge" and eq8.options["single_score"] == "g_st"
    rr = parse_stage(
        "ours=rerank",
        "grasp_scorers",
        reg,
        option="--scorer",
        mode="clutter",
        contact_source="depth",
    )
    assert rr.label == "ours" and rr.type == "stiffness_fge"
    assert rr.options["mode"] == "clutter" and rr.options["clutter_score"] == "mean_stiffness"
    assert (rr.options["rerank"], rr.options["rerank_pool"]) == ("mean_stiffness", 10)


def test_only_depth_contacts_in_clutter_get_the_clutter_mode():
    """docs/evaluation.md: "depth contacts in clutter use the scorer's clutter mode (height
    search), everything else its single mode". The four (mode, contact source) pairs of the
    rerank preset, written out by hand: only (clutter, depth) gets mode clutter and the clutter
    additions (targets, the 20 mm margin, top_k 20); clutter with segmentation contacts stays in
    the single mode of §4.2 with nothing added."""
    rerank = {
        "single_score": "graspability",
        "rerank": "mean_stiffness",
        "rerank_pool": 10,
        "clutter_score": "mean_stiffness",
    }
    clutter_extra = {"targets": "segmentation", "clutter_margin": 0.02, "top_k": 20}
    expected = {
        ("clutter", "depth"): {
            **rerank, **clutter_extra, "contact_source": "depth", "mode": "clutter",
        },
        ("clutter", "segmentation"): {**rerank, "contact_source": "segmentation", "mode": "single"},
        ("single", "depth"): {**rerank, "contact_source": "depth", "mode": "single"},
        ("single", "segmentation"): {**rerank, "contact_source": "segmentation", "mode": "single"},
    }  # fmt: skip
    for (mode, source), want in expected.items():  # the preset itself, before any validation
        got = scorer_preset("rerank", mode=mode, contact_source=source)
        assert (mode, source, got) == (mode, source, {"type": "stiffness_fge", **want})
    reg = get_registry()
    for (mode, source), want in expected.items():  # and as `evaluate grasps` parses --scorer
        st = parse_stage(
            "rerank", "grasp_scorers", reg, option="--scorer", mode=mode, contact_source=source
        )
        assert (mode, source, st.type, st.options) == (mode, source, "stiffness_fge", want)
    # the baseline preset has no options of its own: in clutter with segmentation contacts it
    # is exactly the single-mode FGE of §4.2
    fge = parse_stage(
        "fge",
        "grasp_scorers",
        reg,
        option="--scorer",
        mode="clutter",
        contact_source="segmentation",
    )
    assert (fge.type, fge.options) == ("fge", {"contact_source": "segmentation", "mode": "single"})


def test_yaml_stage_starts_from_a_preset_and_third_party_names_work(tmp_path, registry):
    f = tmp_path / "mine.yaml"
    f.write_text("{type: eq8, orientations: 8, contact_source: depth}\n")
    st = parse_stage(str(f), "grasp_scorers", get_registry(), option="--scorer",
                     contact_source="segmentation")  # fmt: skip
    assert st.label == "mine" and st.type == "stiffness_fge"
    assert st.options["orientations"] == 8 and st.options["contact_source"] == "depth"
    assert st.options["single_score"] == "g_st"
    # a third-party scorer without options (the test plugin's 'highest')
    hp = parse_stage("highest", "grasp_scorers", registry, option="--scorer",
                     contact_source="segmentation")  # fmt: skip
    assert (hp.type, hp.options) == ("highest", {})
    est = parse_stage("blind=constant", "stiffness_estimators", registry, option="--estimator")
    assert (est.label, est.type) == ("blind", "constant")
    with pytest.raises(ConfigError, match="did you mean 'ground_truth'"):
        parse_stage("ground_truht", "stiffness_estimators", registry, option="--estimator")


def test_demo_defaults_are_the_presets():
    cfg = load_demo_config(None, {}, get_registry())
    ours = cfg.scorer
    assert ours.type == "stiffness_fge"
    assert {
        k: ours.options[k] for k in ("contact_source", "single_score", "rerank", "rerank_pool")
    } == {
        "contact_source": "segmentation",
        "single_score": "graspability",
        "rerank": "mean_stiffness",
        "rerank_pool": 10,
    }
    paper = cfg.compare["paper"]
    assert paper.type == "stiffness_fge" and paper.options["single_score"] == "g_st"
    assert cfg.compare["fge"].options["contact_source"] == "segmentation"


def test_the_public_names_the_docs_give_import_from_gentlegrasp_evaluation():
    """Review 22 D6: docs/evaluation.md, docs/results.md and make_results.py name
    ``gentlegrasp.evaluation.CLUTTER_PRESET_OPTIONS``, which was missing from the lazy table
    (AttributeError). Every ``gentlegrasp.evaluation.NAME`` the docs write, and every name of
    ``__all__``, imports; the two preset tables are gentlegrasp.presets' own objects."""
    import re
    from pathlib import Path

    import gentlegrasp.evaluation as ev
    from gentlegrasp import presets

    root = Path(__file__).resolve().parents[1]
    texts = [p.read_text() for p in (root / "docs").glob("*.md")]
    texts.append((root / "benchmarks" / "make_results.py").read_text())
    named = {m for t in texts for m in re.findall(r"gentlegrasp\.evaluation\.([A-Za-z_]\w*)", t)}
    named -= {"_cli", "_episode", "_runner", "_stages", "_summary"}  # module paths, not names
    assert "CLUTTER_PRESET_OPTIONS" in named
    for name in sorted(named | set(ev.__all__)):
        assert getattr(ev, name) is not None, name
    assert ev.CLUTTER_PRESET_OPTIONS is presets.CLUTTER_PRESET_OPTIONS
    assert ev.SCORER_PRESETS is presets.SCORER_PRESETS


def test_the_docs_preset_table_lists_every_preset():
    """Review 22 D7: docs/evaluation.md's preset table left out ``stability``. Each preset has
    a row ``| `NAME` | `TYPE`...`` and the form table names it."""
    from pathlib import Path

    from gentlegrasp.presets import SCORER_PRESETS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "evaluation.md").read_text()
    form = next(line for line in doc.splitlines() if line.startswith("| preset | `"))
    for name, stage in SCORER_PRESETS.items():
        assert f"\n| `{name}` | `{stage['type']}`" in doc, name
        assert f"`{name}`" in form, name


_DEMO_BASE = """backend: {type: pybullet}
sensor: {type: sr305, width: 96, height: 96}
estimator: {type: ground_truth}
scorer: {type: rerank}
scene: {mode: table, split: unknown, seed: 0}
"""


def _demo_error(tmp_path, compare: str) -> str:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(_DEMO_BASE + compare + "\n")
    with pytest.raises(ConfigError) as e:
        load_demo_config(cfg, {}, get_registry())
    return str(e.value).removeprefix(f"{tmp_path}/")


def test_a_demo_compare_entry_may_be_a_bare_scorer_name_as_on_the_command_line(tmp_path):
    """Review 34 D2: ``compare: {fge: fge}`` was refused with "(allowed: ?)". A bare name is
    the stage ``{type: NAME}``, a preset's name the preset, as ``--scorer NAME`` takes it."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(_DEMO_BASE + "compare: {a: fge, b: eq8, c: stiffness_fge}\n")
    bare = load_demo_config(cfg, {}, get_registry()).compare
    cfg.write_text(
        _DEMO_BASE + "compare: {a: {type: fge}, b: {type: eq8}, c: {type: stiffness_fge}}\n"
    )
    assert bare == load_demo_config(cfg, {}, get_registry()).compare
    assert bare["b"].type == "stiffness_fge" and bare["b"].options["single_score"] == "g_st"


def test_a_bad_demo_compare_entry_says_what_an_entry_is(tmp_path):
    """Review 34 D2: no "(allowed: ?)" placeholder, and ``compare: [1]`` was "a mapping of
    options (allowed: type)": compare holds labels, each a scorer stage or a scorer's name."""
    stage = "a scorer stage {type: NAME, ...options} or a NAME alone (NAME: a registered"
    presets = "or a preset: fge, eq8, rerank, stability)"
    for compare, head, got in (
        ("compare: {f: null}", "c.yaml: compare.f: ", "got NoneType None"),
        ("compare: {a: [1]}", "c.yaml: compare.a: ", "got list [1]"),
        (
            "compare: [1]",
            "c.yaml: compare: expected a mapping of labels to scorers",
            "got list [1]",
        ),
    ):
        err = _demo_error(tmp_path, compare)
        assert err.startswith(head), err
        assert stage in err and presets in err and err.endswith(got), err
        assert "?" not in err and "allowed: type" not in err, err
    from gentlegrasp.demo import DemoConfig
    from gentlegrasp.validation import validate_model

    base = {"backend": {"type": "pybullet"}, "sensor": {"type": "sr305"}, "scorer": {"type": "fge"}}
    for compare, want in (  # the option models' own messages, where no demo check comes first
        ({"f": 3}, "c.yaml: compare.f: expected a mapping of options (allowed: type), got int 3"),
        ([1], "c.yaml: compare: expected a mapping, got list [1]"),
    ):
        with pytest.raises(ConfigError) as e:
            validate_model(DemoConfig, {**base, "compare": compare}, where="c.yaml: ")
        assert str(e.value) == want
    err = _demo_error(tmp_path, "compare: {f: eq88}")
    assert err.startswith("c.yaml: compare.f: unknown grasp scorer 'eq88'; did you mean 'eq8'?")


def test_a_misspelt_preset_gets_a_did_you_mean_and_the_presets_everywhere(tmp_path):
    """Review 34 D3: ``scorer: {type: rerankk}`` in a config, ``compare.f.type`` in a demo
    config and ``--scorer rerankk`` had no did-you-mean, and the configs' list left out the
    presets they take."""
    from gentlegrasp.config import validate_config

    tail = (
        "Registered: fge, stiffness_fge, stiffness_stability. Presets: fge, eq8, rerank, stability."
    )
    data = {"backend": {"type": "pybullet"}, "sensor": {"type": "sr305"}}
    data["scorer"] = {"type": "rerankk"}
    with pytest.raises(ConfigError) as e:
        validate_config(data, source="s.yaml", registry=get_registry())
    assert (
        str(e.value)
        == f"s.yaml: scorer.type: unknown grasp scorer 'rerankk'; did you mean 'rerank'? {tail}"
    )
    err = _demo_error(tmp_path, "compare: {f: {type: stabilty}}")
    assert (
        err
        == f"c.yaml: compare.f.type: unknown grasp scorer 'stabilty'; did you mean 'stability'? {tail}"
    )
    with pytest.raises(ConfigError) as e:
        parse_stage("rerankk", "grasp_scorers", get_registry(), option="--scorer")
    assert str(e.value).startswith(
        f"--scorer: unknown grasp scorer 'rerankk'; did you mean 'rerank'? {tail} Or"
    )
    with pytest.raises(ConfigError) as e:  # other families have no presets
        parse_stage("ground_truht", "stiffness_estimators", get_registry(), option="--estimator")
    assert "Presets" not in str(e.value)


def test_a_bare_registered_scorer_in_demo_compare_gets_the_demo_run_values(tmp_path):
    """Review 39 D2: ``named: stiffness_stability`` got ``{}`` (the plugin's default depth
    contacts) where ``preset: stability``, the same scorer, got segmentation contacts, and
    ``evaluate grasps --scorer stiffness_stability`` gets them too. Now a bare registered name
    and ``{type: NAME}`` get the demo's run values (single, segmentation) where the stage does
    not set them, as `--scorer NAME` does; options the stage gives win."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        _DEMO_BASE + "compare: {preset: stability, named: stiffness_stability, "
        "long: {type: stiffness_stability}, depth: {type: stiffness_stability, "
        "contact_source: depth}}\n"
    )
    got = load_demo_config(cfg, {}, get_registry()).compare
    want = {"mode": "single", "contact_source": "segmentation"}  # the demo's §4.2 run
    assert (got["preset"].type, got["preset"].options) == ("stiffness_stability", want)
    for label in ("named", "long"):
        assert (got[label].type, got[label].options) == ("stiffness_stability", want), label
    assert got["depth"].options == {"mode": "single", "contact_source": "depth"}
    cli = parse_stage(
        "stiffness_stability",
        "grasp_scorers",
        get_registry(),
        option="--scorer",
        contact_source="segmentation",
    )
    assert cli.options == got["named"].options


def test_the_demo_scorer_gets_the_run_values_its_compare_twin_gets(tmp_path):
    """Review 40 D1: ``scorer: {type: stiffness_fge}`` kept the plugin's default depth contacts
    while ``compare: {same: stiffness_fge}`` got the demo's segmentation ones: the table
    compared two different scorers under one name (4.39 % against 3.93 % deformation). Both
    are filled alike now; an option the stage gives wins."""
    cfg = tmp_path / "c.yaml"
    base = _DEMO_BASE.replace("scorer: {type: rerank}", "scorer: {type: stiffness_fge}")
    cfg.write_text(base + "compare: {same: stiffness_fge}\n")
    got = load_demo_config(cfg, {}, get_registry())
    want = {"mode": "single", "contact_source": "segmentation"}
    assert (got.scorer.type, got.scorer.options) == ("stiffness_fge", want)
    assert got.compare["same"].options == got.scorer.options
    own = "{type: stiffness_fge, contact_source: depth}"
    cfg.write_text(base.replace("{type: stiffness_fge}", own))
    assert load_demo_config(cfg, {}, get_registry()).scorer.options == {
        "mode": "single",
        "contact_source": "depth",
    }


@pytest.mark.parametrize(
    ("section", "want"),
    [
        ("compare: {f: {type: [fge]}}", "c.yaml: compare.f.type: Input should be a valid string"),
        ("compare: {f: {type: {a: 1}}}", "c.yaml: compare.f.type: Input should be a valid string"),
    ],
)
def test_a_demo_compare_type_that_is_not_a_string_is_one_line(tmp_path, section, want):
    """Review 39 D7: an unhashable ``type`` (a list, a mapping) ended in ``TypeError:
    unhashable type`` with a traceback from the preset lookup."""
    assert _demo_error(tmp_path, section).startswith(want)


def test_a_demo_scorer_type_that_is_not_a_string_is_one_line(tmp_path):
    """Review 39 D7, for ``scorer:``: ``{type: {a: 1}}`` was a ``TypeError`` traceback."""
    cfg = tmp_path / "c.yaml"
    cfg.write_text(_DEMO_BASE.replace("scorer: {type: rerank}", "scorer: {type: {a: 1}}"))
    with pytest.raises(ConfigError) as e:
        load_demo_config(cfg, {}, get_registry())
    assert str(e.value) == f"{cfg}: scorer.type: Input should be a valid string (got {{'a': 1}})"


@pytest.mark.parametrize("section", ["compare: {f: {1: 2, type: fge}}", None])
def test_a_key_that_is_not_a_name_in_a_stage_says_the_options_are_allowed(tmp_path, section):
    """Review 39 D6: ``compare.f: key 1 is not a name; ... (allowed here: type)``, as if a
    stage took no options; the scorer's options are allowed there too."""
    if section is None:
        cfg = tmp_path / "c.yaml"
        cfg.write_text(_DEMO_BASE.replace("scorer: {type: rerank}", "scorer: {type: fge, 1: 2}"))
        with pytest.raises(ConfigError) as e:
            load_demo_config(cfg, {}, get_registry())
        err, where = str(e.value).removeprefix(f"{tmp_path}/"), "scorer"
    else:
        err, where = _demo_error(tmp_path, section), "compare.f"
    assert err == (
        f"c.yaml: {where}: key 1 is not a name; keys must be strings "
        "(allowed here: type and the scorer's options)"
    )
