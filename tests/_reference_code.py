"""Run an older commit's code on this machine, for pinned-output tests.

Several tests pin what the code wrote *before* a refactor or a speed change (hashes of datasets,
poses after settling, grasp outcomes). Those values hold for one CPU: another one moves last bits
of the simulators' floating point (on an AMD EPYC the reference commits' own code settles one
MuJoCo pile 2e-9 m elsewhere and writes other ``meta.json`` digits than on the Intel Xeon that
made the first values). So each pin keeps one stored set per CPU (:func:`cpu_key`), and
:func:`expected` decides what the code under test must equal:

- this CPU has a stored set: that set, and nothing else (a mismatch fails);
- it has none: what the reference commit's own code gives *here*. The commit's tree comes out of
  git (``git archive``; the work tree is untouched) into a temporary folder and runs in a
  subprocess with that tree first on ``PYTHONPATH``, the current checkout's package folders
  removed from it, the editable install's import hook switched off, and a private cache, XDG
  folder and no user items; the run fails if any ``gentlegrasp*`` module came from elsewhere.
  Nothing of the code under test makes the reference.
- it has none and the commit is not in git (a shallow clone, a tarball): the test fails and says
  so, unless ``GENTLEGRASP_PIN_UNAVAILABLE=skip`` asks it to skip.

``python tests/_reference_code.py`` prints this machine's :func:`cpu_key`.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = (
    "core",
    "plugins/stiffness_pix2pix",
    "plugins/grasp_fge",
    "plugins/backend_pybullet",
    "plugins/backend_mujoco",
)
#: CPU flags that change which floating-point code paths numpy, MuJoCo and Mesa take
_FLAGS = ("avx2", "fma", "avx512f")
TIMEOUT_S = 900

#: the child's first step: no editable-install hook (it would lend the current tree's modules
#: that the old tree lacks), then the script or the CLI, then a check of where modules came from
_BOOTSTRAP = r"""
import json, os, runpy, sys
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__.lower()
                    and "editable" not in getattr(f, "__name__", "").lower()]
tree, target, out, argv = sys.argv[1], sys.argv[2], sys.argv[3], json.loads(sys.argv[4])
os.environ["GENTLEGRASP_REFERENCE_JSON"] = out
code = 0
try:
    if target == "cli":
        sys.argv = ["gentlegrasp", *argv]
        from gentlegrasp.cli import main
        code = main() or 0
    else:
        sys.argv = [target, *argv]
        sys.path.insert(0, os.path.dirname(os.path.abspath(target)))
        runpy.run_path(target, run_name="__main__")
except SystemExit as e:
    code = e.code or 0
bad = sorted(n for n, m in list(sys.modules.items())
             if n.split(".")[0].startswith("gentlegrasp")
             and getattr(m, "__file__", None)
             and not os.path.realpath(m.__file__).startswith(os.path.realpath(tree) + os.sep))
if bad:
    sys.stderr.write("modules not from the reference tree: %s\n" % bad)
    code = 3
sys.exit(code)
"""


class ReferenceUnavailable(RuntimeError):
    """The reference commit's tree cannot be had here (no git, or a shallow clone)."""


def cpu_key() -> str:
    """``"MODEL NAME [flags]"`` of this CPU (the flags among :data:`_FLAGS` it has)."""
    model, flags = "", set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and not model:
                model = line.split(":", 1)[1].strip()
            elif line.startswith("flags") and not flags:
                flags = set(line.split(":", 1)[1].split())
    except OSError:
        pass
    import platform

    model = model or platform.processor() or platform.machine()
    return f"{model} [{' '.join(f for f in _FLAGS if f in flags)}]"


def stored_for_this_cpu(sets: dict[str, Any]) -> Any | None:
    """The set stored for this CPU: keyed by :func:`cpu_key`, or by the model name alone for a
    set made before the flags were recorded."""
    key = cpu_key()
    if key in sets:
        return sets[key]
    return sets.get(key.rsplit(" [", 1)[0])


def _export(commit: str, dest: Path) -> Path:
    if shutil.which("git") is None:
        raise ReferenceUnavailable("git is not installed")
    tar = dest / "tree.tar"
    proc = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", "-o", str(tar), commit],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise ReferenceUnavailable(
            f"git cannot export commit {commit[:12]} (a shallow clone?): {proc.stderr.strip()}"
        )
    with tarfile.open(tar) as t:
        if hasattr(tarfile, "data_filter"):
            t.extractall(dest / "tree", filter="data")
        else:  # Python < 3.10.12: git's own archive of our repository
            t.extractall(dest / "tree")  # noqa: S202
    tar.unlink()
    return dest / "tree"


def run_reference(
    commit: str, target: str | Path, argv: list[str], work: Path, *, env: dict | None = None
) -> Any:
    """Run ``commit``'s code (``target``: a script path, or ``"cli"`` for ``gentlegrasp ARGV``)
    in ``work`` and return the JSON it wrote to ``$GENTLEGRASP_REFERENCE_JSON`` (None if it
    wrote nothing: a CLI run whose output the caller reads from ``work``)."""
    tree = _export(commit, work)
    if str(target) != "cli":
        target = Path(target).resolve()
    here = {str((ROOT / p).resolve()) for p in PACKAGE_DIRS}
    kept = [
        p
        for p in os.environ.get("PYTHONPATH", "").split(os.pathsep)
        if p and str(Path(p).resolve()) not in here
    ]
    full = dict(os.environ)
    full.pop("GENTLEGRASP_ITEMS", None)
    full.update(
        PYTHONPATH=os.pathsep.join([*(str(tree / p) for p in PACKAGE_DIRS), *kept]),
        OMP_NUM_THREADS="1",
        GENTLEGRASP_CACHE=str(work / "cache"),
        XDG_DATA_HOME=str(work / "xdg"),
    )
    full.update(env or {})
    out = work / "reference.json"
    proc = subprocess.run(
        [sys.executable, "-c", _BOOTSTRAP, str(tree), str(target), str(out), json.dumps(argv)],
        cwd=work,
        env=full,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"the reference commit {commit[:12]}'s code failed (rc {proc.returncode}) on "
            f"{target} {argv}: {proc.stderr.strip()[-2000:]}"
        )
    return json.loads(out.read_text()) if out.exists() else None


def write_reference_json(value: Any) -> bool:
    """In a reference run, write ``value`` where :func:`run_reference` reads it; False if this
    is not such a run (the script then prints instead)."""
    path = os.environ.get("GENTLEGRASP_REFERENCE_JSON")
    if not path:
        return False
    Path(path).write_text(json.dumps(value))
    return True


def expected(sets: dict[str, Any], what: str, make_here: Callable[[], Any]) -> Any:
    """The values the code under test must give on this CPU: the stored set of this CPU, else
    ``make_here()`` (the reference commit's code run here), which is cached by the caller."""
    stored = stored_for_this_cpu(sets)
    if stored is not None:
        return stored
    return or_unavailable(
        f"{what}: no stored values for this CPU ({cpu_key()}; stored: {sorted(sets)}) and",
        make_here,
        "Use a full clone, or store this CPU's values (the test's docstring says how).",
    )


def or_unavailable(what: str, run: Callable[[], Any], advice: str = "Use a full clone.") -> Any:
    """``run()``; if the reference commit's code is not at hand (a shallow clone, no git), the
    test fails saying so, or skips with ``GENTLEGRASP_PIN_UNAVAILABLE=skip``."""
    try:
        return run()
    except ReferenceUnavailable as e:
        msg = f"{what} the reference commit's code is not at hand: {e}. {advice}"
        if os.environ.get("GENTLEGRASP_PIN_UNAVAILABLE") == "skip":
            pytest.skip(msg)
        pytest.fail(msg)


def made_here(commit: str, target: str | Path, argv: list[str]) -> Any:
    """:func:`run_reference` in a temporary folder that is removed after."""
    with tempfile.TemporaryDirectory(prefix=f"gg-ref-{commit[:8]}-") as d:
        return run_reference(commit, target, argv, Path(d))


if __name__ == "__main__":
    print(cpu_key())
