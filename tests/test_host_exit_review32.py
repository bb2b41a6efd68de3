"""Review 32: what only the command's own process may do to its exit (``os._exit`` after a
success, its signal handlers) must not happen to a host program that runs the CLI in-process;
a bare group's help on a full / closed stdout is reported like ``--help``'s; ``percentile``
keeps NumPy's sign of a zero at the rank."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from _cli_helpers import checkout_env


def _py(code: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env=checkout_env(),
        timeout=120,
        **kw,
    )


def test_a_runpy_host_keeps_its_status_and_atexit():
    """D1: ``runpy.run_module('gentlegrasp')`` in a host, then ``sys.exit(3)``: the host's
    status and its own atexit function (before: 0, and the atexit skipped by ``os._exit``)."""
    r = _py(
        """
        import atexit, runpy, sys
        atexit.register(lambda: print("host atexit ran"))
        sys.argv = ["gentlegrasp", "plugins"]
        runpy.run_module("gentlegrasp", run_name="__main__", alter_sys=True)
        sys.exit(3)
        """
    )
    assert r.returncode == 3, (r.returncode, r.stderr[-500:])
    assert r.stdout.rstrip().endswith("host atexit ran"), r.stdout[-300:]


def test_a_host_with_the_commands_argv0_keeps_its_status(tmp_path):
    """D1: a program that sets ``sys.argv[0]`` to the console script's path and calls
    ``main()`` (pytest-console-scripts' in-process mode) keeps its failing status."""
    script = tmp_path / "host.py"
    script.write_text(
        textwrap.dedent(
            """
            import os, sys
            sys.argv[0] = os.path.join(os.path.dirname(sys.executable), "gentlegrasp")
            from gentlegrasp.cli import main
            main(["plugins"])
            sys.exit(5)
            """
        )
    )
    r = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=checkout_env(),
        timeout=120,
    )  # fmt: skip
    assert r.returncode == 5, (r.returncode, r.stderr[-500:])


def test_the_command_itself_still_exits_0():
    """Control: ``python -m gentlegrasp plugins`` succeeds with 0. That it is still taken as the
    command (review 30 D3's exit: a signal right after the result gives its line and 143) is
    checked by tests/test_command_signals.py, through the console script and ``-m``."""
    r = subprocess.run(
        [sys.executable, "-m", "gentlegrasp", "plugins"], capture_output=True, text=True,
        env=checkout_env(), timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-500:]


def test_launched_as_command_is_false_in_this_process():
    from gentlegrasp import _startup

    assert not _startup.launched_as_command()  # pytest is the host here


@pytest.mark.skipif(sys.platform != "linux", reason="/dev/full is Linux's")
def test_a_bare_groups_help_on_a_full_stdout_is_reported():
    """D3: ``gentlegrasp > /dev/full`` exited 0 with no line; ``--help`` gave 1 and the line."""
    for argv in (["--help"], []):
        with open("/dev/full", "w") as full:
            r = subprocess.run(
                [sys.executable, "-m", "gentlegrasp", *argv], stdout=full,
                stderr=subprocess.PIPE, text=True, env=checkout_env(), timeout=120,
            )  # fmt: skip
        assert r.returncode == 1, (argv, r.returncode, r.stderr)
        assert r.stderr.strip() == (
            "error: cannot write the output to stdout (No space left on device)"
        ), (argv, r.stderr)


def test_percentile_keeps_numpys_sign_of_a_zero():
    """D4: a zero at the rank came back +0.0 where NumPy gives -0.0 (and the reverse)."""
    from gentlegrasp.preprocess import percentile

    rng = np.random.default_rng(0)
    mismatches = 0
    for seed in range(60):
        x = np.random.default_rng(seed).choice([-0.0, 0.0, 1.0, -1.0], size=8193 + seed)
        for q in (28.0, 50.0, rng.uniform(1, 99)):
            want, got = np.percentile(x, q), percentile(x, q)
            mismatches += np.asarray(want).tobytes() != np.asarray(got).tobytes()
    assert mismatches == 0


def test_an_atexit_function_from_before_the_import_still_runs_after_a_success(tmp_path):
    """D2: a ``sitecustomize`` that registers an ``atexit`` function before gentlegrasp is
    imported (coverage's subprocess measurement does) had it skipped after every success,
    by the ``os._exit`` of the command's exit; a success now takes the normal teardown then."""
    site = tmp_path / "site"
    site.mkdir()
    mark = tmp_path / "ran"
    (site / "sitecustomize.py").write_text(
        "import atexit, os\n"
        "atexit.register(lambda: open(os.environ['GG_MARK'], 'w').write('ran'))\n"
    )
    env = checkout_env(GG_MARK=str(mark))
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    r = subprocess.run(
        [sys.executable, "-m", "gentlegrasp", "plugins"], capture_output=True, text=True,
        env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-500:]
    assert mark.read_text() == "ran"


def test_a_host_whose_main_is_interrupted_keeps_its_status_and_atexit(tmp_path):
    """Review 33 D2: a host (argv[0] the console script's path) whose ``main()`` ends on Ctrl-C
    got its own later ``sys.exit(5)`` replaced by 130 and its atexit function skipped, since
    the signal exit's ``os._exit`` was armed by the looser ``in_the_command()``."""
    mark = tmp_path / "ran"
    script = tmp_path / "host.py"
    script.write_text(
        textwrap.dedent(
            f"""
            import atexit, os, sys
            atexit.register(lambda: open({str(mark)!r}, "w").write("ran"))
            sys.argv[0] = os.path.join(os.path.dirname(sys.executable), "gentlegrasp")
            import gentlegrasp.cli as c

            class Interrupted:
                def main(self, **kw):
                    raise KeyboardInterrupt

            c.cli = Interrupted()
            try:
                c.main(["plugins"])
            except SystemExit as e:
                print("host caught", e.code)
            sys.exit(5)
            """
        )
    )
    r = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=checkout_env(),
        timeout=120,
    )  # fmt: skip
    assert (r.returncode, r.stdout.strip()) == (5, "host caught 130"), (r.returncode, r.stderr)
    assert mark.read_text() == "ran"


def test_a_zip_run_as_the_command_is_the_command(tmp_path):
    """Review 33 D1: a zip holding the console script's ``__main__.py`` and named gentlegrasp
    (how pip's / uv's Windows launchers and a zipapp run it) is the command: its success takes
    the command's exit (``launched_as_command`` seen true from inside it)."""
    import zipfile

    stub = tmp_path / "__main__.py"
    stub.write_text(
        "import sys\n"
        "from gentlegrasp import _startup\n"
        "print('LAUNCHED', _startup.launched_as_command())\n"
        "from gentlegrasp.cli import main\n"
        "sys.exit(main())\n"
    )
    app = tmp_path / "gentlegrasp"
    with zipfile.ZipFile(app, "w") as z:
        z.write(stub, "__main__.py")
    r = subprocess.run(
        [sys.executable, str(app), "plugins"], capture_output=True, text=True,
        env=checkout_env(), timeout=120,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-500:]
    assert r.stdout.startswith("LAUNCHED True"), r.stdout[:200]
