"""Regenerate the reference datasets with the reference commit's code, on this machine.

The hashes in ``dataset_reference.json`` pin what the code before the data-generation speed
work (``made_with_commit``) wrote. A different CPU can move a last bit of the simulators'
floating point (the same commit's code wrote other ``meta.json`` digits and one other MuJoCo
pile on an AMD EPYC than on the Intel Xeon that made the first hashes), so the test accepts any
hash set that the *reference commit* wrote, on any machine, and on a machine none of them
matches it asks this module to run the reference commit's own code here. Nothing of the code
under test is used: the commit's tree comes out of git (``git archive``) into a temporary
folder and its ``gentlegrasp generate`` runs in a subprocess with that tree on
``PYTHONPATH``::

    python tests/data/make_reference.py            # print this machine's hash sets (JSON)
    python tests/data/make_reference.py --append   # add them to dataset_reference.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
from pathlib import Path
from typing import Any

DATA = Path(__file__).parent
REFERENCE_FILE = DATA / "dataset_reference.json"
sys.path.insert(0, str(DATA.parent))
from _reference_code import ReferenceUnavailable, run_python  # noqa: E402

sys.path.remove(str(DATA.parent))
__all__ = ["ReferenceUnavailable", "cpu_model", "generate_reference"]


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def generate_reference(cases: dict[str, Any], commit: str) -> dict[str, dict[str, Any]]:
    """``{case: hashes}`` of the datasets that ``commit``'s code writes on this machine."""
    sys.path.insert(0, str(DATA))
    try:
        from hash_dataset import hash_dataset
    finally:
        sys.path.remove(str(DATA))
    out: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="gg-reference-") as tmp:
        for name, case in sorted(cases.items()):
            ds = Path(tmp) / name
            run_python(commit, ["-m", "gentlegrasp", *case["command"].split(), "--out", str(ds)])
            out[name] = hash_dataset(ds)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--append", action="store_true", help="add this machine's sets to the JSON")
    args = ap.parse_args(argv)
    ref = json.loads(REFERENCE_FILE.read_text())
    sets = generate_reference(ref["cases"], ref["made_with_commit"])
    if not args.append:
        json.dump(sets, sys.stdout, indent=1)
        return 0
    for name, files in sets.items():
        case = ref["cases"][name]
        known = [case["files"], *(m["files"] for m in case.get("other_machines", []))]
        if files not in known:
            case.setdefault("other_machines", []).append({"cpu": cpu_model(), "files": files})
            print(f"{name}: added the set of {cpu_model()}", file=sys.stderr)
        else:
            print(f"{name}: this machine's set is already stored", file=sys.stderr)
    REFERENCE_FILE.write_text(json.dumps(ref, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
