"""Pins the 22 shipped catalog items and a tiny generated dataset to their values BEFORE the
catalog moved from Python literals to YAML data files (issue 14 item 1).

The reference hashes below were computed from the code at commit a378770 (the catalog as Python
literals, before any change of this branch) with the same hashing functions as in this file
(``_hash`` over dtype, shape and bytes). A change of any vertex, face, colour, hardness, mass
or rest pose of any shipped item fails :func:`test_item_pinned`; a changed dataset byte fails
:func:`test_tiny_dataset_byte_identical`. The dataset hashes also depend on the two physics
backends and the sensor: when one of those changes on purpose, recompute the dataset hashes
(not the item hashes) from a checkout with the old catalog and say so in the commit.

The dataset hashes are the Intel Xeon's (:data:`DATASETS`) and, per CPU key, other CPUs'
(:data:`DATASETS_BY_CPU`), all made with a378770's code: another CPU moves last bits of the
simulators. On a CPU with stored hashes the datasets must match them; on another the test
generates the same datasets with a378770's own code here (``tests/_reference_code.py``, running
this file with ``--datasets``) and compares with that; without that commit in git it fails and
says why. The MuJoCo dataset is the exception: review 38 D4 changed MuJoCo's lighting on
purpose, so its hash (the same on both CPUs, as it was at a378770) is 590eb02's code's
(:data:`MUJOCO_REFERENCE_COMMIT`); its other files were unchanged by the relighting
(tests/test_dataset_reference.py pins them against the older 87baff2).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from _catalog_helpers import isolated_catalog  # noqa: F401
from _reference_code import expected, made_here, write_reference_json

from gentlegrasp.world import catalog as C

# computed from the CURRENT (pre-YAML) code at a378770: see the module docstring.
REFERENCE: dict[str, dict[str, str]] = {
    "water_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "6af279928bd22176",
        "collision": "e61043201950f4af",
        "parts": "bfa5ad6e9ad6e726:body,cap,label",
        "stiffness": "b032089b401df3e2",
        "mass": "61cb68327ea8ec61",
        "rest": "49e3769253fc0a86",
        "digest": "fb4e23a2d6",
    },
    "soda_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "6dfc8221f84009a4",
        "collision": "142837a9dd4d0a32",
        "parts": "69828fed13d9e31d:body,cap,label",
        "stiffness": "98c48a39db227c09",
        "mass": "323cdf5a4e6ed9af",
        "rest": "49e3769253fc0a86",
        "digest": "bd6504953b",
    },
    "shampoo_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "541b9c04da55a416",
        "collision": "d1b4de284dde4886",
        "parts": "784da1beaa036f5e:body,cap,label",
        "stiffness": "21c61b6b65a40128",
        "mass": "01b4aee3db986185",
        "rest": "a0dbe0c837c993f2",
        "digest": "41871fa4c9",
    },
    "detergent_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "aedbe07ec2403753",
        "collision": "c025576de4e42f78",
        "parts": "40700e9465223e9e:body,cap,label",
        "stiffness": "3da22fb45fca4b15",
        "mass": "f3d1350e53695b41",
        "rest": "a0dbe0c837c993f2",
        "digest": "1902943c5d",
    },
    "juice_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "d5634f8cf910c5e4",
        "collision": "936b26835437a099",
        "parts": "8910f9d25e7a2227:body,cap,label",
        "stiffness": "01d4668d5b3a39d1",
        "mass": "e86e8e6a1bc14f68",
        "rest": "49e3769253fc0a86",
        "digest": "110063c830",
    },
    "milk_jug": {
        "split": "train",
        "category": "bottle",
        "mesh": "53f5fb8ffd3d0fc8",
        "collision": "0bc3a014175f9224",
        "parts": "67ee4a3fefe7d0f4:body,cap,label",
        "stiffness": "2123fd78a7d86b7d",
        "mass": "23721a09bbd46e6f",
        "rest": "49e3769253fc0a86",
        "digest": "dc054cbdf0",
    },
    "sauce_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "3f9aaa0c9073d828",
        "collision": "a3c7f9dd2ee152c8",
        "parts": "d8d41558fb58c16d:body,cap,label",
        "stiffness": "8cd4656ce1632340",
        "mass": "e6e49cfc70e9c111",
        "rest": "49e3769253fc0a86",
        "digest": "65d322a53a",
    },
    "sports_bottle": {
        "split": "train",
        "category": "bottle",
        "mesh": "db79310c30bf669c",
        "collision": "08d52ccb96bbfca4",
        "parts": "e04d11803832e9e5:body,cap,label",
        "stiffness": "897e90ae7f3ef1b1",
        "mass": "e37691ae8c18dfe4",
        "rest": "49e3769253fc0a86",
        "digest": "14d0d6b6d5",
    },
    "tissue_box": {
        "split": "train",
        "category": "box",
        "mesh": "09cf42563d56d624",
        "collision": "ad40d70a53e2b7e7",
        "parts": "f4bccc142b9f95e4:body,label",
        "stiffness": "07c2e52a2d0c260b",
        "mass": "906a49683620090a",
        "rest": "2342e51f5694995f",
        "digest": "e57d7a2f01",
    },
    "tea_box": {
        "split": "train",
        "category": "box",
        "mesh": "a744891f98ab5c0f",
        "collision": "1743149924eed64a",
        "parts": "56223d02fe1a0f11:body,label",
        "stiffness": "db2232142eef4889",
        "mass": "613ace645c1acd49",
        "rest": "a63edde21db95f84",
        "digest": "77fe576845",
    },
    "cracker_box": {
        "split": "train",
        "category": "box",
        "mesh": "b840221e213c586f",
        "collision": "f70a42100ed5331f",
        "parts": "d3670afe3be8e9f8:body,label",
        "stiffness": "09990eba543d0b9e",
        "mass": "896de072c2e40a2c",
        "rest": "c0cfedb239607022",
        "digest": "83006bcd8d",
    },
    "pasta_box": {
        "split": "train",
        "category": "box",
        "mesh": "e31f8fc39d1a99df",
        "collision": "62831e1d255f586b",
        "parts": "d70b7510d749a795:body,label",
        "stiffness": "9124932293146b9d",
        "mass": "7591d5ea54e35f37",
        "rest": "ef73638ae250713d",
        "digest": "a215e44c05",
    },
    "toothpaste_box": {
        "split": "train",
        "category": "box",
        "mesh": "3524b57e4f72f5b9",
        "collision": "fdf951b875109d75",
        "parts": "f9245cd67a1e4b12:body,label",
        "stiffness": "bd916614924f5358",
        "mass": "4c3168cd12b8a268",
        "rest": "8c560ffad6388035",
        "digest": "bce68f3eeb",
    },
    "cookie_tin": {
        "split": "train",
        "category": "box",
        "mesh": "2277a0177dd23d3a",
        "collision": "a60089041d1b7369",
        "parts": "b2aadcc7f75e0d44:body,label",
        "stiffness": "59edaab5959fb008",
        "mass": "9e60fe8c1d66350f",
        "rest": "56f6d4ef93d91aad",
        "digest": "3fc86ecdba",
    },
    "juice_carton": {
        "split": "train",
        "category": "box",
        "mesh": "923ad9cc45290f1e",
        "collision": "ce816df0206b81f7",
        "parts": "b4988a42b2e7edc5:body,label",
        "stiffness": "d303d9bba29b3c4e",
        "mass": "3983af7fdbd79261",
        "rest": "6626ee68a54c7535",
        "digest": "1183469b2b",
    },
    "flask_bottle": {
        "split": "unknown",
        "category": "bottle",
        "mesh": "a9d915bd5f62b90f",
        "collision": "fe45b747a70ffc52",
        "parts": "f674d9518458c496:body,cap,label",
        "stiffness": "b12a15f788077bd8",
        "mass": "02e566a9c1ef295c",
        "rest": "49e3769253fc0a86",
        "digest": "e498676828",
    },
    "lotion_bottle": {
        "split": "unknown",
        "category": "bottle",
        "mesh": "d32458ef2dbeb6f4",
        "collision": "ed46cc47635eaf6a",
        "parts": "537965b80169eab8:body,cap,label",
        "stiffness": "53d1f971c5f88bb3",
        "mass": "68780985f9417cfe",
        "rest": "a0dbe0c837c993f2",
        "digest": "c130d415ab",
    },
    "vitamin_bottle": {
        "split": "unknown",
        "category": "bottle",
        "mesh": "e794a3fadd128d63",
        "collision": "f19bc6249f586d31",
        "parts": "ada647aa4db0619e:body,cap,label",
        "stiffness": "c2ce4cfc57a86758",
        "mass": "ef37aa50398f5d75",
        "rest": "49e3769253fc0a86",
        "digest": "38c5541f3f",
    },
    "big_water_bottle": {
        "split": "unknown",
        "category": "bottle",
        "mesh": "0f56ade5781f81de",
        "collision": "0da11292c9086f7d",
        "parts": "198b2e4d5b21a8e1:body,cap,label",
        "stiffness": "22576f4c5d756e95",
        "mass": "21be68d03e947fff",
        "rest": "49e3769253fc0a86",
        "digest": "9c37e104ee",
    },
    "gift_box": {
        "split": "unknown",
        "category": "box",
        "mesh": "c1237a71f186015e",
        "collision": "ee32a0813b86fd3d",
        "parts": "6a5903ea13858b9e:body,label",
        "stiffness": "7c08d41b025b92ab",
        "mass": "72b131ae2a1fcd26",
        "rest": "500fbb45ad1c6751",
        "digest": "10e64c786b",
    },
    "snack_box": {
        "split": "unknown",
        "category": "box",
        "mesh": "f7fd4a146c6dd30a",
        "collision": "723857d6916dd721",
        "parts": "9131dbe6d68315cc:body,label",
        "stiffness": "c3230a348a242265",
        "mass": "caf5ebddd0acbf1d",
        "rest": "122843d8b57b6a56",
        "digest": "d76c1a0c2c",
    },
    "soap_box": {
        "split": "unknown",
        "category": "box",
        "mesh": "9445ad6aaf58afaa",
        "collision": "4b82a6a507961508",
        "parts": "fad525c5a41a2fab:body,label",
        "stiffness": "079de241c33e40d2",
        "mass": "0ef378d595321213",
        "rest": "241a34823533eb9b",
        "digest": "632025f098",
    },
}

# sha256[:16] over (relative path, bytes) of every file of
#   gentlegrasp generate --backend B --split S --scenes 2 --size 64 --items-per-scene 3
#                        --mode mixed --seed 0
# computed from the pre-YAML code at a378770; the MuJoCo one from 590eb02's code, since review
# 38 D4 relit MuJoCo on purpose (every rgb.png changed) and its dataset.json records the
# lighting's revision (review 40 D2). At a378770 it was 00c06ab75a58ba43 on both CPUs.
DATASETS = {
    ("pybullet", "train"): "78e81b7c63082f9c",
    ("mujoco", "unknown"): "4aa608ac696b0cf6",
}


def _hash(*arrs: np.ndarray) -> str:
    m = hashlib.sha256()
    for a in arrs:
        a = np.ascontiguousarray(a)
        m.update(str(a.dtype).encode())
        m.update(str(a.shape).encode())
        m.update(a.tobytes())
    return m.hexdigest()[:16]


def _points() -> np.ndarray:
    """4000 fixed points in a box around every item (independent of the catalog)."""
    g = np.random.default_rng(12345)
    return np.column_stack(
        [g.uniform(-0.13, 0.13, 4000), g.uniform(-0.13, 0.13, 4000), g.uniform(-0.01, 0.34, 4000)]
    )


def _fingerprint(it: C.Item) -> dict[str, str]:
    P = _points()
    m = it.mesh()
    parts = it.parts()
    mp = it.mass_properties()
    pieces = it.collision_meshes()
    return {
        "split": it.split,
        "category": it.category,
        "mesh": _hash(m.vertices, m.faces),
        "collision": _hash(*[a for p in pieces for a in (p.vertices, p.faces)]),
        "parts": _hash(
            *[a for p in parts for a in (p.mesh.vertices, p.mesh.faces, np.array(p.rgba))]
        )
        + ":"
        + ",".join(p.name for p in parts),
        "stiffness": _hash(it.stiffness_at(P), it.stiffness_at(m.vertices)),
        "mass": _hash(np.array([mp[0]]), mp[1], mp[2]),
        "rest": _hash(*[a for R, w in it.rest_rotations() for a in (R, np.array([w]))]),
        "digest": it.digest(),
    }


@pytest.mark.usefixtures("isolated_catalog")
def test_shipped_names_and_order():
    assert C.item_names() == list(REFERENCE)


@pytest.mark.parametrize("name", list(REFERENCE))
def test_item_pinned(name):
    # a fresh Item (no cached meshes) from the catalog
    assert _fingerprint(C.get_item(name)) == REFERENCE[name]


def _tree_hash(root: Path) -> str:
    m = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file():
            m.update(str(p.relative_to(root)).encode())
            m.update(_pinned_bytes(p, root))
    return m.hexdigest()[:16]


def _pinned_bytes(p: Path, root: Path) -> bytes:
    """A file's bytes; ``dataset.json``'s with the ``item_hashes`` record (review 42 D4,
    newer than the reference commits) taken out and written as the generator writes it
    (``json.dumps(indent=1)``), so that everything else in it stays pinned. The reference
    code's folders have no such key and hash as they are."""
    if p.relative_to(root) != Path("dataset.json"):
        return p.read_bytes()
    info = json.loads(p.read_text())
    if info.pop("item_hashes", None) is None:
        return p.read_bytes()
    return json.dumps(info, indent=1).encode()


@pytest.mark.usefixtures("isolated_catalog")
@pytest.mark.parametrize(("backend", "split"), list(DATASETS))
def test_tiny_dataset_byte_identical(tmp_path, monkeypatch, backend, split):
    from gentlegrasp.dataset import GenerateArgs, generate

    monkeypatch.setenv("GENTLEGRASP_CACHE", str(tmp_path / "cache"))
    args = GenerateArgs(
        backend=backend, split=split, scenes=2, seed=0, size=64, mode="mixed", items_per_scene=3
    )
    generate(args, tmp_path / "ds", workers=1, progress=False)
    stored = {"Intel(R) Xeon(R) Processor": {f"{b} {s}": h for (b, s), h in DATASETS.items()}}
    want = expected({**stored, **DATASETS_BY_CPU}, "catalog datasets", _datasets_made_here)
    assert _tree_hash(tmp_path / "ds") == want[f"{backend} {split}"], "dataset bytes changed"


#: other CPUs' hashes of the same datasets, made with a378770's code on them (``python
#: tests/test_catalog_pinned.py --datasets`` run by :func:`_datasets_made_here`)
DATASETS_BY_CPU: dict[str, dict[str, str]] = {
    "AMD EPYC [avx2 fma avx512f]": {
        "pybullet train": "173f7548a314968a",
        "mujoco unknown": "4aa608ac696b0cf6",
    },
}
#: the code :data:`DATASETS` was computed from (the catalog as Python literals)
REFERENCE_COMMIT = "a378770d8bab81fe741f8ad587e2066f1f6f382d"
#: the code the MuJoCo dataset's hash is computed from (its relighting, see :data:`DATASETS`)
MUJOCO_REFERENCE_COMMIT = "590eb0216ac24f29a8af0c6763680f6503ea5348"
_HERE: dict[str, str] = {}


def _datasets_made_here() -> dict[str, str]:
    """``{"backend split": hash}`` of the datasets the reference commits' code writes here:
    :data:`REFERENCE_COMMIT`'s, and :data:`MUJOCO_REFERENCE_COMMIT`'s for the MuJoCo one."""
    if not _HERE:
        _HERE.update(made_here(REFERENCE_COMMIT, __file__, ["--datasets"]))
        mujoco = made_here(MUJOCO_REFERENCE_COMMIT, __file__, ["--datasets"])
        _HERE.update({k: v for k, v in mujoco.items() if k.startswith("mujoco ")})
    return _HERE


def _datasets(out: Path) -> dict[str, str]:
    from gentlegrasp.dataset import GenerateArgs, generate

    hashes = {}
    for backend, split in DATASETS:
        args = GenerateArgs(
            backend=backend, split=split, scenes=2, seed=0, size=64, mode="mixed", items_per_scene=3
        )
        generate(args, out / f"{backend}_{split}", workers=1, progress=False)
        hashes[f"{backend} {split}"] = _tree_hash(out / f"{backend}_{split}")
    return hashes


if __name__ == "__main__":
    # Print fresh hashes (e.g. the dataset ones after an intended backend change):
    #   PYTHONPATH=core:plugins/... python tests/test_catalog_pinned.py [--datasets]
    # (--datasets: only the datasets' hashes, as JSON; the reference code run by the test)
    import sys

    with tempfile.TemporaryDirectory() as d:
        os.environ["GENTLEGRASP_CACHE"] = os.path.join(d, "cache")
        if "--datasets" not in sys.argv:
            print(json.dumps({n: _fingerprint(C.get_item(n)) for n in C.item_names()}, indent=1))
        hashes = _datasets(Path(d))
        if not write_reference_json(hashes):
            print(json.dumps(hashes, indent=1))
