"""Checkpoints are byte-reproducible (review 30 D11): safetensors writes its header's metadata in
the order of a Rust ``HashMap``, which changes from call to call, so two identical trainings
gave files of different sha256 and an evaluation resumed after an identical retraining was
refused as "content changed"."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save

from gentlegrasp_pix2pix._checkpoint import CHECKPOINT_FORMAT, save_checkpoint

TENSORS = {
    "G.w": torch.arange(6.0).reshape(2, 3),
    "G.b": torch.zeros(3, dtype=torch.float16),
    "G.n": torch.tensor([7], dtype=torch.int64),
}
INFO = {"model": {"ngf": 4, "path": "/data/é"}, "trained": {"step": 6}}


def _header(data: bytes) -> bytes:
    n = int.from_bytes(data[:8], "little")
    return data[8 : 8 + n]


def test_identical_checkpoints_are_identical_files(tmp_path: Path) -> None:
    """Was: 10 saves of the same tensors and info in one process gave 5 different files (the
    metadata's three keys in varying order). Now every save gives the same bytes, and the
    sidecar's sha256 is theirs."""
    files = [
        save_checkpoint(tmp_path / f"m{i}.safetensors", TENSORS, INFO, kind="model").read_bytes()
        for i in range(12)
    ]
    assert len(set(files)) == 1
    side = json.loads((tmp_path / "m0.json").read_text())
    assert side["sha256"] == hashlib.sha256(files[0]).hexdigest()
    assert side["bytes"] == len(files[0])


def test_the_file_is_the_one_safetensors_writes_with_the_metadata_sorted(tmp_path: Path) -> None:
    """The reference is the library's own output: among its varying orders, the one whose
    metadata keys come sorted (format, info, kind) is byte for byte our file."""
    ours = save_checkpoint(tmp_path / "m.safetensors", TENSORS, INFO, kind="model").read_bytes()
    meta = {
        "format": CHECKPOINT_FORMAT,
        "kind": "model",
        "info": json.dumps(INFO, sort_keys=True, allow_nan=False),
    }
    seen = set()
    for _ in range(300):
        data = save(TENSORS, metadata=meta)
        seen.add(data)
        order = list(json.loads(_header(data))["__metadata__"])
        if order == sorted(order):
            break
    else:
        raise AssertionError(f"safetensors never wrote the sorted order ({len(seen)} seen)")
    assert ours == data
    with safe_open(str(tmp_path / "m.safetensors"), framework="pt") as f:  # still a valid file
        assert f.metadata() == meta
        assert all(torch.equal(f.get_tensor(k), v) for k, v in TENSORS.items())
    assert len(_header(ours)) % 8 == 0
