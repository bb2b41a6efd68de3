"""The pin tests' reference runs (``tests/_reference_code.py``) use the old commit's code only,
and decide between stored values and a run here by the CPU."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest
from _reference_code import (
    ROOT,
    cpu_key,
    expected,
    or_unavailable,
    stored_for_this_cpu,
)
from _reference_code import made_here as _made_here

#: the simulator-base pin's reference commit: it has no gentlegrasp/depthio.py (added later)
OLD = "c65783f11db32ba7669eea2a7aa062a941a55a6c"


def made_here(commit: str, target: Path, argv: list[str]):
    """The reference run; in a shallow clone the pin tests' rule (fail with the reason, or
    skip with ``GENTLEGRASP_PIN_UNAVAILABLE=skip``) instead of an error."""
    return or_unavailable(f"{Path(target).name}:", lambda: _made_here(commit, target, argv))


def _script(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "probe.py"
    p.write_text(
        "import json, os\n"
        + textwrap.dedent(body)
        + "\nopen(os.environ['GENTLEGRASP_REFERENCE_JSON'], 'w').write(json.dumps(out))\n"
    )
    return p


def test_reference_run_imports_the_old_tree_not_this_checkout(tmp_path):
    assert (ROOT / "core" / "gentlegrasp" / "depthio.py").exists()
    out = made_here(
        OLD,
        _script(
            tmp_path,
            """
            import importlib.util, gentlegrasp, gentlegrasp_fge
            out = {"core": gentlegrasp.__file__, "plugin": gentlegrasp_fge.__file__,
                   "depthio": importlib.util.find_spec("gentlegrasp.depthio") is not None,
                   "cache": os.environ["GENTLEGRASP_CACHE"],
                   "items": os.environ.get("GENTLEGRASP_ITEMS")}
            """,
        ),
        [],
    )
    here = str(ROOT.resolve())
    assert not out["core"].startswith(here) and "gg-ref-" in out["core"]
    assert not out["plugin"].startswith(here) and "gg-ref-" in out["plugin"]
    # a module the old tree lacks is missing there, not lent by this checkout's editable install
    assert out["depthio"] is False
    assert "gg-ref-" in out["cache"] and out["items"] is None


def test_a_module_from_elsewhere_fails_the_run(tmp_path):
    (tmp_path / "gentlegrasp_stray.py").write_text("X = 1\n")
    probe = _script(tmp_path, "import gentlegrasp_stray\nout = 1\n")
    with pytest.raises(RuntimeError, match="modules not from the reference tree"):
        made_here(OLD, probe, [])


def test_stored_values_of_this_cpu_win_and_nothing_runs():
    model = cpu_key().rsplit(" [", 1)[0]
    ran = []
    assert expected({cpu_key(): "full key"}, "x", lambda: ran.append(1)) == "full key"
    assert expected({model: "model only"}, "x", lambda: ran.append(1)) == "model only"
    assert stored_for_this_cpu({"Some Other CPU [avx2]": 1}) is None
    assert ran == []


def test_no_stored_values_runs_the_reference_or_fails(monkeypatch):
    from _reference_code import ReferenceUnavailable

    monkeypatch.delenv("GENTLEGRASP_PIN_UNAVAILABLE", raising=False)
    assert expected({"Some Other CPU [avx2]": 1}, "x", lambda: "made here") == "made here"

    def unavailable():
        raise ReferenceUnavailable("a shallow clone")

    with pytest.raises(pytest.fail.Exception, match="a shallow clone"):
        expected({}, "x", unavailable)
    monkeypatch.setenv("GENTLEGRASP_PIN_UNAVAILABLE", "skip")
    with pytest.raises(pytest.skip.Exception, match="a shallow clone"):
        expected({}, "x", unavailable)
