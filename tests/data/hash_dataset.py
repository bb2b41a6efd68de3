"""Hashes of a generated dataset's files, for tests/data/dataset_reference.json.

Independent of gentlegrasp on purpose (hashlib + OpenCV only), so the reference is not made
with the code it checks::

    python tests/data/hash_dataset.py DATASET_DIR [DATASET_DIR ...] > hashes.json

Per file: ``sha256`` of the bytes; per PNG also ``array_sha256`` of the decoded pixels
(``cv2.IMREAD_UNCHANGED``) with their shape and dtype, so a change of PNG encoding alone can be
told apart from a change of content.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any


def hash_dataset(root: Path) -> dict[str, Any]:
    """``{relative path: {"sha256", ["array_sha256", "shape", "dtype"]}}`` of every file."""
    import cv2

    out: dict[str, Any] = {}
    for p in sorted(q for q in root.rglob("*") if q.is_file()):
        rel = p.relative_to(root).as_posix()
        entry: dict[str, Any] = {"sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
        if p.suffix == ".png":
            a = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            entry["array_sha256"] = hashlib.sha256(a.tobytes()).hexdigest()
            entry["shape"] = list(a.shape)
            entry["dtype"] = str(a.dtype)
        out[rel] = entry
    return out


if __name__ == "__main__":
    json.dump({a: hash_dataset(Path(a)) for a in sys.argv[1:]}, sys.stdout, indent=1)
