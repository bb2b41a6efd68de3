"""Catalog files (gentlegrasp.items/1): the shipped files are package data and valid; errors
name the file, the key path and the value; the register_items hook, $GENTLEGRASP_ITEMS and the
`gentlegrasp items` / `items add` commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from _catalog_helpers import EXAMPLES, ROOT, example_items, isolated_catalog  # noqa: F401

from gentlegrasp import hookimpl
from gentlegrasp.errors import ConfigError, UserError
from gentlegrasp.plugins import Registry
from gentlegrasp.types import SceneSpec
from gentlegrasp.world import catalog
from gentlegrasp.world.scene import resolve_items

BOTTLE = {
    "name": "test_bottle",
    "split": "train",
    "category": "bottle",
    "mass": 0.5,
    "appearance": {"body": "ffffff", "label": "000000", "label_band": [0.05, 0.1], "cap": "ff0000"},
    "geometry": {
        "type": "bottle",
        "radius": 0.033,
        "body_height": 0.13,
        "shoulder_height": 0.045,
        "neck_radius": 0.0135,
        "neck_height": 0.015,
        "cap_radius": 0.015,
        "cap_height": 0.02,
    },
    "hardness": {"wall": 18, "ribs": [{"z": 0.035, "half_width": 0.004, "hardness": 45}]},
}


def _file(tmp_path: Path, items: list, name: str = "cat.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump({"format": "gentlegrasp.items/1", "items": items}))
    return p


def _error(path: Path) -> str:
    with pytest.raises(ConfigError) as e:
        catalog.load_item_file(path)
    return str(e.value)


def test_shipped_files_are_package_data_and_hold_all_items():
    import tomllib

    files = catalog.builtin_item_files()
    assert all(f.is_file() for f in files)
    names = [it.name for f in files for it in catalog.load_item_file(f)]
    assert names == list(catalog._BUILTIN) and len(names) == 22
    pkg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = pkg["package-data"]["gentlegrasp"]
    core = ROOT / "core" / "gentlegrasp"
    covered = {p for g in globs for p in core.glob(g)}
    assert set(files) <= covered


def test_a_file_entry_equals_the_shipped_values(tmp_path):
    [it] = catalog.load_item_file(_file(tmp_path, [BOTTLE]))
    ref = catalog.get_item("water_bottle")
    # same geometry and hardness parameters as water_bottle -> the same field and mesh shape
    assert it.shape.wall == 18 and it.shape.ribs == ((0.035, 0.004, 45),)
    assert it.shape.radius == ref.shape.radius and it.height == ref.height
    assert it.source == str(tmp_path / "cat.yaml")


@pytest.mark.parametrize(
    ("patch", "expected"),
    [
        (
            {"geometry": {**BOTTLE["geometry"], "radus": 0.03}},
            "items[0] (test_bottle).geometry.radus: unknown key; did you mean 'radius'?",
        ),
        (
            {"hardness": {"wall": 120}},
            "items[0] (test_bottle).hardness.wall: Input should be less than or equal to 100 (got 120)",
        ),
        (
            {"hardness": {"wal": 20}},
            "items[0] (test_bottle).hardness.wal: unknown key; did you mean 'wall'?",
        ),
        ({"mass": "heavy"}, "items[0] (test_bottle).mass: expected a number (got 'heavy')"),
        (
            {"split": "test"},
            "items[0] (test_bottle).split: Input should be 'train' or 'unknown' (got 'test')",
        ),
        (
            {"geometry": {"type": "cone"}},
            "items[0] (test_bottle).geometry.type: expected 'bottle', 'box' or 'mesh', got 'cone'",
        ),
        ({"name": "Big Bottle"}, "items[0] (Big Bottle).name: String should match pattern"),
        (
            {"appearance": {"body": "red"}},
            "items[0] (test_bottle).appearance.body: String should match pattern",
        ),
        (
            {"category": "box"},
            "items[0] (test_bottle): category: a bottle geometry needs category 'bottle'",
        ),
        ({"density": 500}, "items[0] (test_bottle): give exactly one of mass (kg) or density"),
    ],
)
def test_errors_name_file_key_and_value(tmp_path, patch, expected):
    f = _file(tmp_path, [{**BOTTLE, **patch}])
    msg = _error(f)
    assert msg.startswith(f"{f}: ") and expected in msg, msg
    assert "\n" not in msg  # one problem, one line


BOX = {
    "name": "my_box",
    "split": "unknown",
    "category": "box",
    "mass": 0.1,
    "appearance": {"body": "b0bec5", "label": "ffffff", "label_band": [0.05, 0.1]},
    "geometry": {"type": "box", "size": [0.1, 0.05, 0.2]},
    "hardness": {"face": 30},
}


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        (
            {**BOX, "geometry": {"type": "box", "size": [1.0e9, 0.05, 0.2]}},
            "items[0] (my_box).geometry.size[0]: Input should be less than or equal to 0.5 (got 1000000000.0)",
        ),
        (
            {**BOX, "geometry": {"type": "box", "size": [0.001, 0.05, 0.2]}},
            "items[0] (my_box).geometry.size[0]: Input should be greater than or equal to 0.005",
        ),
        (
            {**BOX, "geometry": {"type": "box", "size": [0.1, 0.05, 0.2], "bevel": 0.03}},
            "items[0] (my_box).geometry: bevel: 0.03 m must be smaller than half the shortest side",
        ),
        (
            {**BOX, "mass": 1.0e300},
            "items[0] (my_box).mass: 1e+300 kg is more than the 5 kg the UR5 can carry",
        ),
        (
            {**BOTTLE, "geometry": {**BOTTLE["geometry"], "body_height": 0.45}},
            "items[0] (test_bottle).geometry: the bottle is 0.53 m tall",
        ),
        (
            {**BOTTLE, "geometry": {**BOTTLE["geometry"], "radius": 3.0}},
            "items[0] (test_bottle).geometry.radius: Input should be less than or equal to 0.25",
        ),
        (
            {**BOTTLE, "hardness": {"wall": 18, "falloff": 1.0e9}},
            "items[0] (test_bottle).hardness.falloff: Input should be less than or equal to 0.5",
        ),
    ],
)
def test_item_dimensions_and_mass_have_physical_limits(tmp_path, item, expected):
    """A box of size 1.0e+9 used to crash `run` (ValueError from the mesh sampler) and a mass of
    1.0e+300 was accepted: sides are 5 mm - 0.5 m (as for mesh items), masses at most 5 kg."""
    f = _file(tmp_path, [item])
    msg = _error(f)
    assert msg.startswith(f"{f}: ") and expected in msg, msg


def test_yaml_11_numbers_get_a_hint_and_top_level_keys_a_plain_path(tmp_path):
    f = tmp_path / "e.yaml"
    f.write_text(
        "format: gentlegrasp.items/1\nitems:\n  - {name: my_box, split: unknown, category: box, "
        "mass: 1.0e300, appearance: {body: b0bec5, label: ffffff, label_band: [0.05, 0.1]}, "
        "geometry: {type: box, size: [0.1, 0.05, 0.2]}, hardness: {face: 30}}\n"
    )
    assert _error(f) == (
        f"{f}: items[0] (my_box).mass: expected a number (got '1.0e300'); YAML 1.1 reads "
        "'1.0e300' as text: write the exponent with a dot and a sign, e.g. 1.0e+300"
    )
    f.write_text(f.read_text().replace("1.0e300", "1e-1"))
    assert _error(f).endswith(
        "YAML 1.1 reads '1e-1' as text: write the exponent with a dot and a sign, e.g. 1.0e-1"
    )
    f.write_text(f.read_text().replace("1e-1", "heavy"))
    assert _error(f).endswith("mass: expected a number (got 'heavy')")  # no hint: not a number
    f.write_text("items: []\n")
    assert _error(f) == f"{f}: format: required key is missing"  # was 'FILE:.format'


def test_file_level_errors(tmp_path):
    assert _error(tmp_path / "none.yaml") == f"{tmp_path / 'none.yaml'}: catalog file not found"
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: gentlegrasp.items/1\nitems: [\n")
    assert _error(bad).startswith(f"{bad}: YAML syntax error at line")
    old = tmp_path / "old.yaml"
    old.write_text("format: gentlegrasp.items/0\nitems: []\n")
    assert "format: Input should be 'gentlegrasp.items/1'" in _error(old)
    dup = _file(tmp_path, [BOTTLE, BOTTLE], "dup.yaml")
    assert "items[1] (test_bottle).name: 'test_bottle' is already items[0]" in _error(dup)


#: nine levels of ten aliases each: 678 bytes that expand to 10**9 values
_ALIAS_BOMB = (
    "[&a0 [1,1,1,1,1,1,1,1,1,1]"
    + "".join(f", &a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9))
    + "]"
)


def test_catalog_files_use_the_bounded_loader(tmp_path):
    """A catalog file is read like a pipeline config: alias bombs, duplicate keys and huge files
    are one-line errors (the catalog reader used to expand the bomb: 20-40 s, 1.4-3 GB)."""
    import time

    box = (
        "{name: my_box, category: box, split: unknown, mass: 0.1, appearance: {body: b0bec5}, "
        "geometry: {type: box, size: [0.1, 0.05, 0.2]}, hardness: {face: 30, %s}}"
    )
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(
        f"format: gentlegrasp.items/1\nitems:\n  - {box % ('falloff: ' + _ALIAS_BOMB)}\n"
    )
    t0 = time.perf_counter()
    assert _error(bomb).startswith(f"{bomb}: expands to more than 100000 values through aliases")
    assert time.perf_counter() - t0 < 5
    dup = tmp_path / "dupkey.yaml"
    dup.write_text(f"format: gentlegrasp.items/1\nitems:\n  - {box % 'face: 40'}\n")
    assert _error(dup) == (
        f"{dup}: duplicate key 'face' at line 3 (first given at line 3); each key may appear once"
    )
    big = tmp_path / "big.yaml"
    big.write_text("format: gentlegrasp.items/1\nitems: []\n" + "#" * (5 << 20) + "\n")
    assert "is larger than the 1 MiB allowed for a catalog file" in _error(big)
    folder = tmp_path / "dir.yaml"
    folder.mkdir()
    assert _error(folder) == f"{folder}: is a directory, expected a catalog file"


def test_region_needs_one_selector(tmp_path):
    f = _catalog_mesh(
        tmp_path, "{default: 30, regions: [{hardness: 50, band: [0, 0.01], group: a}]}"
    )
    assert (
        "hardness.regions[0]: a region needs exactly one of band, facing, group, all (got band, group)"
        in _error(f)
    )


def _catalog_mesh(tmp_path, hardness):
    p = tmp_path / "m.yaml"
    p.write_text(
        "format: gentlegrasp.items/1\nitems:\n"
        f"  - {{name: m, split: unknown, category: other, mass: 0.05, appearance: {{body: 'ffffff'}},\n"
        f"     geometry: {{type: mesh, file: {EXAMPLES / 'l_block.obj'}, units: cm}}, hardness: {hardness}}}\n"
    )
    return p


# ---------------------------------------------------------------------------- sources
class _ItemsPlugin:
    def __init__(self, files):
        self.files = files

    @hookimpl
    def register_items(self, register):
        register("examples", lambda: self.files, description="test item set")


@pytest.mark.usefixtures("isolated_catalog")
def test_register_items_hook_adds_a_set_with_its_source():
    reg = Registry().load(defaults=False, entry_points=False)
    rec = reg.register_plugin(_ItemsPlugin([EXAMPLES / "examples.yaml"]), name="myitems")
    assert rec.ok and rec.registered["item_sets"] == ["examples"]
    catalog.reload_items(registry=reg)
    assert catalog.get_item("peanut_toy").source.startswith("plugin myitems: item set 'examples'")
    assert catalog.item_names("unknown")[-3:] == ["soft_ball", "peanut_toy", "foam_l_block"]
    # scene.items and random draws accept them
    spec = SceneSpec(mode="table", items=("peanut_toy",), seed=0)
    import numpy as np

    assert resolve_items(spec, np.random.default_rng(0)) == ("peanut_toy",)


@pytest.mark.usefixtures("isolated_catalog")
def test_a_name_defined_twice_names_both_sources(tmp_path):
    clash = _file(tmp_path, [{**BOTTLE, "name": "water_bottle"}])
    reg = Registry().load(defaults=False, entry_points=False)
    reg.register_plugin(_ItemsPlugin([clash]), name="clashing")
    with pytest.raises(ConfigError) as e:
        catalog.reload_items(registry=reg)
    msg = str(e.value)
    assert "item 'water_bottle' is already defined by gentlegrasp:train.yaml" in msg
    assert msg.startswith("plugin clashing: item set 'examples'")


@pytest.mark.usefixtures("example_items")
def test_environment_variable_and_did_you_mean():
    assert catalog.get_item("soft_ball").source.startswith("$GENTLEGRASP_ITEMS: ")
    with pytest.raises(
        ValueError, match="unknown catalog item 'soft_bal'; did you mean 'soft_ball'"
    ):
        catalog.get_item("soft_bal")


# ---------------------------------------------------------------------------- CLI
def _cli(*args, env_extra=None, tmp):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        str(ROOT / p)
        for p in (
            "core",
            "plugins/stiffness_pix2pix",
            "plugins/grasp_fge",
            "plugins/backend_pybullet",
            "plugins/backend_mujoco",
        )
    )
    env["XDG_DATA_HOME"] = str(tmp / "xdg")
    env["GENTLEGRASP_CACHE"] = str(tmp / "cache")
    env.pop("GENTLEGRASP_ITEMS", None)
    env.update(env_extra or {})
    return subprocess.run(
        [sys.executable, "-m", "gentlegrasp.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_items_json_lists_split_and_source(tmp_path):
    r = _cli("items", "--json", tmp=tmp_path, env_extra={"GENTLEGRASP_ITEMS": str(EXAMPLES)})
    assert r.returncode == 0, r.stderr
    rows = {x["name"]: x for x in json.loads(r.stdout)["items"]}
    assert len(rows) == 25
    assert rows["water_bottle"]["source"] == "gentlegrasp:train.yaml"
    assert rows["soda_bottle"]["split"] == "train" and rows["gift_box"]["split"] == "unknown"
    assert rows["foam_l_block"]["geometry"] == "mesh"
    assert rows["foam_l_block"]["source"] == f"$GENTLEGRASP_ITEMS: {EXAMPLES / 'examples.yaml'}"


def test_items_add_then_use(tmp_path):
    r = _cli(
        "items", "add", str(EXAMPLES / "l_block.obj"), "--name", "my_block", "--units", "cm",
        "--mass", "0.03", "--stiffness", "{default: 22, regions: [{facing: [0, 0, 1], hardness: 35}]}",
        tmp=tmp_path,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    folder = tmp_path / "xdg" / "gentlegrasp" / "items" / "my_block"
    assert (folder / "item.yaml").is_file() and (folder / "l_block.obj").is_file()
    assert len(list(folder.glob("collision_*.obj"))) >= 2  # the L is not convex
    r = _cli("items", "--json", "--split", "unknown", tmp=tmp_path)
    rows = {x["name"]: x for x in json.loads(r.stdout)["items"]}
    assert rows["my_block"]["source"] == f"user: {folder / 'item.yaml'}"
    # a second add of the same name is refused, nothing changed
    r = _cli("items", "add", str(EXAMPLES / "l_block.obj"), "--name", "my_block", "--units", "cm", "--mass", "0.03", "--stiffness", "30", tmp=tmp_path)  # fmt: skip
    assert r.returncode == 2 and "already" in r.stderr and "Traceback" not in r.stderr


def test_items_add_stiffness_uses_the_bounded_loader(tmp_path):
    """--stiffness FILE and inline mappings: alias bombs and duplicate keys are refused."""
    f = tmp_path / "st.yaml"
    f.write_text(f"default: 30\nx: {_ALIAS_BOMB}\n")
    cases = [
        (str(f), f"error: {f}: expands to more than 100000 values through aliases"),
        (
            "{default: 30, x: " + _ALIAS_BOMB + "}",
            "error: --stiffness: expands to more than 100000",
        ),
        ("{default: 30, default: 40}", "error: --stiffness: duplicate key 'default' at line 1"),
        (str(tmp_path), f"error: {tmp_path}: is a directory, expected a --stiffness file"),
    ]
    for stiffness, expected in cases:
        r = _cli(
            "items", "add", str(EXAMPLES / "l_block.obj"), "--name", "blk", "--units", "cm",
            "--mass", "0.03", "--stiffness", stiffness, tmp=tmp_path,
        )  # fmt: skip
        assert r.returncode == 2 and r.stderr.startswith(expected), r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


def test_several_problems_are_one_line_separated_by_semicolons(tmp_path):
    """Review 22 D3: every problem of a catalog file is on the one `error:` line, separated by
    "; " (they used to be joined by "\\n", which the CLI folded into spaces: the next
    problem's "FILE: items[i]" ran on from the previous message)."""
    bad_wall = {**BOTTLE, "hardness": {**BOTTLE["hardness"], "wall": 120}}
    geometry = {k: v for k, v in BOTTLE["geometry"].items() if k != "radius"}
    bad_key = {**BOTTLE, "name": "tea_tin", "geometry": {**geometry, "radus": 0.033, "oval": 7}}
    f = tmp_path / "two.yaml"
    f.write_text(yaml.safe_dump({"format": "gentlegrasp.items/1", "items": [bad_wall, bad_key]}))
    with pytest.raises(ConfigError) as exc:
        catalog.load_item_file(f)
    msg = str(exc.value)
    assert "\n" not in msg
    problems = msg.split(f"; {f}: ")
    assert problems[0].startswith(f"{f}: items[0] (test_bottle).hardness.wall: ")
    assert problems[0].endswith("(got 120)")
    assert [p.split(":")[0] for p in problems[1:]] == [
        f"items[1] (tea_tin).geometry.{key}" for key in ("oval", "radus")
    ], msg  # radius's "required key is missing" is explained by radus (no line of its own)
    r = _cli("items", tmp=tmp_path, env_extra={"GENTLEGRASP_ITEMS": str(f)})
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert f"(got 120); {f}: items[1] (tea_tin).geometry.oval: " in r.stderr
    assert f"(got 7); {f}: items[1] (tea_tin).geometry.radus: unknown key" in r.stderr


_INTERRUPT_IN_TRIMESH_IMPORT = """
import os, signal, sys
class _CtrlC:  # Ctrl-C while trimesh imports its optional parts (inside `except BaseException`)
    def find_spec(self, name, path=None, target=None):
        if name == "trimesh.voxel":
            os.kill(os.getpid(), signal.SIGINT)
        return None
sys.meta_path.insert(0, _CtrlC())
from gentlegrasp.cli import main
main(sys.argv[1:])
"""


def test_items_add_interrupted_in_the_trimesh_import_writes_nothing(tmp_path):
    """trimesh swallows a KeyboardInterrupt raised during its import (the item used to be
    written anyway, exit 0); now the interrupt is delivered once the import ends: exit 130, one
    line, no item folder."""
    script = tmp_path / "interrupt.py"
    script.write_text(_INTERRUPT_IN_TRIMESH_IMPORT)
    out = tmp_path / "cat"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(str(ROOT / p) for p in ("core", "plugins/grasp_fge")),
    }
    env.update(XDG_DATA_HOME=str(tmp_path / "xdg"), GENTLEGRASP_CACHE=str(tmp_path / "cache"))
    env.pop("GENTLEGRASP_ITEMS", None)
    r = subprocess.run(
        [sys.executable, str(script), "items", "add", str(EXAMPLES / "soft_ball.stl"),
         "--units", "mm", "--name", "ball3", "--stiffness", "30", "--mass", "0.1",
         "--decomposition", "hull", "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=120,
    )  # fmt: skip
    assert r.returncode == 130, (r.returncode, r.stdout, r.stderr)
    assert r.stderr.strip() in ("aborted", "interrupted") and "Traceback" not in r.stderr
    assert not out.exists() or not any(out.iterdir())  # no item, no temporary folder


@pytest.mark.parametrize(
    ("out", "expected"),
    [
        ("afile", "error: --out {tmp}/afile: exists and is not a folder"),
        ("afile/sub", "error: --out {tmp}/afile/sub: {tmp}/afile is a file, not a folder"),
        (
            None,
            "error: the user item folder {tmp}/afile/gentlegrasp/items: {tmp}/afile is a file, not a folder",
        ),
    ],
)
def test_items_add_names_a_bad_output_folder(tmp_path, out, expected):
    """A file as --out, a path under a file, or $XDG_DATA_HOME a file: one line, exit 2, before
    the mesh work (they were FileExistsError / NotADirectoryError tracebacks)."""
    (tmp_path / "afile").write_text("keep")
    args = ["--out", str(tmp_path / out)] if out else []
    r = _cli(
        "items", "add", str(EXAMPLES / "soft_ball.stl"), "--units", "mm", "--name", "x3",
        "--stiffness", "30", "--mass", "0.1", *args, tmp=tmp_path,
        env_extra={"XDG_DATA_HOME": str(tmp_path / "afile")},
    )  # fmt: skip
    assert r.returncode == 2 and r.stderr.strip() == expected.format(tmp=tmp_path)
    assert (tmp_path / "afile").read_text() == "keep"


def test_items_add_refuses_a_read_only_folder(tmp_path, unwritable):
    """An unwritable --out (was: PermissionError traceback): one line before the mesh work."""
    for out in (unwritable, unwritable / "a" / "b"):
        r = _cli(
            "items", "add", str(EXAMPLES / "soft_ball.stl"), "--units", "mm", "--name", "x5",
            "--stiffness", "30", "--mass", "0.1", "--out", str(out), tmp=tmp_path,
        )  # fmt: skip
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().startswith(f"error: --out {out}: cannot write in {unwritable} (")
        assert len(r.stderr.strip().splitlines()) == 1


def test_items_add_says_what_a_mesh_path_is(tmp_path):
    fifo = tmp_path / "pipe.stl"
    os.mkfifo(fifo)
    for mesh, expected in [
        (tmp_path, f"error: {tmp_path}: is a directory, expected a mesh file"),
        (fifo, f"error: {fifo}: not a regular file (a device or pipe?), expected a mesh file"),
        (tmp_path / "none.stl", f"error: {tmp_path / 'none.stl'}: mesh file not found"),
    ]:
        r = _cli("items", "add", str(mesh), "--name", "x4", "--stiffness", "30", "--mass", "0.1", tmp=tmp_path)  # fmt: skip
        assert r.returncode == 2 and r.stderr.strip() == expected, r.stderr


@pytest.mark.usefixtures("isolated_catalog")
def test_add_mesh_item_write_errors_are_config_errors(tmp_path, monkeypatch):
    """Writing the item folder fails (here: the disk is full): a ConfigError naming the folder,
    no temporary folder left, and with force the existing item is kept whole."""
    from gentlegrasp.world import mesh_import

    kw = dict(name="ball4", hardness={"default": 30}, units="mm", mass=0.1, decomposition="hull")
    out = tmp_path / "cat"
    first = mesh_import.add_mesh_item(EXAMPLES / "soft_ball.stl", out_dir=out, **kw)
    before = {p.name: p.read_bytes() for p in first.iterdir()}

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mesh_import, "write_obj", full)
    with pytest.raises(ConfigError, match="ball4: cannot write the item folder .No space left"):
        mesh_import.add_mesh_item(EXAMPLES / "soft_ball.stl", out_dir=out, force=True, **kw)
    assert sorted(p.name for p in out.iterdir()) == ["ball4"]
    assert {p.name: p.read_bytes() for p in first.iterdir()} == before
    (tmp_path / "afile").write_text("")
    with pytest.raises(UserError, match="afile .File exists.; choose a writable folder"):
        mesh_import.add_mesh_item(EXAMPLES / "soft_ball.stl", out_dir=tmp_path / "afile", **kw)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--units", "m", "--mass", "0.03", "--stiffness", "30"], "set units: cm"),
        (
            ["--units", "cm", "--mass", "0.03", "--stiffness", "130"],
            "hardness.default: Input should be less than or equal to 100 (got 130.0)",
        ),
        (["--units", "cm", "--stiffness", "30"], "--mass / --density: give exactly one"),
        (["--units", "cm", "--mass", "3", "--stiffness", "30"], "density of"),
        (["--units", "cm", "--mass", "30", "--stiffness", "30"], "30 kg is more than the 5 kg"),
        (
            ["--units", "cm", "--mass", "0.03", "--stiffness", "[1, 2]"],
            "--stiffness: expected a reading 0-100",
        ),
    ],
)
def test_items_add_errors_are_one_line(tmp_path, args, expected):
    r = _cli("items", "add", str(EXAMPLES / "l_block.obj"), "--name", "blk", *args, tmp=tmp_path)
    assert r.returncode == 2, r.stdout
    assert expected in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "xdg" / "gentlegrasp" / "items" / "blk").exists()


@pytest.mark.usefixtures("example_items")
def test_pipeline_config_scene_items_accept_mesh_items_and_name_typos(tmp_path):
    from gentlegrasp.config import validate_config

    reg = Registry().load()
    base = {
        "backend": {"type": "pybullet"},
        "sensor": {"type": "sr305"},
        "estimator": {"type": "ground_truth"},
        "scorer": {"type": "fge"},
    }
    cfg = validate_config(
        {**base, "scene": {"items": ["foam_l_block", "water_bottle"]}}, registry=reg
    )
    assert cfg.scene.items == ["foam_l_block", "water_bottle"]
    with pytest.raises(ConfigError) as e:
        validate_config({**base, "scene": {"items": ["water_bottle", "foam_l_blok"]}}, source="c.yaml", registry=reg)  # fmt: skip
    assert str(e.value).startswith(
        "c.yaml: scene.items: unknown catalog item 'foam_l_blok' (entry 1); "
        "did you mean 'foam_l_block'?"
    )


@pytest.mark.usefixtures("isolated_catalog")
def test_add_mesh_item_copies_mesh_and_painted_map_and_loads_back(tmp_path):
    from gentlegrasp.world.mesh_import import add_mesh_item

    pytest.importorskip("coacd")
    dest = add_mesh_item(
        EXAMPLES / "soft_ball.stl",
        name="ball2",
        hardness={"default": 12, "vertex_map": "soft_ball_paint.txt"},
        out_dir=tmp_path / "cat",
        units="mm",
        density=60,
    )
    assert sorted(p.name for p in dest.iterdir()) == [
        "collision_0.obj",
        "item.yaml",
        "soft_ball.stl",
        "soft_ball_paint.txt",
    ]
    [it] = catalog.load_item_file(dest / "item.yaml")
    ref = catalog.item_from_entry(
        yaml.safe_load((EXAMPLES / "examples.yaml").read_text())["items"][0],
        base_dir=EXAMPLES,
        source="ref",
    )
    assert it.mass == pytest.approx(ref.mass, rel=1e-12)
    pts = it.mesh().vertices
    assert (it.stiffness_at(pts) == ref.stiffness_at(pts)).all()
    assert set(it.stiffness_at(pts)) == {0.1, 0.8}


def test_a_misspelt_key_is_not_also_reported_missing(tmp_path):
    """``radus`` for ``radius``: the unknown key names the one it should be, so its "required
    key is missing" line is not shown too (review 22's note; the pipeline configs already
    merged the two); an unrelated missing key still is."""
    geometry = {k: v for k, v in BOTTLE["geometry"].items() if k not in ("radius", "neck_height")}
    f = _file(tmp_path, [{**BOTTLE, "geometry": {**geometry, "radus": 0.03}}])
    msg = _error(f)
    assert "geometry.radus: unknown key; did you mean 'radius'?" in msg, msg
    assert "geometry.radius: required key is missing" not in msg, msg
    assert "geometry.neck_height: required key is missing" in msg, msg
