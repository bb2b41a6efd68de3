"""Plugin load failures read as one line that names the plugin's own file and the reason, in
``plugins`` and wherever a config uses the name; a plugin's ``print`` at import keeps stdout
clean; SIGTERM during a hanging import ends the command with ``terminated`` (review 17 D9,
D10, D13)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from test_core_thirdparty import CODE_PATH, _by_name, _cli, _make_dist

EXTRA_ARG = """
    from gentlegrasp import hookimpl

    @hookimpl
    def register_grasp_scorers(register, extra):
        pass
"""

NO_ARG = """
    from gentlegrasp import hookimpl

    @hookimpl
    def register_grasp_scorers():
        pass
"""

NO_CLI_ARG = """
    from gentlegrasp import hookimpl

    @hookimpl
    def register_commands():
        pass
"""

PRINTS = """
    from gentlegrasp import hookimpl
    print("hello from the plugin")

    @hookimpl
    def register_sensors(register):
        print("registering")
"""

CONFIG = """\
backend: {type: pybullet}
sensor: {type: sr305, width: 64, height: 64}
estimator: {type: constant}
scorer: {type: centroid}
"""


def _site(tmp_path: Path, source: str, ep: str = "mine") -> Path:
    s = tmp_path / "site"
    s.mkdir()
    _make_dist(s, "gg-mine", "gg_mine_plugin", source, ep_name=ep)
    return s


def test_pluggy_validation_error_is_one_line_at_the_plugins_hook(tmp_path: Path):
    s = _site(tmp_path, EXTRA_ARG)
    r = _cli(s, "plugins")
    assert r.returncode == 1
    lines = r.stdout.splitlines()
    i = next(i for i, x in enumerate(lines) if x.startswith("mine "))
    err = lines[i + 1]
    assert err.strip().startswith("error: validation failed: Plugin 'mine'")
    assert "Argument(s) {'extra'}" in err  # pluggy's reason on the same line
    assert f"(at {s / 'gg_mine_plugin.py'}:4)" in err  # the hook (its decorator line)
    assert not lines[i + 2].startswith(("hookimpl", "Argument"))
    # the config that uses a name of the plugin gives the reason, not only the plugin's name
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    r = _cli(s, "validate", str(cfg))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert "unknown grasp scorer 'centroid'" in r.stderr
    assert "Plugins that failed to load: mine: validation failed:" in r.stderr
    assert "Argument(s) {'extra'}" in r.stderr


def test_hook_without_its_parameter_names_the_plugins_file(tmp_path: Path):
    s = _site(tmp_path, NO_ARG)
    r = _cli(s, "plugins", "--json")
    err = _by_name(r.stdout)["mine"]["error"]
    assert "register_grasp_scorers() takes no parameter 'register'" in err
    assert f"(at {s / 'gg_mine_plugin.py'}:4)" in err
    assert "plugins.py" not in err


def test_register_commands_without_cli_names_the_plugins_file(tmp_path: Path):
    s = _site(tmp_path, NO_CLI_ARG)
    r = _cli(s, "plugins", "--json")
    err = _by_name(r.stdout)["mine"]["error"]
    assert err.startswith("register_commands failed: the hook register_commands() takes no")
    assert f"(at {s / 'gg_mine_plugin.py'}:4)" in err


def test_import_failure_reason_in_the_unknown_name_error(tmp_path: Path):
    s = _site(tmp_path, "import this_module_does_not_exist_anywhere\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    r = _cli(s, "validate", str(cfg))
    assert r.returncode == 2
    assert (
        "Plugins that failed to load: mine: import failed: ModuleNotFoundError: "
        "No module named 'this_module_does_not_exist_anywhere'" in r.stderr
    )


SYNTAX_ERROR = """
    x = 1
    del (x if x else x)
"""


def test_syntax_error_names_the_plugins_file_and_line(tmp_path: Path):
    # review 29 D4: the traceback of a SyntaxError ends in <frozen importlib._bootstrap>; the
    # location is the SyntaxError's own file and line, in the plugin and in a module it imports
    s = _site(tmp_path, SYNTAX_ERROR)
    err = _by_name(_cli(s, "plugins", "--json").stdout)["mine"]["error"]
    assert err == (
        "import failed: SyntaxError: cannot delete conditional expression "
        f"(at {s / 'gg_mine_plugin.py'}:3)"
    )
    (tmp_path / "site2").mkdir()
    s2 = tmp_path / "site2"
    _make_dist(s2, "gg-mine", "gg_mine_plugin", "import gg_mine_helper\n", ep_name="mine")
    (s2 / "gg_mine_helper.py").write_text("def f(:\n    pass\n")
    r = _cli(s2, "plugins")
    assert r.returncode == 1
    assert f"import failed: SyntaxError: invalid syntax (at {s2 / 'gg_mine_helper.py'}:1)" in (
        r.stdout
    )
    assert "frozen" not in r.stdout


def test_print_at_import_goes_to_stderr(tmp_path: Path):
    s = _site(tmp_path, PRINTS)
    r = _cli(s, "plugins", "--json")
    assert _by_name(r.stdout)["mine"]["status"] == "ok"  # stdout is JSON only
    assert "hello from the plugin" in r.stderr and "registering" in r.stderr


HANGS = """
    import pathlib, time
    pathlib.Path(__file__).with_name("importing").write_text("")
    time.sleep(600)
"""


def test_sigterm_during_a_hanging_import_prints_terminated(tmp_path: Path):
    s = _site(tmp_path, HANGS)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(CONFIG)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(s), CODE_PATH, env.get("PYTHONPATH", "")])
    env.pop("GENTLEGRASP_DISABLE_PLUGINS", None)
    p = subprocess.Popen(
        [sys.executable, "-m", "gentlegrasp", "validate", str(cfg)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    marker = s / "importing"
    t0 = time.monotonic()
    while not marker.exists() and time.monotonic() - t0 < 60:
        time.sleep(0.05)
    assert marker.exists()
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 143
    assert err.strip().splitlines()[-1] == "terminated"
    assert "Traceback" not in err
