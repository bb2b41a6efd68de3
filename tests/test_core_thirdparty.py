"""A third-party plugin installed as a real distribution (dist-info with entry points) is found
without core changes; broken plugins are isolated and reported; plugins can be disabled."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest


def _make_dist(site: Path, dist: str, module: str, source: str, ep_name: str | None = None) -> None:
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


def _cli(site: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    e = dict(os.environ)
    e["PYTHONPATH"] = str(site) + os.pathsep + e.get("PYTHONPATH", "")
    e.pop("GENTLEGRASP_DISABLE_PLUGINS", None)
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "gentlegrasp.cli", *args],
        capture_output=True,
        text=True,
        env=e,
        timeout=120,
    )


def _by_name(out: str) -> dict[str, dict]:
    return {p["name"]: p for p in json.loads(out)["plugins"]}


def test_thirdparty_discovered_and_broken_isolated(site: Path):
    r = _cli(site, "plugins", "--json")
    assert r.returncode == 0, r.stderr
    plugins = _by_name(r.stdout)
    flat = plugins["flat"]
    assert flat["status"] == "ok"
    assert flat["distribution"] == "gg-flat" and flat["version"] == "1.2.3"
    assert flat["registered"] == {"stiffness_estimators": ["flat"]}
    assert flat["commands"] == ["hello-third"]
    broken = plugins["broken"]
    assert broken["status"] == "error" and "this_module_does_not_exist_anywhere" in broken["error"]
    assert broken["distribution"] == "gg-broken"
    explodes = plugins["explodes"]
    assert explodes["status"] == "error" and "scorer setup exploded" in explodes["error"]
    # the core's own plugins are unaffected
    assert plugins["gentlegrasp.estimators"]["status"] == "ok"


def test_thirdparty_command_runs(site: Path):
    r = _cli(site, "hello-third")
    assert r.returncode == 0 and "hello from a third party" in r.stdout


def test_disable_by_plugin_and_distribution_name(site: Path):
    r = _cli(site, "plugins", "--json", env={"GENTLEGRASP_DISABLE_PLUGINS": "flat, gg-broken"})
    plugins = _by_name(r.stdout)
    assert plugins["flat"]["status"] == "disabled" and plugins["flat"]["registered"] == {}
    assert plugins["broken"]["status"] == "disabled"
    assert plugins["explodes"]["status"] == "error"


def test_plugins_table_lists_errors(site: Path):
    r = _cli(site, "plugins", env={"COLUMNS": "200"})
    assert r.returncode == 0
    assert "gg-flat" in r.stdout and "scorer setup exploded" in r.stdout
