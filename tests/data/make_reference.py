"""Make this CPU's reference hash sets for ``tests/test_dataset_reference.py``.

The hashes pin what the code before the data-generation speed work (``made_with_commit``)
writes. Another CPU moves last bits of the simulators' floating point (87baff2's own code wrote
other ``meta.json`` digits and one other MuJoCo pile on an AMD EPYC than on the Intel Xeon that
made the first hashes), so every case keeps one set per CPU (``by_cpu``, keyed by
``tests/_reference_code.py``'s ``cpu_key``). This runs the reference commit's own code here
(``tests/_reference_code.py``: its tree from ``git archive``, its CLI in a subprocess, nothing of
the current checkout) and hashes what it wrote::

    python tests/data/make_reference.py            # print this CPU's sets (JSON)
    python tests/data/make_reference.py --store    # store them under this CPU's key
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

DATA = Path(__file__).parent
REFERENCE_FILE = DATA / "dataset_reference.json"
sys.path.insert(0, str(DATA.parent))
sys.path.insert(0, str(DATA))
from _reference_code import cpu_key, run_reference  # noqa: E402
from hash_dataset import hash_dataset  # noqa: E402

del sys.path[:2]


def generate_reference(cases: dict[str, Any], commit: str) -> dict[str, dict[str, Any]]:
    """``{case: hashes}`` of the datasets that ``commit``'s code writes on this machine."""
    out: dict[str, dict[str, Any]] = {}
    for name, case in sorted(cases.items()):
        with tempfile.TemporaryDirectory(prefix="gg-reference-") as tmp:
            ds = Path(tmp) / "ds"
            run_reference(commit, "cli", [*case["command"].split(), "--out", str(ds)], Path(tmp))
            out[name] = hash_dataset(ds)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store", action="store_true", help="store this CPU's sets in the JSON")
    args = ap.parse_args(argv)
    ref = json.loads(REFERENCE_FILE.read_text())
    sets = generate_reference(ref["cases"], ref["made_with_commit"])
    if not args.store:
        json.dump(sets, sys.stdout, indent=1)
        return 0
    key = cpu_key()
    for name, files in sets.items():
        ref["cases"][name]["by_cpu"][key] = files
    REFERENCE_FILE.write_text(json.dumps(ref, indent=1) + "\n")
    print(f"stored the sets of {key!r} in {REFERENCE_FILE}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
