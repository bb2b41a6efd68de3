"""``gentlegrasp items add``: turn a mesh file into a catalog item folder (checked, with
precomputed convex collision pieces)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..io import check_input_file, check_replaceable, output_folder
from .catalog import item_from_entry
from .surface import write_obj

__all__ = ["add_mesh_item"]

#: The file that marks an item folder (replaced as a whole by ``--force``).
ITEM_MARKERS = ("item.yaml",)


def add_mesh_item(
    mesh_file: str | Path,
    *,
    name: str,
    hardness: dict[str, Any],
    out_dir: str | Path,
    split: str = "unknown",
    category: str = "other",
    mass: float | None = None,
    density: float | None = None,
    units: str = "m",
    up: str = "z",
    colour: str = "b0bec5",
    title: str = "",
    decomposition: str = "auto",
    force: bool = False,
) -> Path:
    """Check a mesh file and write a catalog folder ``out_dir/name/`` (the mesh copy,
    ``collision_K.obj`` convex pieces in the item frame and ``item.yaml``); returns the folder.

    Every check of :mod:`gentlegrasp.world.mesh` runs first (readable, watertight, size and units,
    graspable, hardness annotation valid); on any error nothing is written. ``force`` replaces an
    existing folder. A ``vertex_map`` in ``hardness`` is relative to the mesh file's folder and is
    copied along. A ``.gltf`` with external buffers is not supported (use ``.glb``).

    Raises:
        ConfigError: naming the file, option and value.
    """
    import yaml

    src = check_input_file(mesh_file, what="mesh file")
    out_root = Path(out_dir)
    dest = out_root / name
    if (dest.exists() or dest.is_symlink()) and not force:
        raise ConfigError(f"{dest}: already exists (use --force to replace it)")
    if src.suffix.lower() == ".gltf":
        raise ConfigError(f"{src}: .gltf files refer to other files; export a .glb instead")
    hardness = dict(hardness)
    paint: Path | None = None
    if isinstance(hardness.get("vertex_map"), str):
        paint = Path(hardness["vertex_map"])
        paint = paint if paint.is_absolute() else src.parent / paint
        hardness["vertex_map"] = paint.name
    # DEST is replaced as a whole: it may hold only what `items add` writes (this time, or the
    # mesh and vertex map the old item.yaml names), and the mesh may not be read from inside it
    owns = [*ITEM_MARKERS, "collision_*.obj", src.name, *([paint.name] if paint else [])]
    owns += _item_files(dest / "item.yaml")
    inputs = [src, paint]
    check_replaceable(
        dest,
        ITEM_MARKERS,
        owns=owns,
        inputs=inputs,
        option="--force",
        choose="another item folder (--out) or item name",
    )
    entry: dict[str, Any] = {
        "name": name,
        "title": title or name.replace("_", " "),
        "category": category,
        "split": split,
        "appearance": {"body": colour.lstrip("#")},
        "geometry": {"type": "mesh", "file": src.name, "units": units, "up": up},
        "hardness": hardness,
    }
    if mass is not None:
        entry["mass"] = mass
    if density is not None:
        entry["density"] = density
    # validate and load from the source location (all checks; nothing written yet)
    entry_src = dict(entry, geometry=dict(entry["geometry"], file=str(src.resolve())))
    if paint is not None:
        entry_src["hardness"] = dict(hardness, vertex_map=str(paint.resolve()))
    if decomposition != "auto":
        entry_src["geometry"]["decomposition"] = decomposition
    item = item_from_entry(entry_src, base_dir=src.parent, source=f"{src}")
    item.check()
    pieces = item.collision_meshes()
    # built next to DEST and swapped in at the end: an error or interrupt leaves DEST as it was
    try:
        with output_folder(dest, markers=ITEM_MARKERS, owns=owns, inputs=inputs) as tmp:
            shutil.copyfile(src, tmp / src.name)
            if paint is not None:
                shutil.copyfile(paint, tmp / paint.name)
            names = []
            for k, p in enumerate(pieces):
                write_obj(tmp / f"collision_{k}.obj", p, name=f"{name}_collision_{k}")
                names.append(f"collision_{k}.obj")
            entry["geometry"]["collision"] = names
            text = (
                f"# {name}: made by `gentlegrasp items add` from {src.name}. "
                "Format: docs/catalog.md\n"
                + yaml.safe_dump(
                    {"format": "gentlegrasp.items/1", "items": [entry]}, sort_keys=False
                )
            )
            (tmp / "item.yaml").write_text(text)
    except OSError as exc:  # writing the new folder failed: the old one (if any) is untouched
        raise ConfigError(
            f"{dest}: cannot write the item folder ({exc.strerror or exc}); nothing was changed"
        ) from None
    return dest


def _item_files(item_yaml: Path) -> list[str]:
    """The file names (no folders) an existing item.yaml written by `items add` names: its
    mesh and vertex map. Nothing when it is missing or unreadable."""
    import yaml

    from ..io import read_text_file

    try:
        doc = yaml.safe_load(read_text_file(item_yaml, what="item file"))
        names = []
        for entry in doc.get("items") or []:
            names.append((entry.get("geometry") or {}).get("file"))
            names.append((entry.get("hardness") or {}).get("vertex_map"))
    except (ConfigError, yaml.YAMLError, AttributeError, TypeError):
        return []
    return [n for n in names if isinstance(n, str) and n and "/" not in n and n != ".."]
