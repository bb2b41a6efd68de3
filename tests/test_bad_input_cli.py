"""Hostile and careless command lines: click's own usage errors (missing or unknown options,
values click cannot parse) are one line ``error: ... (see: gentlegrasp CMD --help)`` on stderr
with exit status 2 -- not click's multi-line "Usage: ... Try ... Error:" block -- while
``--help`` and a bare group still print the normal help with status 0."""

from __future__ import annotations

import pytest

from gentlegrasp.cli import main


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(list(argv))
        raise SystemExit(0)
    cap = capsys.readouterr()
    return e.value.code, cap.out, cap.err


USAGE = [
    (["view", "runout", "--port", "abc"], "'--port'", "gentlegrasp view --help"),
    (["view", "runout", "--port", "99999"], "0<=x<=65535", "gentlegrasp view --help"),
    (["view"], "Missing argument 'FOLDER'", "gentlegrasp view --help"),
    (["run", "cfg.yaml"], "Missing option '--out'", "gentlegrasp run --help"),
    (["run"], "Missing argument 'CONFIG'", "gentlegrasp run --help"),
    (["validate", "a", "b"], "unexpected extra argument (b)", "gentlegrasp validate --help"),
    (["validate", "--bogus", "x"], "No such option '--bogus'", "gentlegrasp validate --help"),
    (["frobnicate"], "No such command 'frobnicate'", "gentlegrasp --help"),
    (["generate", "--scenes", "x"], "'x' is not a valid integer", "gentlegrasp generate --help"),
    (["generate", "--scenes", "1", "--split", "test"], "'test' is not one of", "generate --help"),
    (["plugins", "--jsn"], "Did you mean '--json'", "gentlegrasp plugins --help"),
]


@pytest.mark.parametrize(("argv", "needle", "see"), USAGE, ids=[" ".join(a) for a, _, _ in USAGE])
def test_usage_errors_are_one_line(capsys, argv, needle, see):
    code, out, err = _cli(capsys, *argv)
    assert code == 2, (out, err)
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert needle in lines[0] and lines[0].endswith(
        f"(see: {see})" if see.startswith("gentlegrasp") else f"{see})"
    ), lines
    assert "Usage:" not in err and "Try " not in err and "Error:" not in err and out == ""


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["view", "-h"], [], ["evaluate"]])
def test_help_and_bare_groups_print_the_help(capsys, argv):
    """`--help` and a group without its command print the usual help on stdout, status 0."""
    code, out, err = _cli(capsys, *argv)
    assert code == 0 and err == "", err
    assert out.startswith("Usage: gentlegrasp") and "Options:" in out
