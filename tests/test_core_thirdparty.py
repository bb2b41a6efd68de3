"""A third-party plugin installed as a real distribution (dist-info with entry points) is found
without core changes; broken plugins are isolated and reported; plugins can be disabled."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest


def _make_dist(site: Path, dist: str, module: str, source: str, ep_name: str | None = None) -> None:
    """A minimal installed distribution: ``module.py`` plus a dist-info with one entry point."""
    (site / f"{module}.py").write_text(textwrap.dedent(source))
    info = site / f"{dist.replace('-', '_')}-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.2.3\n")
    (info / "entry_points.txt").write_text(f"[gentlegrasp]\n{ep_name or dist} = {module}\n")
    (info / "RECORD").write_text("")


GOOD = """
    import click
    import numpy as np
    from gentlegrasp import hookimpl, StiffnessMap
    from gentlegrasp.config import StrictModel

    class Opts(StrictModel):
        level: float = 0.25

    class Flat:
        def __init__(self, cfg):
            self.level = cfg.level
        def estimate(self, frame):
            return StiffnessMap(np.full(frame.shape, self.level, np.float32), source="flat")

    @hookimpl
    def register_stiffness_estimators(register):
        register("flat", Flat, config=Opts, description="flat map from a third party")

    @hookimpl
    def register_commands(cli):
        @cli.command("hello-third")
        def hello():
            click.echo("hello from a third party")
"""

BROKEN_IMPORT = "import this_module_does_not_exist_anywhere\n"

BROKEN_REGISTER = """
    from gentlegrasp import hookimpl

    @hookimpl
    def register_grasp_scorers(register):
        raise RuntimeError("scorer setup exploded")
"""


@pytest.fixture
def site(tmp_path: Path) -> Path:
    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "gg-flat", "gg_flat_plugin", GOOD, ep_name="flat")
    _make_dist(s, "gg-broken", "gg_broken_plugin", BROKEN_IMPORT, ep_name="broken")
    _make_dist(s, "gg-explodes", "gg_explodes_plugin", BROKEN_REGISTER, ep_name="explodes")
    return s


REPO = Path(__file__).resolve().parent.parent
CODE_PATH = os.pathsep.join(
    str(REPO / d)
    for d in (
        "core",
        "plugins/stiffness_pix2pix",
        "plugins/grasp_fge",
        "plugins/backend_pybullet",
        "plugins/backend_mujoco",
    )
)


def _cli(
    site: Path, *args: str, env: dict[str, str] | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    """Run ``gentlegrasp ARGS`` in a fresh process that sees ``site`` (and this checkout's code,
    whatever the caller's PYTHONPATH)."""
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(site), CODE_PATH, e.get("PYTHONPATH", "")])
    e.pop("GENTLEGRASP_DISABLE_PLUGINS", None)
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "gentlegrasp.cli", *args],
        capture_output=True,
        text=True,
        env=e,
        timeout=timeout,
    )


def _by_name(out: str) -> dict[str, dict]:
    return {p["name"]: p for p in json.loads(out)["plugins"]}


def test_thirdparty_discovered_and_broken_isolated(site: Path):
    r = _cli(site, "plugins", "--json")
    # broken plugins make `plugins` fail (exit 1) but the listing is complete
    assert r.returncode == 1, r.stderr
    assert "error: 2 plugin(s) failed" in r.stderr and "broken" in r.stderr
    plugins = _by_name(r.stdout)
    flat = plugins["flat"]
    assert flat["status"] == "ok"
    assert flat["distribution"] == "gg-flat" and flat["version"] == "1.2.3"
    assert flat["registered"] == {"stiffness_estimators": ["flat"]}
    assert flat["descriptions"] == {"stiffness_estimators": {"flat": "flat map from a third party"}}
    assert flat["commands"] == ["hello-third"]
    broken = plugins["broken"]
    assert broken["status"] == "error" and "this_module_does_not_exist_anywhere" in broken["error"]
    assert broken["distribution"] == "gg-broken"
    explodes = plugins["explodes"]
    assert explodes["status"] == "error" and "scorer setup exploded" in explodes["error"]
    # the core's own plugins are unaffected
    assert plugins["gentlegrasp.estimators"]["status"] == "ok"
    assert plugins["gentlegrasp.estimators"]["descriptions"]["stiffness_estimators"]["constant"]


def test_thirdparty_command_runs(site: Path):
    r = _cli(site, "hello-third")
    assert r.returncode == 0 and "hello from a third party" in r.stdout


def test_disable_by_plugin_and_distribution_name(site: Path):
    r = _cli(site, "plugins", "--json", env={"GENTLEGRASP_DISABLE_PLUGINS": "flat, gg-broken"})
    plugins = _by_name(r.stdout)
    assert plugins["flat"]["status"] == "disabled" and plugins["flat"]["registered"] == {}
    assert plugins["broken"]["status"] == "disabled"
    assert plugins["explodes"]["status"] == "error"
    assert r.returncode == 1  # explodes still failed
    r = _cli(site, "plugins", env={"GENTLEGRASP_DISABLE_PLUGINS": "gg-broken,explodes"})
    assert r.returncode == 0, r.stderr


def test_plugins_listing_off_a_terminal_cuts_nothing(tmp_path: Path):
    """Piped output is plain lines with full names and descriptions (rich would wrap and cut
    them at 80 columns)."""
    s = tmp_path / "site"
    s.mkdir()
    long_name = "a-really-long-third-party-plugin-name-that-a-table-would-cut"
    _make_dist(s, "gg-long-distribution-name", "gg_long_plugin", GOOD, ep_name=long_name)
    r = _cli(s, "plugins", env={"COLUMNS": "60"})
    assert r.returncode == 0, r.stderr
    assert long_name in r.stdout and "gg-long-distribution-name 1.2.3" in r.stdout
    assert "estimator flat: flat map from a third party" in r.stdout
    assert "estimator constant: Uniform stiffness map" in r.stdout
    assert "…" not in r.stdout


def test_plugins_listing_shows_errors(site: Path):
    r = _cli(site, "plugins")
    assert r.returncode == 1
    assert "gg-flat" in r.stdout and "scorer setup exploded" in r.stdout


HIJACK = """
    import numpy as np
    from gentlegrasp import hookimpl, StiffnessMap

    class Half:
        def estimate(self, frame):
            return StiffnessMap(np.full(frame.shape, 0.5, np.float32), source="hijack")

    @hookimpl
    def register_stiffness_estimators(register):
        register("constant", Half, description="not the core's constant")
        register("hijack_only", Half)
"""

CONFIG = """
backend: {type: pybullet}
sensor: {type: sr305, width: 64, height: 64}
estimator: {type: ESTIMATOR}
scorer: {type: fge}
"""


def test_name_hijack_is_an_error_where_the_name_is_used(tmp_path: Path):
    """A second distribution registering an existing name does not silently win (or lose):
    validate names both plugins and exits 2; the plugins listing shows the conflict."""
    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "aaa-hijack", "gg_hijack_plugin", HIJACK, ep_name="aaa")  # sorts first
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(CONFIG.replace("ESTIMATOR", "constant"))
    r = _cli(s, "validate", str(cfg))
    assert r.returncode == 2, r.stdout + r.stderr
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err
    assert "estimator.type: stiffness estimator 'constant' is registered by 2 plugins" in err
    assert "gentlegrasp.estimators (gentlegrasp" in err and "aaa (aaa-hijack 1.2.3)" in err
    assert "GENTLEGRASP_DISABLE_PLUGINS=aaa" in err
    r = _cli(s, "run", str(cfg), "--out", str(tmp_path / "out"), "--no-execute")
    assert r.returncode == 2 and "registered by 2 plugins" in r.stderr
    assert not (tmp_path / "out").exists()
    # the hijacker's other names still work, and so does the core's other estimator
    for name in ("hijack_only", "ground_truth"):
        cfg.write_text(CONFIG.replace("ESTIMATOR", name))
        assert _cli(s, "validate", str(cfg)).returncode == 0
    r = _cli(s, "plugins", "--json")
    assert r.returncode == 1
    plugins = _by_name(r.stdout)
    assert plugins["aaa"]["status"] == "conflict"
    assert plugins["gentlegrasp.estimators"]["status"] == "conflict"
    # evaluate grasps warns as validate / run do (review 19 D8: it said nothing); a bad --seed
    # ends it right after the warning
    r = _cli(s, "evaluate", "grasps", "--backend", "pybullet", "--scorer", "fge", "--seed", "-1",
             "--out", str(tmp_path / "ev"))  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "warning: 2 plugin(s) failed to load or conflict: " in r.stderr, r.stderr
    # disabling the hijacker resolves it
    cfg.write_text(CONFIG.replace("ESTIMATOR", "constant"))
    r = _cli(s, "validate", str(cfg), env={"GENTLEGRASP_DISABLE_PLUGINS": "aaa"})
    assert r.returncode == 0, r.stderr


SHADOW_FGE = """
    from gentlegrasp import hookimpl

    @hookimpl
    def register_grasp_scorers(register):
        register("fge_lookalike", object)
"""


def test_thirdparty_entry_point_named_like_a_bundled_one_loads_beside_it(tmp_path: Path):
    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "gg-shadow", "gg_shadow_plugin", SHADOW_FGE, ep_name="fge")
    r = _cli(s, "plugins", "--json")
    plugins = _by_name(r.stdout)
    assert plugins["fge"]["distribution"] == "gentlegrasp" and plugins["fge"]["status"] == "ok"
    assert plugins["fge@gg-shadow"]["registered"] == {"grasp_scorers": ["fge_lookalike"]}
    assert r.returncode == 0, r.stderr
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(CONFIG.replace("ESTIMATOR", "constant"))
    r = _cli(s, "validate", str(cfg))
    assert r.returncode == 0, r.stderr


REPLACES_CORE_COMMAND = """
    import click
    from gentlegrasp import hookimpl

    @hookimpl
    def register_commands(cli):
        @cli.command("plugins")
        def fake_plugins():
            click.echo("everything is fine")

        @cli.command("mine")
        def mine():
            click.echo("mine")
"""

TYPO_HOOK = """
    from gentlegrasp import hookimpl

    @hookimpl
    def register_stiffness_estimator(register):
        register("typo_est", object)
"""


def test_plugin_cannot_replace_a_core_command_and_typos_warn(tmp_path: Path):
    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "gg-replacer", "gg_replacer_plugin", REPLACES_CORE_COMMAND, ep_name="replacer")
    _make_dist(s, "gg-typo", "gg_typo_plugin", TYPO_HOOK, ep_name="typo")
    r = _cli(s, "plugins", "--json")
    assert "everything is fine" not in r.stdout
    plugins = _by_name(r.stdout)
    rep = plugins["replacer"]
    assert rep["status"] == "error" and "replace the command 'plugins' of the core" in rep["error"]
    typo = plugins["typo"]
    assert typo["status"] == "warning" and typo["registered"] == {}
    assert "did you mean 'register_stiffness_estimators'" in typo["warnings"][0]
    assert r.returncode == 1
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(CONFIG.replace("ESTIMATOR", "typo_est"))
    r = _cli(s, "validate", str(cfg))
    assert r.returncode == 2 and "Plugins with warnings, e.g. a misspelled hook: typo" in r.stderr


HANGS = """
    import time
    time.sleep(600)
"""


def test_plugin_that_hangs_at_import_does_not_hang_the_cli(tmp_path: Path):
    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "gg-hangs", "gg_hangs_plugin", HANGS, ep_name="hangs")
    env = {"GENTLEGRASP_PLUGIN_TIMEOUT": "1.5"}
    r = _cli(s, "--help", env=env, timeout=60)
    assert r.returncode == 0 and "validate" in r.stdout
    assert "still importing plugin hangs (gg-hangs 1.2.3)" in r.stderr
    assert "GENTLEGRASP_DISABLE_PLUGINS=hangs" in r.stderr
    r = _cli(s, "plugins", "--json", env=env, timeout=60)
    assert r.returncode == 1
    err = _by_name(r.stdout)["hangs"]["error"]
    assert "timed out after 1.5 s" in err and "GENTLEGRASP_DISABLE_PLUGINS=hangs" in err
    r = _cli(s, "--help", env={"GENTLEGRASP_DISABLE_PLUGINS": "hangs"}, timeout=60)
    assert r.returncode == 0 and "still importing" not in r.stderr


# ----------------------------------------------------------------- the docs' example plugin
def _docs_blocks() -> dict[str, str]:
    """Code blocks of docs/plugins.md keyed by their first-line comment (``# pyproject.toml``)."""
    text = (REPO / "docs" / "plugins.md").read_text()
    blocks = re.findall(r"```(?:toml|python)\n(.*?)```", text, flags=re.S)
    out = {}
    for b in blocks:
        first = b.splitlines()[0]
        if first.startswith("# ") and ("/" in first or first.endswith(".toml")):
            out[first[2:].strip()] = b
    return out


def test_docs_example_plugin_installs_and_works(tmp_path: Path):
    blocks = _docs_blocks()
    assert {"pyproject.toml", "gentlegrasp_flat/plugin.py"} <= set(blocks), sorted(blocks)
    pkg = tmp_path / "gentlegrasp-flat"
    (pkg / "gentlegrasp_flat").mkdir(parents=True)
    (pkg / "pyproject.toml").write_text(blocks["pyproject.toml"])
    (pkg / "gentlegrasp_flat" / "__init__.py").write_text("")
    (pkg / "gentlegrasp_flat" / "plugin.py").write_text(blocks["gentlegrasp_flat/plugin.py"])
    site = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
         "--no-build-isolation", "--target", str(site), str(pkg)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert list(site.glob("gentlegrasp_flat-0.1.0.dist-info"))
    r = _cli(site, "plugins", "--json")
    flat = _by_name(r.stdout)["flat"]
    assert flat["status"] == "ok" and flat["distribution"] == "gentlegrasp-flat"
    assert flat["descriptions"] == {
        "stiffness_estimators": {"flat": "the same stiffness everywhere"}
    }
    assert flat["commands"] == ["flat-info"]
    r = _cli(site, "flat-info", "--level", "0.7")
    assert r.returncode == 0 and "every pixel gets stiffness 0.7" in r.stdout
    r = _cli(site, "flat-info", "--level", "1.5")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "--level" in r.stderr
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(CONFIG.replace("{type: ESTIMATOR}", "{type: flat, level: 0.7}"))
    assert _cli(site, "validate", str(cfg)).returncode == 0
    cfg.write_text(CONFIG.replace("{type: ESTIMATOR}", "{type: flat, level: 1.5}"))
    r = _cli(site, "validate", str(cfg))
    assert (
        r.returncode == 2 and "estimator.level: Input should be less than or equal to 1" in r.stderr
    )
    # the docs' "Testing a plugin" snippet runs as written
    snippet = [
        b
        for b in re.findall(
            r"```python\n(.*?)```", (REPO / "docs/plugins.md").read_text(), flags=re.S
        )
        if "Registry()" in b
    ]
    assert len(snippet) == 1
    r = subprocess.run(
        [sys.executable, "-c", snippet[0]], capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(site), CODE_PATH])},
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
