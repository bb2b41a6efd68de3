"""Distinct colours for configurations shown side by side (figure8's bars, figure6's grasps,
the viewer's "all scorers" picks), for any number of them, without matplotlib.

The first :data:`NAMED` colours have names (for legends written as text); past them each
further colour is the one of a fixed grid of RGB colours farthest (CIELAB distance) from every
colour before it, named by its hex code, so no two of the first 744 colours are
equal and each new one is as far from the others as the grid allows. Before review 29 D6 the
figures cycled 10 / 6 colours and the viewer 8 (9 defined), so configurations shared one.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["NAMED", "distinct_colours", "lab"]

#: (name, RGB 0-255), in the order they are handed out: the strongest hues first, the pale and
#: dark ones (white, black) last, as they stand out least on white paper / a dark scene.
NAMED: tuple[tuple[str, tuple[int, int, int]], ...] = (
    ("red", (255, 40, 40)),
    ("blue", (60, 120, 255)),
    ("yellow", (255, 215, 0)),
    ("magenta", (235, 0, 235)),
    ("cyan", (0, 220, 220)),
    ("orange", (255, 140, 0)),
    ("green", (40, 200, 60)),
    ("violet", (150, 90, 255)),
    ("maroon", (128, 0, 0)),
    ("teal", (0, 128, 128)),
    ("navy", (0, 0, 128)),
    ("olive", (128, 128, 0)),
    ("pink", (255, 160, 200)),
    ("brown", (150, 90, 30)),
    ("lime", (180, 255, 60)),
    ("lavender", (215, 185, 255)),
    ("mint", (160, 255, 200)),
    ("grey", (128, 128, 128)),
    ("white", (245, 245, 245)),
    ("black", (20, 20, 20)),
)


def lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB 0-255 (..., 3) -> CIELAB (D65) (..., 3), for colour distances."""
    c = np.asarray(rgb, np.float64) / 255.0
    c = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    m = np.array(
        [[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]
    )  # fmt: skip
    xyz = c @ m.T / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack(
        [116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])],
        axis=-1,
    )


@functools.lru_cache(maxsize=1)
def _grid() -> np.ndarray:
    """The candidates past :data:`NAMED`: RGB levels 0, 32, ..., 255 per channel (729, less
    the named colours among them)."""
    levels = np.array([0, 32, 64, 96, 128, 160, 192, 224, 255])
    grid = np.stack(np.meshgrid(levels, levels, levels, indexing="ij"), -1).reshape(-1, 3)
    named = {c for _, c in NAMED}
    return grid[[tuple(int(v) for v in g) not in named for g in grid]]


@functools.lru_cache(maxsize=1)
def _sequence() -> tuple[tuple[str, tuple[int, int, int]], ...]:
    """:data:`NAMED`, then every grid colour, each the farthest from all before it."""
    out = list(NAMED)
    grid = _grid()
    glab = lab(grid)
    # each grid colour's distance to the nearest colour handed out so far (-1: handed out)
    near = np.min(
        np.linalg.norm(glab[:, None, :] - lab(np.array([c for _, c in NAMED]))[None], axis=-1),
        axis=1,
    )
    for _ in range(len(grid)):
        i = int(np.argmax(near))
        rgb = tuple(int(v) for v in grid[i])
        out.append(("#{:02x}{:02x}{:02x}".format(*rgb), rgb))  # type: ignore[arg-type]
        near = np.minimum(near, np.linalg.norm(glab - glab[i], axis=-1))
        near[i] = -1.0
    return tuple(out)


def distinct_colours(n: int) -> list[tuple[str, tuple[int, int, int]]]:
    """``n`` (name, RGB 0-255) pairs, one per configuration in order: :data:`NAMED` first, then
    the grid colours farthest from all before them (named ``#rrggbb``); all different for up
    to ``len(NAMED) + len(_grid())`` (744) configurations (past that the sequence starts again). The first
    ``k`` of ``distinct_colours(n)`` are ``distinct_colours(k)``."""
    seq = _sequence()
    return [seq[k % len(seq)] for k in range(max(0, int(n)))]
