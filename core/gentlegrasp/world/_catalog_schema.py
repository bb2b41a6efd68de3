"""The catalog file format ``gentlegrasp.items/1`` (YAML), validated with pydantic.

One file holds a list of items; each item has a name, split, category, mass (or density),
appearance, geometry (procedural ``bottle`` / ``box`` or a ``mesh`` file) and a hardness
annotation (Shore-like durometer readings, 0-100, over named regions). The full description with
examples is docs/catalog.md. Errors name the file, the key path (``items[3] (water_bottle).
geometry.radius``), the value and what is allowed.

Numbers keep their YAML type (``18`` stays an int, ``18.0`` a float): item digests, and so the
mesh cache names, are the same as for the Python literals the shipped items came from.
"""

from __future__ import annotations

import difflib
import re
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictFloat,
    StrictInt,
    StringConstraints,
    ValidationError,
    model_validator,
)

from ..errors import ConfigError

__all__ = [
    "FORMAT",
    "BottleGeometry",
    "BottleHardness",
    "BoxGeometry",
    "BoxHardness",
    "CatalogFile",
    "ItemEntry",
    "MeshGeometry",
    "MeshHardness",
    "Region",
    "validate_catalog_data",
]

FORMAT = "gentlegrasp.items/1"

#: A number as written in YAML (no strings, no booleans).
Num = StrictInt | StrictFloat
Hardness = Annotated[Num, Field(ge=0, le=100)]
Positive = Annotated[Num, Field(gt=0)]
NonNeg = Annotated[Num, Field(ge=0)]
#: Physical limits of a graspable daily item (those of mesh items: each side 5 mm - 0.5 m; a
#: mass the UR5 can carry, density 20-3000 kg/m^3): without them a box of size 1.0e+9 crashed
#: `run` in the mesh sampler and a mass of 1.0e+300 was accepted.
MAX_SIDE = 0.5
MIN_SIDE = 0.005
MAX_MASS = 5.0
Length = Annotated[Num, Field(gt=0, le=MAX_SIDE)]  # m
Radius = Annotated[Num, Field(gt=0, le=MAX_SIDE / 2)]  # m
Side = Annotated[Num, Field(ge=MIN_SIDE, le=MAX_SIDE)]  # m
Small = Annotated[Num, Field(ge=0, le=0.05)]  # m: bevels, fillets
Height = Annotated[Num, Field(ge=-MAX_SIDE, le=2 * MAX_SIDE)]  # m, a z in the item frame
HexColour = Annotated[str, StringConstraints(pattern=r"^#?[0-9a-fA-F]{6}$")]
ItemName = Annotated[str, StringConstraints(pattern=r"^[a-z][a-z0-9_]*$", max_length=64)]


def _carriable(mass: float) -> float:
    if mass > MAX_MASS:
        raise ValueError(
            f"{mass:g} kg is more than the {MAX_MASS:g} kg the UR5 can carry (its payload); "
            "give the item's mass in kg"
        )
    return mass


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ------------------------------------------------------------------------------ geometry
class BottleGeometry(_Strict):
    """A lathe bottle (metres): straight body, shoulder, neck and cap (see BottleShape)."""

    type: Literal["bottle"]
    radius: Radius
    body_height: Length
    shoulder_height: Length
    neck_radius: Radius
    neck_height: Length
    cap_radius: Radius
    cap_height: Length
    oval: Annotated[Num, Field(gt=0, le=1)] = 1.0
    base_fillet: Small = 0.006

    @model_validator(mode="after")
    def _size(self) -> BottleGeometry:
        h = self.body_height + self.shoulder_height + self.neck_height + self.cap_height
        if not MIN_SIDE <= h <= MAX_SIDE:
            raise ValueError(
                f"the bottle is {h:.4g} m tall (body + shoulder + neck + cap heights); "
                f"expected {MIN_SIDE}-{MAX_SIDE} m"
            )
        if not 2 * self.radius >= MIN_SIDE:
            raise ValueError(f"radius: a bottle at least {MIN_SIDE} m across, got {self.radius}")
        return self


class BoxGeometry(_Strict):
    """A cuboid of full ``size`` (x, y, z) m with edges rounded by ``bevel`` m."""

    type: Literal["box"]
    size: tuple[Side, Side, Side]
    bevel: Small = 0.002

    @model_validator(mode="after")
    def _bevel(self) -> BoxGeometry:
        if not self.bevel < min(self.size) / 2:
            raise ValueError(
                f"bevel: {self.bevel} m must be smaller than half the shortest side "
                f"({min(self.size) / 2:.4g} m)"
            )
        return self


class MeshGeometry(_Strict):
    """A triangle mesh file (OBJ / STL / PLY / GLB / GLTF, read with trimesh).

    ``file`` and ``collision`` are relative to the catalog file. The mesh is scaled by
    ``units`` x ``scale`` to metres, turned so that ``up`` becomes +z and placed with the centre
    of its bounding box's bottom face at the item origin. ``collision`` lists convex pieces in
    the item frame (metres, as written by ``gentlegrasp items add``); without it the pieces come
    from ``decomposition``: ``hull`` (the convex hull), ``coacd`` (approximate convex
    decomposition, cached) or ``auto`` (the hull when it adds under 3 % volume, else coacd).
    """

    type: Literal["mesh"]
    file: str
    units: Literal["m", "cm", "mm", "in"] = "m"
    scale: Positive = 1.0
    up: Literal["z", "y", "-y", "x", "-x", "-z"] = "z"
    collision: list[str] | None = None
    decomposition: Literal["auto", "hull", "coacd"] = "auto"
    coacd_threshold: Annotated[Num, Field(ge=0.01, le=1.0)] = 0.05


# ------------------------------------------------------------------------------ hardness
class Rib(_Strict):
    """A stiffening ring of a bottle body at height ``z`` m (Gaussian, ``half_width`` m)."""

    z: Annotated[Num, Field(ge=0, le=MAX_SIDE)]
    half_width: Length
    hardness: Hardness


class BottleHardness(_Strict):
    """Shore-like readings of a bottle's parts (see BottleShape.hardness)."""

    wall: Hardness = 25.0
    flat_soft: Hardness = 0.0
    bottom: Hardness = 75.0
    shoulder: Hardness = 60.0
    neck: Hardness = 85.0
    cap: Hardness = 95.0
    falloff: Length = 0.015
    ribs: list[Rib] = Field(default_factory=list)


class BoxHardness(_Strict):
    """Shore-like readings of a box: face centres, top/bottom centres, edges, corners."""

    face: Hardness = 30.0
    top: Hardness = 35.0
    edge: Hardness = 80.0
    corner: Hardness = 92.0
    falloff: Length = 0.012


class Region(_Strict):
    """One named region of a mesh item with its reading; exactly one selector:

    * ``band: [z_min, z_max]``: a height band (m, item frame, standing upright);
    * ``facing: [x, y, z]`` (+ ``max_angle`` degrees, default 45): surface facing that way
      (e.g. ``[0, 0, 1]`` the top faces, the cap);
    * ``group: NAME``: a named part (vertex group) of the mesh file (a GLB / GLTF mesh or node
      name, an OBJ ``o`` / ``g`` object);
    * ``all: true``: the whole surface.
    """

    hardness: Hardness
    name: str | None = None
    band: tuple[Num, Num] | None = None
    facing: tuple[Num, Num, Num] | None = None
    max_angle: Annotated[Num, Field(gt=0, le=180)] = 45
    group: str | None = None
    all: Literal[True] | None = None

    @model_validator(mode="after")
    def _one_selector(self) -> Region:
        given = [k for k in ("band", "facing", "group", "all") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(
                "a region needs exactly one of band, facing, group, all"
                + (f" (got {', '.join(given)})" if given else "")
            )
        if self.band is not None and not self.band[0] < self.band[1]:
            raise ValueError(f"band: expected [z_min, z_max] with z_min < z_max, got {self.band}")
        if self.facing is not None and not any(self.facing):
            raise ValueError("facing: the direction must not be zero")
        return self


class MeshHardness(_Strict):
    """A mesh item's readings: ``default`` everywhere, then each of ``regions`` in order (a later
    region wins where they overlap), then ``vertex_map`` (a text file, relative to the catalog
    file, with one reading per vertex of the mesh file, in file order; NaN = keep)."""

    default: Hardness
    regions: list[Region] = Field(default_factory=list)
    vertex_map: str | None = None


# ------------------------------------------------------------------------------ item
class AppearanceEntry(_Strict):
    """Colours (hex RRGGBB) of the body, the label band ``label_band`` (z_min, z_max) m and the
    cap; ``groups`` colours named mesh groups of a mesh item. Colours never encode stiffness."""

    body: HexColour
    label: HexColour | None = None
    label_band: tuple[Height, Height] | None = None
    cap: HexColour | None = None
    groups: dict[str, HexColour] = Field(default_factory=dict)


_HARDNESS_MODEL: dict[str, type[BaseModel]] = {
    "bottle": BottleHardness,
    "box": BoxHardness,
    "mesh": MeshHardness,
}


class ItemEntry(_Strict):
    """One item of a catalog file."""

    name: ItemName
    split: Literal["train", "unknown"]
    category: Literal["bottle", "box", "other"]
    title: str = ""
    mass: Annotated[Num, Field(gt=0), AfterValidator(_carriable)] | None = Field(
        default=None, description="kg, at most the UR5's payload"
    )
    density: Annotated[Num, Field(ge=20, le=3000)] | None = Field(
        default=None, description="kg/m^3, mesh items only"
    )
    appearance: AppearanceEntry
    geometry: Annotated[BottleGeometry | BoxGeometry | MeshGeometry, Field(discriminator="type")]
    hardness: dict[str, Any]

    @model_validator(mode="after")
    def _consistent(self) -> ItemEntry:
        kind = self.geometry.type
        if (self.mass is None) == (self.density is None):
            raise ValueError("give exactly one of mass (kg) or density (kg/m^3)")
        if self.density is not None and kind != "mesh":
            raise ValueError(f"density is for mesh items; a {kind} item takes mass (kg)")
        if kind in ("bottle", "box") and self.category != kind:
            raise ValueError(f"category: a {kind} geometry needs category {kind!r}")
        if kind in ("bottle", "box"):
            if self.appearance.label is None or self.appearance.label_band is None:
                raise ValueError(f"appearance: a {kind} item needs label and label_band")
            if kind == "bottle" and self.appearance.cap is None:
                raise ValueError("appearance: a bottle needs a cap colour")
        return self


class CatalogFile(_Strict):
    """A catalog file: ``format: gentlegrasp.items/1`` and its ``items``."""

    format: Literal["gentlegrasp.items/1"]
    items: list[dict[str, Any]]


# ------------------------------------------------------------------------------ errors
def _model_at(model: type[BaseModel], loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The pydantic model that owns the last key of ``loc`` (for did-you-mean)."""
    cur: Any = model
    for key in loc[:-1]:
        if isinstance(key, int) or cur is None:
            continue
        if key in ("bottle", "box", "mesh") and cur is ItemEntry:
            continue
        f = getattr(cur, "model_fields", {}).get(key)
        if f is None:
            if key in ("bottle", "box", "mesh"):
                continue
            return None
        ann = f.annotation
        cur = _first_model(ann)
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def _first_model(ann: Any) -> Any:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for a in getattr(ann, "__args__", ()) or ():
        m = _first_model(a)
        if m is not None:
            return m
    return None


_NUMBER_TAGS = ("int", "float", "constrained-int", "constrained-float")
_UNION_TAGS = ("bottle", "box", "mesh", *_NUMBER_TAGS)


def _format(exc: ValidationError, model: type[BaseModel], where: str) -> str:
    """``where.key.path: message (got VALUE)`` per problem, joined by ``"; "`` (one line: the CLI
    prints one line per error); unknown keys get a did-you-mean."""
    lines: list[str] = []
    seen: set[str] = set()
    errors = exc.errors()
    # per unknown key: the allowed keys and the one it is close to ("radus": "radius"), whose
    # "required key is missing" it explains
    unknown: dict[tuple[Any, ...], tuple[list[str], list[str]]] = {}
    for err in errors:
        loc = tuple(err.get("loc", ()))
        if err["type"] == "extra_forbidden" and loc:
            owner = _model_at(model, loc)
            allowed = list(owner.model_fields) if owner is not None else []
            unknown[loc] = allowed, difflib.get_close_matches(str(loc[-1]), allowed, n=1)
    explained = {(*loc[:-1], c) for loc, (_, close) in unknown.items() for c in close}
    for err in errors:
        loc = tuple(err.get("loc", ()))
        if err["type"] == "missing" and loc in explained:
            continue
        # drop the tags pydantic inserts for unions ("geometry.bottle.radius", "mass.int")
        number = bool(loc) and loc[-1] in _NUMBER_TAGS
        shown = [p for p in loc if p not in _UNION_TAGS]
        path = where
        for p in shown:
            if isinstance(p, int):
                path = f"{path}[{p}]"
            else:  # "FILE: key" at the top level, "FILE: items[0] (x).key" below
                path = f"{path} {p}" if path.endswith(":") else f"{path}.{p}"
        if path in seen:
            continue
        seen.add(path)
        if number and err["type"] in ("int_type", "float_type"):
            lines.append(f"{path}: expected a number (got {err.get('input')!r}){_yaml11(err)}")
            continue
        if err["type"] == "extra_forbidden":
            allowed, close = unknown.get(loc, ([], []))
            hint = f"; did you mean {close[0]!r}?" if close else ""
            lines.append(f"{path}: unknown key{hint} Allowed: {', '.join(allowed)}.")
        elif err["type"] == "missing":
            lines.append(f"{path}: required key is missing")
        elif err["type"] == "union_tag_invalid":
            tag = (err.get("ctx") or {}).get("tag")
            lines.append(f"{path}.type: expected 'bottle', 'box' or 'mesh', got {tag!r}")
        else:
            msg = re.sub(r"^Value error, ", "", err["msg"])
            inp = err.get("input")
            got = "" if isinstance(inp, dict) else f" (got {inp!r})"
            lines.append(f"{path}: {msg}{got}")
    return "; ".join(lines)


def _yaml11(err: Any) -> str:
    """The hint for a number YAML 1.1 read as text: ``1.0e300`` and ``1e5`` need a dot and a
    signed exponent (``1.0e+300``, ``1.0e+5``)."""
    text = err.get("input")
    m = (
        re.fullmatch(r"\s*([-+]?)(\d+)(?:\.(\d*))?[eE]([-+]?)(\d+)\s*", text)
        if isinstance(text, str)
        else None
    )
    if m is None:
        return ""
    sign, whole, frac, esign, exp = m.groups()
    fixed = f"{sign}{whole}.{frac or '0'}e{esign or '+'}{exp}"
    return (
        f"; YAML 1.1 reads {text.strip()!r} as text: write the exponent with a dot and a sign, "
        f"e.g. {fixed}"
    )


def validate_catalog_data(data: Any, *, source: str) -> list[tuple[ItemEntry, BaseModel]]:
    """Validate a parsed catalog file; returns (entry, hardness model) per item.

    Raises:
        ConfigError: one line, ``SOURCE: items[i] (name).key: message (got v)`` per problem,
            the problems separated by ``"; "``.
    """
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: expected a mapping with 'format: {FORMAT}' and 'items', "
            f"got {type(data).__name__}"
        )
    try:
        cat = CatalogFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format(exc, CatalogFile, f"{source}:")) from None
    out: list[tuple[ItemEntry, BaseModel]] = []
    problems: list[str] = []
    for i, raw in enumerate(cat.items):
        label = f"{source}: items[{i}]"
        if isinstance(raw, dict) and isinstance(raw.get("name"), str):
            label += f" ({raw['name']})"
        try:
            entry = ItemEntry.model_validate(raw)
        except ValidationError as exc:
            problems.append(_format(exc, ItemEntry, label))
            continue
        hmodel = _HARDNESS_MODEL[entry.geometry.type]
        try:
            hard = hmodel.model_validate(entry.hardness)
        except ValidationError as exc:
            problems.append(_format(exc, hmodel, f"{label}.hardness"))
            continue
        out.append((entry, hard))
    if problems:
        raise ConfigError("; ".join(problems))
    return out
