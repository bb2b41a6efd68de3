"""scripts/setup.sh's decisions, with dpkg-query / apt-cache / apt-get / sudo replaced by stubs
on PATH (nothing is installed; apt-get and sudo only log their arguments) and its dry run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BASE_PKGS = "libosmesa6 libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri"

STUBS = {
    # installed iff listed in $FAKE_INSTALLED
    "dpkg-query": """#!/bin/bash
pkg="${!#}"
for p in $FAKE_INSTALLED; do [ "$p" = "$pkg" ] && { echo -n "install ok installed"; exit 0; }; done
echo "dpkg-query: no packages found matching $pkg" >&2; exit 1
""",
    # a candidate iff listed in $FAKE_AVAILABLE
    "apt-cache": """#!/bin/bash
pkg="${!#}"
cand="(none)"
for p in $FAKE_AVAILABLE; do [ "$p" = "$pkg" ] && cand="1.0"; done
printf '%s:\\n  Installed: (none)\\n  Candidate: %s\\n' "$pkg" "$cand"
""",
    "apt-get": '#!/bin/bash\necho "apt-get $*" >> "$FAKE_LOG"\n',
    "sudo": '#!/bin/bash\necho "sudo $*" >> "$FAKE_LOG"\n',
    # the real interpreter, except that ensurepip is missing when $FAKE_NO_ENSUREPIP is set
    "fakepython": f"""#!/bin/bash
if [[ "$*" == *ensurepip* ]] && [ -n "${{FAKE_NO_ENSUREPIP:-}}" ]; then exit 1; fi
exec {sys.executable} "$@"
""",
}


@pytest.fixture
def setup_sh(tmp_path):
    """A copy of the script (and pyproject.toml) in a bare tree without .venv, and a runner."""
    if shutil.which("bash") is None:
        pytest.skip("needs bash")
    repo, bin_ = tmp_path / "repo", tmp_path / "bin"
    (repo / "scripts").mkdir(parents=True)
    bin_.mkdir()
    shutil.copy(ROOT / "scripts" / "setup.sh", repo / "scripts" / "setup.sh")
    shutil.copy(ROOT / "pyproject.toml", repo / "pyproject.toml")
    for name, text in STUBS.items():
        (bin_ / name).write_text(text)
        (bin_ / name).chmod(0o755)
    log = tmp_path / "calls.log"
    log.write_text("")

    def run(
        installed: str, available: str = "", *, set_up: bool = False, **env: str
    ) -> tuple[str, list[str]]:
        """Run the script; ``set_up``: as on a machine where it ran before (.venv and its stamp
        exist; the .venv's python only logs), and for real, not as a dry run."""
        if set_up:
            venv_py = repo / ".venv" / "bin" / "python"
            venv_py.parent.mkdir(parents=True, exist_ok=True)
            venv_py.write_text('#!/bin/bash\necho "venv-python $*" >> "$FAKE_LOG"\n')
            venv_py.chmod(0o755)
            stamp = repo / ".venv" / ".gentlegrasp-installed"
            stamp.write_text("")
            t = (repo / "pyproject.toml").stat().st_mtime + 10
            os.utime(stamp, (t, t))
            env.setdefault("GENTLEGRASP_SETUP_DRY_RUN", "0")
        e = {
            "PATH": f"{bin_}{os.pathsep}{os.environ['PATH']}",
            "HOME": str(tmp_path),
            "FAKE_INSTALLED": installed,
            "FAKE_AVAILABLE": available,
            "FAKE_LOG": str(log),
            "PYTHON": str(bin_ / "fakepython"),
            "GENTLEGRASP_SETUP_DRY_RUN": "1",
            **env,
        }
        r = subprocess.run(
            ["bash", str(repo / "scripts" / "setup.sh")],
            env=e,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 0, r.stdout + r.stderr
        return r.stdout, log.read_text().splitlines()

    return run


def test_scripts_parse():
    for f in sorted((ROOT / "scripts").glob("*.sh")) + [ROOT / ".ci" / "run"]:
        r = subprocess.run(["bash", "-n", str(f)], capture_output=True, text=True)
        assert r.returncode == 0, f"{f}: {r.stderr}"


@pytest.mark.parametrize("glib", ["libglib2.0-0t64", "libglib2.0-0"])
def test_second_run_on_a_set_up_machine_changes_nothing(setup_sh, glib):
    """Debian 13 names the package libglib2.0-0t64: either name counts, no apt-get update."""
    out, calls = setup_sh(f"{BASE_PKGS} {glib}", set_up=True)
    assert calls == [], calls  # neither apt-get nor pip
    assert "system packages: all present" in out


def test_bare_debian_13_gets_python_venv_and_the_t64_glib(setup_sh):
    out, calls = setup_sh("", f"{BASE_PKGS} libglib2.0-0t64 python3-venv", FAKE_NO_ENSUREPIP="1")
    ver = f"{sys.version_info[0]}.{sys.version_info[1]}"
    assert "would run: apt-get update -qq" in out
    (install,) = [line for line in out.splitlines() if "apt-get install" in line]
    pkgs = install.split("--no-install-recommends")[1].split()
    assert sorted(pkgs) == sorted([*BASE_PKGS.split(), "libglib2.0-0t64", "python3-venv"])
    assert f"python{ver}-venv|python3-venv" in out  # the versioned name is tried first
    assert calls == []  # a dry run calls nothing


def test_debian_12_names(setup_sh):
    ver = f"{sys.version_info[0]}.{sys.version_info[1]}"
    out, _ = setup_sh("", f"{BASE_PKGS} libglib2.0-0 python{ver}-venv", FAKE_NO_ENSUREPIP="1")
    (install,) = [line for line in out.splitlines() if "apt-get install" in line]
    assert " libglib2.0-0 " in f"{install} " and f"python{ver}-venv" in install
    assert "t64" not in install


def test_python_with_ensurepip_needs_no_venv_package(setup_sh):
    out, _ = setup_sh(f"{BASE_PKGS} libglib2.0-0")
    assert "system packages: all present" in out and "apt-get" not in out


def test_default_pip_install_is_todays(setup_sh):
    out, _ = setup_sh(f"{BASE_PKGS} libglib2.0-0")
    pip = [line for line in out.splitlines() if "would run:" in line and "pip install" in line]
    assert pip == [
        "[setup] would run: .venv/bin/python -m pip install -q --upgrade pip",
        "[setup] would run: .venv/bin/python -m pip install -q -e .[test]",
    ]
    assert "--index-url" not in out


def test_torch_index_installs_the_projects_torch_from_it_first(setup_sh):
    url = "file:///srv/wheels/cpu"
    out, _ = setup_sh(f"{BASE_PKGS} libglib2.0-0", GENTLEGRASP_TORCH_INDEX=url)
    pip = [line for line in out.splitlines() if "would run:" in line and "pip install" in line]
    pyproject = (ROOT / "pyproject.toml").read_text()
    req = next(
        line.strip().strip('",')
        for line in pyproject.splitlines()
        if line.strip().startswith('"torch')
    )
    assert (
        pip[1] == f"[setup] would run: .venv/bin/python -m pip install -q --index-url {url} {req}"
    )
    assert pip[2].endswith("pip install -q -e .[test]")


def test_browser_adds_chromium(setup_sh):
    out, _ = setup_sh(f"{BASE_PKGS} libglib2.0-0", "chromium", GENTLEGRASP_WITH_BROWSER="1")
    (install,) = [line for line in out.splitlines() if "apt-get install" in line]
    assert install.split()[-1] == "chromium"
