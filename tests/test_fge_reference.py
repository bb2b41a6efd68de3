"""FGE / stiffness-FGE against a brute-force reference written from the definitions in docs/fge.md.

The reference loops explicitly over orientations and lattice points (pixels of the rotated
grid); for each it gathers the template cells with the documented integer formula, sums them,
applies the integer Gaussian by another explicit loop, and runs greedy NMS over a fully sorted
list. It shares no code with the package. Scenes are small (boxes, lying cylinders, clutter,
missing pixels) so the loops stay fast.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gentlegrasp import GripperSpec
from gentlegrasp_fge import (
    HandTemplates,
    LevelSpec,
    _engine,
    _lattice,
    contact_collision_images,
    encode_levels,
    evaluate,
    fge_maps,
    quantize_stiffness,
)

# ----------------------------------------------------------------------------- scene generator
SMALL_GRIPPER = GripperSpec(
    max_opening=0.040,
    finger_width=0.012,
    finger_thickness=0.006,
    finger_length=0.03,
    grasp_depth=0.010,
)


def make_scene(
    rng: np.random.Generator,
    H: int,
    W: int,
    kind: str,
    *,
    ppm: float = 300.0,
    table: float = 0.5,
    holes: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) float32 m of boxes / lying cylinders on a table, and a stiffness map.

    ``kind``: "box", "cylinder" or "clutter" (3-4 mixed items). Distances in metres at ``ppm``.
    """
    depth = np.full((H, W), table, np.float64)
    stiff = np.zeros((H, W), np.float64)
    yy, xx = np.mgrid[0:H, 0:W]
    X = (xx - W / 2) / ppm
    Y = (yy - H / 2) / ppm
    n = {"box": 1, "cylinder": 1, "clutter": int(rng.integers(3, 5))}[kind]
    for i in range(n):
        item = kind if kind != "clutter" else ("box", "cylinder")[i % 2]
        cx, cy = rng.uniform(-0.3, 0.3) * W / ppm, rng.uniform(-0.3, 0.3) * H / ppm
        yaw = rng.uniform(0, math.pi)
        u = (X - cx) * math.cos(yaw) + (Y - cy) * math.sin(yaw)
        v = -(X - cx) * math.sin(yaw) + (Y - cy) * math.cos(yaw)
        if item == "box":
            a, b = rng.uniform(0.008, 0.025), rng.uniform(0.004, 0.012)
            top = rng.uniform(0.015, 0.05)
            inside = (np.abs(u) <= a) & (np.abs(v) <= b)
            height = np.where(inside, top, 0.0)
        else:
            r, length = rng.uniform(0.004, 0.010), rng.uniform(0.015, 0.04)
            inside = (np.abs(u) <= length) & (np.abs(v) <= r)
            height = np.where(inside, r + np.sqrt(np.clip(r * r - v * v, 0, None)), 0.0)
        z = table - height
        closer = inside & (z < depth)
        depth[closer] = z[closer]
        # stiffness: an 8-bit gradient along the item's axis (a hard and a soft end)
        s = np.clip(0.5 + 0.5 * u / max(1e-6, np.abs(u[inside]).max()), 0, 1)
        stiff[closer] = np.round(s[closer] * 255) / 255
    if holes:
        depth[rng.random((H, W)) < holes] = np.nan
    return depth.astype(np.float32), stiff.astype(np.float32)


# ----------------------------------------------------------------------------- the reference
def ref_images(
    depth: np.ndarray, tip: float, grasp_depth: float, missing: str = "collision"
) -> tuple[np.ndarray, np.ndarray]:
    """I_t, I_c from the documented depth thresholds, pixel by pixel (docs/fge.md): a surface
    nearer than the fingertip level collides, one nearer than tip level + grasp depth is contact;
    a missing (NaN) pixel is never contact and collides unless ``missing == "free"``. Thresholds
    in float32, like the depth."""
    H, W = depth.shape
    It = np.zeros((H, W), bool)
    Ic = np.zeros((H, W), bool)
    t_c = np.float32(tip - grasp_depth)
    t_f = np.float32(tip)
    for r in range(H):
        for c in range(W):
            z = depth[r, c]
            if math.isnan(z):
                Ic[r, c] = missing == "collision"
            else:
                It[r, c] = z < t_c
                Ic[r, c] = z < t_f
    return It, Ic


def ref_rotation(k: int, K: int) -> tuple[int, int]:
    th = k * math.pi / K
    return round(512 * math.cos(th)), round(512 * math.sin(th))


def ref_source(li: int, lj: int, cq: int, sq: int, H: int, W: int) -> tuple[int, int]:
    X = ((W // 2) << 10) + 2 * (lj * cq - li * sq) + 1 + 512
    Y = ((H // 2) << 10) + 2 * (lj * sq + li * cq) + 1 + 512
    return Y >> 10, X >> 10


def ref_position(li: int, lj: int, cq: int, sq: int, H: int, W: int) -> tuple[float, float]:
    return (H // 2) + (lj * sq + li * cq) / 512 + 2**-10, (W // 2) + (
        lj * cq - li * sq
    ) / 512 + 2**-10


def ref_gauss(sigma: float) -> tuple[list[int], int]:
    R = max(1, math.ceil(3 * sigma))
    e = [math.exp(-(k * k) / (2 * sigma * sigma)) for k in range(-R, R + 1)]
    w0 = math.floor((4095 - (2 * R + 1) / 2) / sum(e))
    w = [round(w0 * v) for v in e]
    while w and w[0] == 0:
        w.pop(0)
        w.pop()
    return w, sum(w) ** 2


def ref_box3(sigma: float) -> tuple[list[int], int]:
    """Three odd boxes wl / wl + 2 whose variances (w^2 - 1) / 12 add up closest to sigma^2."""
    wl = max(1, math.floor(math.sqrt(4 * sigma * sigma + 1)))
    wl -= wl % 2 == 0
    best = None
    for m in range(4):
        widths = [wl] * m + [wl + 2] * (3 - m)
        err = abs(math.sqrt(sum((w * w - 1) / 12 for w in widths)) - sigma)
        if best is None or err < best[0]:
            best = (err, widths)
    k = [1]
    for w in best[1]:
        k = [sum(k[i - j] for j in range(w) if 0 <= i - j < len(k)) for i in range(len(k) + w - 1)]
    return k, sum(k) ** 2


def ref_maps(
    contact,
    collision,
    h,
    g,
    t,
    K,
    *,
    kind="graspability",
    sigma=2.0,
    Sq=None,
    min_contact=1,
    outside_collision=True,
    slip=None,
    smoothing="gaussian",
):
    """Per orientation: dict (li, lj) -> (score or -1, A_t, A_c) over every lattice point that
    samples a pixel inside the image."""
    H, W = contact.shape
    D = math.ceil(math.hypot(H, W) / 2) + 2
    a_idx = np.arange(-g, g + 1)
    b_contact = np.arange(-h, h + 1)
    b_fingers = np.concatenate([np.arange(-h - t, -h), np.arange(h + 1, h + t + 1)])
    area = (2 * h + 1) * (2 * g + 1)
    out = []
    for k in range(K):
        cq, sq = ref_rotation(k, K)

        def gather(img, li, lj, bs, outside_value, cq=cq, sq=sq):
            A, B = np.meshgrid(a_idx, bs, indexing="ij")
            LI, LJ = li + A.ravel(), lj + B.ravel()
            X = ((W // 2) << 10) + 2 * (LJ * cq - LI * sq) + 1 + 512
            Y = ((H // 2) << 10) + 2 * (LJ * sq + LI * cq) + 1 + 512
            r, c = Y >> 10, X >> 10
            ok = (r >= 0) & (r < H) & (c >= 0) & (c < W)
            vals = np.full(r.shape, outside_value, np.int64)
            vals[ok] = img[r[ok], c[ok]]
            return vals

        cells = {}
        for li in range(-D, D + 1):
            for lj in range(-D, D + 1):
                r, c = ref_source(li, lj, cq, sq, H, W)
                if not (0 <= r < H and 0 <= c < W):
                    continue
                it = gather(contact.astype(np.int64), li, lj, b_contact, 0)
                At = int(it.sum())
                Ac = int(
                    gather(
                        collision.astype(np.int64), li, lj, b_fingers, int(outside_collision)
                    ).sum()
                )
                ok = At >= max(1, min_contact) and Ac == 0
                if slip is not None and ok:
                    nc = int(
                        gather(
                            collision.astype(np.int64), li, lj, b_contact, int(outside_collision)
                        ).sum()
                    )
                    ok = (nc - At) <= slip * nc
                extra = None
                if Sq is not None:
                    s = gather(Sq.astype(np.int64), li, lj, b_contact, 0) * it
                    extra = (int(s.sum()), int((s > 0).sum()))
                cells[(li, lj)] = [ok, At, Ac, extra]
        scores = {}
        if kind == "graspability":
            w, norm = ref_gauss(sigma) if smoothing == "gaussian" else ref_box3(sigma)
            R = len(w) // 2
            for (li, lj), (ok, At, Ac, _) in cells.items():
                if not ok:
                    scores[(li, lj)] = (-1.0, At, Ac)
                    continue
                G = 0
                for u in range(-R, R + 1):
                    for v in range(-R, R + 1):
                        q = cells.get((li + u, lj + v))
                        if q is not None and q[0]:
                            G += w[u + R] * w[v + R]
                scores[(li, lj)] = (G / norm, At, Ac)
        else:
            for (li, lj), (ok, At, Ac, (ssum, cnt)) in cells.items():
                if not ok:
                    sc = -1.0
                elif kind == "g_st":
                    sc = ssum / (65535 * area)
                else:
                    sc = ssum / (65535 * cnt) if cnt else 0.0
                scores[(li, lj)] = (sc, At, Ac)
        out.append(scores)
    return out


def ref_peaks(levels_maps, K, H, W, top_k, r_px):
    """Greedy NMS over all valid candidates of all levels, fully sorted by the documented key."""
    cands = []
    for level, maps in enumerate(levels_maps):
        for k, scores in enumerate(maps):
            for (li, lj), (sc, _, _) in scores.items():
                if sc >= 0:
                    cands.append((-sc, level, k, li, lj))
    cands.sort()
    picks = []
    for neg, level, k, li, lj in cands:
        if len(picks) == top_k:
            break
        y, x = ref_position(li, lj, *ref_rotation(k, K), H, W)
        if r_px == 0 or all((y - py) ** 2 + (x - px) ** 2 >= r_px * r_px for *_, py, px in picks):
            picks.append((-neg, level, k, li, lj, y, x))
    return picks


def _levels_and_refs(
    depth, stiff, K, specs, *, kind, min_contact, slip, smoothing, outside=True
) -> tuple[list, list, list, list]:
    """Per height ``(tip, h, g, t, sigma)`` of ``specs``: the package's contact / collision
    images and level spec, and the reference's maps from its own images (``ref_images``)."""
    Sq = np.rint(stiff.astype(np.float64) * 65535).astype(np.int64)
    contacts, collisions, levels, refs = [], [], [], []
    for tip, h, g, t, sig in specs:
        pt, pc = contact_collision_images(depth, tip, grasp_depth=0.004)
        contacts.append(pt)
        collisions.append(pc)
        It, Ic = ref_images(depth, tip, 0.004)
        T = HandTemplates(h, g, t, K, px_per_m=300.0, opening=(2 * h + 1) / 300.0)
        levels.append(LevelSpec(T, min_contact_px=min_contact, sigma_px=sig, smoothing=smoothing))
        refs.append(
            ref_maps(
                It,
                Ic,
                h,
                g,
                t,
                K,
                kind=kind,
                sigma=sig,
                Sq=Sq,
                min_contact=min_contact,
                outside_collision=outside,
                slip=slip,
                smoothing=smoothing,
            )
        )
    return contacts, collisions, levels, refs


# ----------------------------------------------------------------------------- tests
CASES = [
    # kind, scene, H, W, K, (h, g, t), sigma, holes, outside
    ("graspability", "box", 30, 34, 6, (6, 1, 1), 1.5, 0.0, "collision"),
    ("graspability", "cylinder", 32, 28, 8, (7, 1, 2), 2.0, 0.0, "free"),
    ("graspability", "clutter", 34, 34, 4, (7, 2, 1), 1.2, 0.03, "collision"),
    ("box3", "box", 32, 30, 6, (6, 1, 1), 2.3, 0.0, "collision"),
    ("box3", "clutter", 34, 34, 5, (7, 2, 1), 1.7, 0.02, "free"),
    ("g_st", "box", 30, 30, 6, (6, 1, 1), 1.0, 0.0, "collision"),
    ("g_st", "clutter", 32, 34, 5, (7, 1, 2), 1.0, 0.02, "free"),
    ("mean_stiffness", "cylinder", 30, 32, 6, (6, 2, 1), 1.0, 0.0, "collision"),
    ("mean_stiffness", "clutter", 34, 30, 4, (7, 1, 1), 1.0, 0.03, "collision"),
]


@pytest.mark.parametrize("missing", ["collision", "free"])
def test_images_match_the_thresholds(missing):
    """I_t / I_c against the pixel loop, on a lying cylinder with 5 % missing pixels and a tip
    level that puts some of its (curved) surface in each class."""
    depth, _ = make_scene(np.random.default_rng(2), 30, 36, "cylinder", holes=0.05)
    top = float(np.nanmin(depth))
    It, Ic = contact_collision_images(depth, top + 0.008, grasp_depth=0.004, missing=missing)
    rt, rc = ref_images(depth, top + 0.008, 0.004, missing)
    assert rt.any() and (rc & ~rt & ~np.isnan(depth)).any()
    np.testing.assert_array_equal(It, rt)
    np.testing.assert_array_equal(Ic, rc)


@pytest.mark.parametrize("case", CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_maps_and_best_match_bruteforce(case):
    kind, scene, H, W, K, (h, g, t), sigma, holes, outside = case
    smoothing = "box3" if kind == "box3" else "gaussian"
    kind = "graspability" if kind == "box3" else kind
    rng = np.random.default_rng(CASES.index(case) + 7)
    depth, stiff = make_scene(rng, H, W, scene, holes=holes)
    top = float(np.nanmin(depth))
    tip = min(top + 0.4 * (0.5 - top) + 0.004, 0.5 - 0.002)
    # the package makes its images from the depth; the reference builds its own
    pt, pc = contact_collision_images(depth, tip, grasp_depth=0.004, missing=outside)
    It, Ic = ref_images(depth, tip, 0.004, outside)
    assert It.any()
    assert np.isnan(depth).any() == (holes > 0)
    T = HandTemplates(h, g, t, K, px_per_m=300.0, opening=(2 * h + 1) / 300.0)
    res = fge_maps(
        pt,
        pc,
        T,
        stiffness=stiff if kind != "graspability" else None,
        score=kind,
        sigma_px=sigma,
        outside=outside,
        smoothing=smoothing,
    )
    Sq = np.rint(stiff.astype(np.float64) * 65535).astype(np.int64)
    ref = ref_maps(
        It,
        Ic,
        h,
        g,
        t,
        K,
        kind=kind,
        sigma=sigma,
        Sq=Sq if kind != "graspability" else None,
        outside_collision=outside == "collision",
        smoothing=smoothing,
    )
    n_valid = 0
    for k in range(K):
        m = res.map(k)
        for (li, lj), (sc, At, Ac) in ref[k].items():
            i, j = li - m.li0, lj - m.lj0
            inside = 0 <= i < m.score.shape[0] and 0 <= j < m.score.shape[1]
            if not inside:
                assert sc < 0 and At == 0, "a valid lattice point fell outside the evaluated region"
                continue
            assert m.contact[i, j] == At
            assert m.collision[i, j] == Ac
            assert m.score[i, j] == pytest.approx(sc, abs=1e-12), (k, li, lj)
            n_valid += sc >= 0
    assert n_valid > 20, n_valid
    best = ref_peaks([ref], K, H, W, 1, 0.0)[0]
    got = res.best()
    assert (got.level, got.angle_index, got.li, got.lj) == best[1:5]
    assert abs(got.score - best[0]) < 1e-6


@pytest.mark.parametrize("kind", ["graspability", "box3", "mean_stiffness", "g_st_uniform"])
def test_clutter_levels_topk_nms_match_bruteforce(kind, monkeypatch):
    """Several heights in one evaluation + top-k with NMS, against the reference (with plateaus
    of exactly tied scores in the uniform-stiffness case)."""
    rng = np.random.default_rng(
        ["graspability", "box3", "mean_stiffness", "g_st_uniform"].index(kind) + 3
    )
    smoothing = "box3" if kind == "box3" else "gaussian"
    uniform = kind == "g_st_uniform"
    kind = {"box3": "graspability", "g_st_uniform": "g_st"}.get(kind, kind)
    H, W, K = 34, 36, 4
    depth, stiff = make_scene(rng, H, W, "clutter", holes=0.01)
    if uniform:
        stiff = np.where(stiff > 0, np.float32(0.6), np.float32(0)).astype(np.float32)
    top = float(np.nanmin(depth))
    tips = [min(top + 0.008 + 0.003 * i, 0.498) for i in range(3)]
    specs = [(6, 1, 1, 1.2), (7, 1, 1, 1.5), (7, 2, 2, 1.5)]
    contacts, collisions, levels, refs = _levels_and_refs(
        depth,
        stiff,
        K,
        [(tip, *spec) for tip, spec in zip(tips, specs, strict=True)],
        kind=kind,
        min_contact=2,
        slip=0.6 if kind == "mean_stiffness" else None,
        smoothing=smoothing,
    )
    # bound_min 0: exercise the per-map top-k bound (used on large maps) on these small maps too
    for bound_min, top_k, r in [
        (b, k, r) for b in (10**9, 0) for k, r in ((5, 3.0), (8, 0.0), (3, 7.5))
    ]:
        monkeypatch.setattr(_engine, "_BOUND_MIN_SIZE", bound_min)
        peaks, _ = evaluate(
            encode_levels(contacts, collisions),
            levels,
            kind=kind,
            stiffness_q=quantize_stiffness(stiff),
            slip_max_ratio=0.6 if kind == "mean_stiffness" else None,
            top_k=top_k,
            nms_radius_px=r,
        )
        want = ref_peaks(refs, K, H, W, top_k, r)
        assert len(peaks) == len(want) > 0
        for p, w in zip(peaks, want, strict=True):
            assert (p.level, p.angle_index, p.li, p.lj) == w[1:5]
            assert abs(p.score - w[0]) < 1e-6
            assert (p.y, p.x) == (w[5], w[6])
        for i, p in enumerate(peaks):  # distinct
            for q in peaks[:i]:
                assert math.hypot(p.y - q.y, p.x - q.x) >= r


SLIP_BOUNDARY = [
    # r, n_c, A_t, kept: the rule keeps n_c - A_t <= r n_c (docs/fge.md, §5.2)
    (0.5, 5, 2, False),  # r n_c = 2.5: n_c - A_t = 3 = ceil(r n_c) > 2.5
    (0.5, 5, 3, True),  # 2 = floor(r n_c)
    (0.6, 4, 1, False),  # r n_c = 2.4: 3 = ceil(r n_c)
    (0.6, 4, 2, True),
    (0.5, 6, 3, True),  # r n_c = 3, whole: n_c - A_t = 3 = r n_c is kept
    (0.5, 6, 2, False),  # 4 > 3
]


@pytest.mark.parametrize("r, n_c, A_t, kept", SLIP_BOUNDARY)
def test_slip_filter_boundary(r, n_c, A_t, kept):
    """§5.2's slippage filter at its boundary, on a hand-built pair of images (one orientation,
    lattice = pixels, a 3 x 5 contact template with its centre on the image centre): ``n_c``
    collision cells inside the template, ``A_t`` of them contact, the fingers free. The grasp at
    the centre is kept exactly when ``n_c - A_t <= r n_c``; every other lattice point agrees
    with the brute-force reference."""
    H, W, h, g, t = 15, 21, 2, 1, 1
    Ic = np.zeros((H, W), bool)
    It = np.zeros((H, W), bool)
    cells = [(0, b) for b in range(-2, 3)] + [(1, 0)]  # row 0 of the template, then one below
    for a, b in cells[:n_c]:
        Ic[H // 2 + a, W // 2 + b] = True
    for a, b in cells[:A_t]:
        It[H // 2 + a, W // 2 + b] = True
    T = HandTemplates(h, g, t, 1, px_per_m=300.0, opening=(2 * h + 1) / 300.0)
    m = fge_maps(It, Ic, T, slip_max_ratio=r, sigma_px=1.0, smoothing="gaussian").map(0)
    i, j = -m.li0, -m.lj0  # lattice point (0, 0) samples pixel (H // 2, W // 2)
    assert (int(m.contact[i, j]), int(m.collision[i, j])) == (A_t, 0)
    assert (m.score[i, j] >= 0) == kept
    ref = ref_maps(It, Ic, h, g, t, 1, sigma=1.0, slip=r, smoothing="gaussian")[0]
    assert (ref[(0, 0)][0] >= 0) == kept
    n_rows, n_cols = m.score.shape
    for (li, lj), (sc, _, _) in ref.items():
        a, b = li - m.li0, lj - m.lj0
        inside = 0 <= a < n_rows and 0 <= b < n_cols
        assert (inside and m.score[a, b] >= 0) == (sc >= 0), (li, lj)
        if sc >= 0:
            assert m.score[a, b] == pytest.approx(sc, abs=1e-9)


def test_warp_fallback_is_identical(monkeypatch):
    """The cv2.remap fallback samples exactly the same pixels as the warpAffine fast path."""
    rng = np.random.default_rng(11)
    src = rng.integers(0, 65535, (41, 57)).astype(np.uint16)
    assert _lattice._warp_affine_is_exact()
    for k in range(7):
        cq, sq = _lattice.quantized_rotation(k * math.pi / 7)
        a = _lattice.warp_to_lattice(src, cq, sq, -40, -35, 80, 90, 7)
        monkeypatch.setattr(_lattice, "_FORCE_REMAP", True)
        b = _lattice.warp_to_lattice(src, cq, sq, -40, -35, 80, 90, 7)
        monkeypatch.setattr(_lattice, "_FORCE_REMAP", False)
        assert np.array_equal(a, b)
        li, lj = np.meshgrid(np.arange(-40, 40), np.arange(-35, 55), indexing="ij")
        for i, j in [(0, 0), (13, 77), (79, 89), (40, 45)]:
            r, c = ref_source(int(li[i, j]), int(lj[i, j]), cq, sq, 41, 57)
            assert a[i, j] == (src[r, c] if 0 <= r < 41 and 0 <= c < 57 else 7)


@pytest.mark.parametrize(
    "kind,which,n",
    [
        ("graspability", "all", 9),
        ("mean_stiffness", "all", 9),
        ("graspability", "last2", 9),
        ("graspability", "every5", 30),
        ("g_st", "every5", 30),
        ("graspability", "last2", 30),
        ("mean_stiffness", "last2", 30),
    ],
)
def test_many_levels_and_threads_match_bruteforce(kind, which, n):
    """``n`` heights (9: more than one uint16 code plane holds; 30: five planes, more than one
    ``cv2.warpAffine`` takes, so warped as a group of 4 and one of a single plane) in one
    evaluation, on 1 and 2 threads, against the reference: same peaks, same order. ``which``
    levels have contact: all; the last 2 (every peak from the last code plane: with 30, the
    single-plane group); every 5th (levels 4, 9, ..., 29: every plane of both groups)."""
    rng = np.random.default_rng((29 if kind == "graspability" else 31) + n)
    H, W, K = 24, 26, 3
    depth, stiff = make_scene(rng, H, W, "clutter", holes=0.01)
    top = float(np.nanmin(depth))
    step = 0.002 * 9 / n
    tips = [min(top + 0.006 + step * i, 0.499) for i in range(n)]
    contacts, collisions, levels, refs = [], [], [], []
    Sq = np.rint(stiff.astype(np.float64) * 65535).astype(np.int64)
    slip = 0.6 if kind == "mean_stiffness" else None
    for i, tip in enumerate(tips):
        h, g, t, sig = 4 + i % 2, 1, 1 + i % 2, 1.3
        pt, pc = contact_collision_images(depth, tip, grasp_depth=0.004)
        It, Ic = ref_images(depth, tip, 0.004)
        if (which == "last2" and i < n - 2) or (which == "every5" and i % 5 != 4):
            pt, It = np.zeros_like(pt), np.zeros_like(It)
        contacts.append(pt)
        collisions.append(pc)
        T = HandTemplates(h, g, t, K, px_per_m=300.0, opening=(2 * h + 1) / 300.0)
        levels.append(LevelSpec(T, min_contact_px=2, sigma_px=sig))
        if not It.any():  # no contact cell at this height: no grasp (A_t = 0), nothing to score
            refs.append([{} for _ in range(K)])
            continue
        refs.append(
            ref_maps(
                It, Ic, h, g, t, K, kind=kind, sigma=sig, Sq=Sq, min_contact=2, slip=slip,
                smoothing="gaussian",
            )
        )  # fmt: skip
    codes = encode_levels(contacts, collisions)
    assert codes.shape == (H, W, -(-n // 7)) and codes.dtype == np.uint16
    want = ref_peaks(refs, K, H, W, 6, 2.5)
    assert len(want) > 0 and (which != "last2" or min(w[1] for w in want) >= n - 2)
    for threads in (1, 2):
        peaks, _ = evaluate(
            codes,
            levels,
            kind=kind,
            stiffness_q=quantize_stiffness(stiff),
            slip_max_ratio=slip,
            top_k=6,
            nms_radius_px=2.5,
            threads=threads,
        )
        assert len(peaks) == len(want)
        for p, w in zip(peaks, want, strict=True):
            assert (p.level, p.angle_index, p.li, p.lj) == w[1:5]
            assert abs(p.score - w[0]) < 1e-6


@pytest.mark.parametrize("kind", ["graspability", "g_st"])
def test_centre_mask_matches_filtered_bruteforce(kind):
    """A grasp-centre mask (region of interest) keeps the maps and drops the candidates whose
    lattice point samples a pixel outside it: the reference's candidates filtered the same way."""
    rng = np.random.default_rng(41 if kind == "graspability" else 43)
    H, W, K = 32, 34, 5
    depth, stiff = make_scene(rng, H, W, "clutter")
    tip = float(np.nanmin(depth)) + 0.008
    h, g, t, sig = 6, 1, 1, 1.5
    pt, pc = contact_collision_images(depth, tip, grasp_depth=0.004)
    It, Ic = ref_images(depth, tip, 0.004)
    Sq = np.rint(stiff.astype(np.float64) * 65535).astype(np.int64)
    ref = ref_maps(It, Ic, h, g, t, K, kind=kind, sigma=sig, Sq=Sq, min_contact=2, slip=None)
    T = HandTemplates(h, g, t, K, px_per_m=300.0, opening=(2 * h + 1) / 300.0)
    level = LevelSpec(T, min_contact_px=2, sigma_px=sig)
    free = ref_peaks([ref], K, H, W, 1, 0.0)[0]
    # a region of interest that leaves out the unrestricted best grasp's pixel
    r, c = ref_source(free[3], free[4], *ref_rotation(free[2], K), H, W)
    mask = np.zeros((H, W), bool)
    mask[:, : W // 2] = True
    if mask[r, c]:
        mask = ~mask
    filtered = []
    for k, scores in enumerate(ref):
        cq, sq = ref_rotation(k, K)
        kept = {}
        for (li, lj), v in scores.items():
            rr, cc = ref_source(li, lj, cq, sq, H, W)
            inside = 0 <= rr < H and 0 <= cc < W and mask[rr, cc]
            kept[(li, lj)] = v if inside else (-1.0, *v[1:])
        filtered.append(kept)
    want = ref_peaks([filtered], K, H, W, 4, 3.0)
    assert want and (want[0][1:5] != free[1:5])
    peaks, _ = evaluate(
        encode_levels([pt], [pc]),
        [level],
        kind=kind,
        stiffness_q=quantize_stiffness(stiff),
        top_k=4,
        nms_radius_px=3.0,
        centres=mask,
    )
    assert [(p.level, p.angle_index, p.li, p.lj) for p in peaks] == [w[1:5] for w in want]
    for p, w in zip(peaks, want, strict=True):
        assert abs(p.score - w[0]) < 1e-6 and mask[p.row, p.col]


# ------------------------------------------------------------------ the pruned top-k evaluation
def _pruning_scene(seed: int, uniform: bool = False, n_levels: int = 3, reverse: bool = False):
    """A 96 x 104 table with 5-7 items, ``n_levels`` heights with slightly different templates
    (``uniform``: every item has stiffness 0.6, so G_st's bound is tight; ``reverse``: the
    heights from the lowest up, so the collision images are not nested)."""
    rng = np.random.default_rng(seed)
    H, W, K = 96, 104, 8
    depth, stiff = make_scene(rng, H, W, "clutter", ppm=900.0, holes=0.005)
    for _ in range(3):  # more items than make_scene's clutter
        d2, s2 = make_scene(rng, H, W, "box", ppm=900.0)
        closer = d2 < depth
        depth[closer], stiff[closer] = d2[closer], s2[closer]
    if uniform:
        stiff = np.where(stiff > 0, np.float32(0.6), np.float32(0))
    top = float(np.nanmin(depth))
    contacts, collisions, levels = [], [], []
    specs = [(9, 2, 2, 3.0), (10, 2, 2, 3.2), (10, 3, 2, 3.4), (11, 3, 2, 3.4), (11, 3, 3, 3.6)]
    for i, (h, g, t, sig) in enumerate(specs[:n_levels]):
        tip = min(top + 0.012 + 0.004 * (n_levels - 1 - i if reverse else i), 0.497)
        pt, pc = contact_collision_images(depth, tip, grasp_depth=0.006)
        contacts.append(pt)
        collisions.append(pc)
        T = HandTemplates(h, g, t, K, px_per_m=900.0, opening=(2 * h + 1) / 900.0)
        levels.append(LevelSpec(T, min_contact_px=4, sigma_px=sig, smoothing="gaussian"))
    return encode_levels(contacts, collisions), levels, quantize_stiffness(stiff)


def _nms_over_maps(maps, K: int, H: int, W: int, top_k: int, r_px: float) -> list[tuple]:
    """Greedy NMS written here (not the engine's): every valid point (score >= 0) of every
    map, ranked by the documented key (score descending; then lower level, orientation,
    lattice row, column), taken in turn unless closer than ``r_px`` to a pick, at the image
    position :func:`ref_position` gives. (level, orientation, li, lj, score) per pick."""
    cols = {k: [] for k in ("score", "level", "k", "li", "lj")}
    for m in maps:
        ii, jj = np.nonzero(m.score >= 0)
        cols["score"].append(m.score[ii, jj])
        cols["level"].append(np.full(ii.size, m.level))
        cols["k"].append(np.full(ii.size, m.angle_index))
        cols["li"].append(ii + m.li0)
        cols["lj"].append(jj + m.lj0)
    c = {k: np.concatenate(v) for k, v in cols.items()}
    order = np.lexsort((c["lj"], c["li"], c["k"], c["level"], -c["score"]))
    picks: list[tuple] = []
    for n in order:
        if len(picks) == top_k:
            break
        li, lj, k = int(c["li"][n]), int(c["lj"][n]), int(c["k"][n])
        y, x = ref_position(li, lj, *ref_rotation(k, K), H, W)
        if all((y - py) ** 2 + (x - px) ** 2 >= r_px * r_px for *_, py, px in picks):
            picks.append((int(c["level"][n]), k, li, lj, float(c["score"][n]), y, x))
    return [p[:5] for p in picks]


KINDS = ["graspability", "box3", "g_st", "g_st_uniform", "mean_stiffness"]
# (kind, heights, reversed): 5 heights take uint16 codes, reversed ones are not nested
PRUNE_CASES = [(k, 3, False) for k in KINDS] + [
    ("graspability", 5, False),
    ("mean_stiffness", 5, False),
    ("box3", 4, True),
    ("g_st", 3, True),
]


@pytest.mark.parametrize("kind,n_levels,reverse", PRUNE_CASES)
def test_pruned_topk_equals_every_point_scored(kind, n_levels, reverse):
    """The two-phase evaluation (bounds, maps in bound order, early stop) returns exactly the
    greedy NMS over every valid point of every map (the full maps, which the brute-force tests
    above pin), on 1 and 2 threads, with and without NMS radius and with the slippage filter;
    and it does skip maps and points (else these scenes would not test the pruning)."""
    codes, levels, sq = _pruning_scene(
        5 + KINDS.index(kind) + n_levels, kind == "g_st_uniform", n_levels, reverse
    )
    assert codes.dtype == (np.uint8 if n_levels <= 3 else np.uint16)
    if kind == "box3":
        levels = [LevelSpec(lv.templates, lv.min_contact_px, lv.sigma_px, "box3") for lv in levels]
    kind = {"box3": "graspability", "g_st_uniform": "g_st"}.get(kind, kind)
    slip = 0.6 if kind == "mean_stiffness" else None
    H, W = codes.shape[:2]
    pruned = 0
    for top_k, r in ((5, 6.0), (3, 0.0), (12, 9.0)):
        common = dict(kind=kind, stiffness_q=sq, slip_max_ratio=slip, top_k=top_k, nms_radius_px=r)
        full, maps = evaluate(codes, levels, keep_maps=True, **common)
        assert len(maps) == n_levels * 8
        # the reference: this test's own greedy NMS over every valid point of the full maps
        want = _nms_over_maps(maps, 8, H, W, top_k, r)
        assert len(want) == top_k
        assert [(p.level, p.angle_index, p.li, p.lj, p.score) for p in full] == want
        n_points = sum(int((m.score >= 0).sum()) for m in maps)
        for threads in (1, 2):
            stats: dict = {}
            got, _ = evaluate(codes, levels, threads=threads, stats=stats, **common)
            assert [(p.level, p.angle_index, p.li, p.lj, p.score) for p in got] == want
            assert stats["exact_points"] <= n_points
            pruned += stats["exact"] < stats["maps"] or stats["exact_points"] < n_points
    if kind != "mean_stiffness":  # its bound (the largest stiffness) is never reached here
        assert pruned >= 4, "the pruning never skipped anything on these scenes"


def _blobs_and_exact_smoothing(rng, shape, smoothing, sigma, *, last_corner=False):
    """A 0/1 image of blobs and scattered points (``last_corner``: also its last pixel), the
    documented smoothing kernel, the points and the smoothing at each by direct 2-D correlation
    with that kernel: ``C, w, ys, xs, exact``."""
    C = np.zeros(shape, np.int64)
    for _ in range(9):  # blobs and scattered points
        y, x = rng.integers(0, shape[0] - 10), rng.integers(0, shape[1] - 10)
        C[y : y + rng.integers(1, 12), x : x + rng.integers(1, 12)] = 1
    C[rng.random(C.shape) < 0.01] = 1
    if last_corner:
        C[-1, -1] = 1  # a point in the last, partial block
    w, _ = ref_gauss(sigma) if smoothing == "gaussian" else ref_box3(sigma)
    R = len(w) // 2
    ys, xs = np.nonzero(C)
    Cp = np.pad(C, R)
    K2 = np.outer(w, w)
    exact = np.array(
        [(Cp[y : y + 2 * R + 1, x : x + 2 * R + 1] * K2).sum() for y, x in zip(ys, xs, strict=True)]
    )
    return C, w, ys, xs, exact


@pytest.mark.parametrize(
    "smoothing,sigma,s", [("gaussian", 2.5, 2), ("box3", 4.0, 3), ("box3", 9.0, 5)]
)
def test_count_bound_is_an_upper_bound(smoothing, sigma, s):
    """The block-count bound is at least the smoothing at every point (computed here by a
    direct 2-D correlation with the documented kernel) and not far above it."""
    C, w, ys, xs, exact = _blobs_and_exact_smoothing(
        np.random.default_rng(int(sigma * 10) + s), (70, 90), smoothing, sigma
    )
    V = _engine._coarse_kernel(np.array(w, np.float64), s)
    ub = _engine._count_bound(ys.astype(np.int64), xs.astype(np.int64), V, s)
    assert (ub >= exact).all()
    assert ub.max() <= 2 * exact.max()


@pytest.mark.parametrize(
    "smoothing,sigma,s,shape",
    [("gaussian", 2.5, 2, (70, 90)), ("box3", 4.0, 3, (71, 89)), ("box3", 9.0, 5, (68, 93))],
)
def test_block_bound_is_an_upper_bound(smoothing, sigma, s, shape):
    """The block path's bound (block counts from the image C, blocks from its origin, partial
    blocks at the far edges) is at least the smoothing at every point of C, its maximum is
    taken over blocks holding a point, and the phase-2 points it selects are scored exactly
    (the direct 2-D correlation with the documented kernel)."""
    C, w, ys, xs, exact = _blobs_and_exact_smoothing(
        np.random.default_rng(int(sigma * 10) + s), shape, smoothing, sigma, last_corner=True
    )
    sm = _engine._smoother_of(float(sigma), smoothing)
    V = _engine._coarse_kernel(np.array(w, np.float64), s)
    C8 = (C * 255).astype(np.uint8)
    ub, ubmax = _engine._block_bound(C8, V, s)
    at_points = ub[ys // s, xs // s]
    assert (at_points >= exact).all()
    assert ubmax == at_points.max() and ubmax <= 2 * exact.max()
    assert _engine._block_bound(np.zeros(shape, np.uint8), V, s) is None
    # phase 2 at a threshold between the smallest and largest bound: every point whose block
    # reaches it is scored, with the exact value (the module's own kernel of this sigma)
    sm = (sm[0], sm[1], sm[2], V, s)
    thr = float(np.median(at_points))
    ky, kx, vals = _engine._block_points(C8, ub, sm, thr)
    got_pts = zip(ky.tolist(), kx.tolist(), strict=True)
    got = dict(zip(got_pts, np.asarray(vals, np.float64).tolist(), strict=True))
    want_pts = zip(ys.tolist(), xs.tolist(), strict=True)
    want = dict(zip(want_pts, exact.astype(np.float64).tolist(), strict=True))
    assert all(got[p] == want[p] for p in got)
    assert all(p in got for p, u in zip(want, at_points, strict=True) if u >= thr)
    assert _engine._block_points(C8, ub, sm, float(ub.max()) + 1) is None


@pytest.mark.parametrize(
    "kind,n_levels,reverse",
    [c for c in PRUNE_CASES if c[0] == "box3"]
    + [("graspability", 3, False), ("graspability", 5, False)],
)
@pytest.mark.parametrize("block_max", [0, 10**9])
def test_pruned_topk_either_graspability_path(kind, n_levels, reverse, block_max, monkeypatch):
    """The graspability's two phase-1 paths (points and :func:`_count_bound` for large maps,
    block counts of C for small ones: ``BLOCK_PATH_MAX_POINTS``) each give the result of
    scoring every point (the test above, with every map on one path)."""
    monkeypatch.setattr(_engine, "BLOCK_PATH_MAX_POINTS", block_max)
    test_pruned_topk_equals_every_point_scored(kind, n_levels, reverse)


def _tiny_case(rng, H: int, W: int):
    """A random scene of a few raised boxes on an H x W table, 1-3 heights with templates of
    half opening 0-2, half width 0-1 (one-cell openings or fingers), random smoothing."""
    depth = np.full((H, W), 0.5, np.float32)
    for _ in range(int(rng.integers(1, 4))):
        y, x = int(rng.integers(0, H)), int(rng.integers(0, W))
        hh, ww = (int(v) for v in rng.integers(1, 6, 2))
        depth[y : y + hh, x : x + ww] = rng.uniform(0.40, 0.49)
    stiff = (rng.random((H, W)) * (rng.random((H, W)) < 0.8)).astype(np.float32)
    K = int(rng.integers(1, 7))
    specs = []
    for tip in sorted(rng.uniform(0.44, 0.5, int(rng.integers(1, 4)))):
        h, g, t = int(rng.integers(0, 3)), int(rng.integers(0, 2)), int(rng.integers(1, 3))
        specs.append((float(tip), h, g, t, float(rng.uniform(0.5, 2.0))))
    return depth, stiff, K, specs


# image shapes that OpenCV's Python binding mistakes for a scalar (1 x 1, 4 x 1) and other thin
# ones; 3 random scenes each, every kind, with and without the slippage filter
TINY_SHAPES = [(1, 1), (4, 1), (1, 4), (2, 1), (4, 2), (7, 3), (9, 11)]


@pytest.mark.parametrize("kind", ["graspability", "g_st", "mean_stiffness"])
@pytest.mark.parametrize("shape", TINY_SHAPES, ids=[f"{h}x{w}" for h, w in TINY_SHAPES])
def test_degenerate_templates_and_thin_images_match_bruteforce(kind, shape):
    """Openings or fingers of one lattice cell and one-pixel-wide images give the reference's
    picks. They used to crash (``cv2.bitwise_and`` asserting on a 4 x 1 result for a 1 x 1
    crop) or return wrong picks (a 4 x 1 crop ANDed with the scalar as (v, 0, 0, 0))."""
    H, W = shape
    rng = np.random.default_rng(1000 * H + W + ["graspability", "g_st"].count(kind))
    for case in range(3):
        depth, stiff, K, specs = _tiny_case(rng, H, W)
        slip = None if case == 0 else 0.6
        outside = case != 1
        smoothing = "box3" if case == 2 else "gaussian"
        contacts, collisions, levels, refs = _levels_and_refs(
            depth,
            stiff,
            K,
            specs,
            kind=kind,
            min_contact=1,
            slip=slip,
            outside=outside,
            smoothing=smoothing,
        )
        peaks, _ = evaluate(
            encode_levels(contacts, collisions),
            levels,
            kind=kind,
            stiffness_q=quantize_stiffness(stiff),
            slip_max_ratio=slip,
            outside_collision=outside,
            top_k=4,
            nms_radius_px=1.5,
        )
        want = ref_peaks(refs, K, H, W, 4, 1.5)
        got = [(p.level, p.angle_index, p.li, p.lj) for p in peaks]
        assert got == [w[1:5] for w in want], (case, specs)
        for p, w in zip(peaks, want, strict=True):
            assert abs(p.score - w[0]) < 1e-6


@pytest.mark.parametrize("shape", [(1, 1), (4, 1), (3, 1), (1, 4), (5, 6)])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32])
def test_scalar_ops_keep_shape_and_values(shape, dtype):
    """The engine's AND / compare with a scalar equal NumPy's on every shape (OpenCV's Python
    binding alone returns 4 x 1 for 1 x 1 and ANDs a 4 x 1 array with (v, 0, 0, 0))."""
    a = np.random.default_rng(3).integers(0, 9, shape).astype(dtype)
    np.testing.assert_array_equal(_engine._and(a, 4), a & 4)
    for op, ref in ((0, a == 3), (1, a > 3), (2, a >= 3), (5, a != 3)):
        got = _engine._cmp(a, 3, op)
        assert got.dtype == np.uint8 and got.shape == shape
        np.testing.assert_array_equal(got, ref.astype(np.uint8) * 255)


# ----------------------------------------------------------------------------- tie order
@pytest.mark.parametrize("vertical_on", [0, 1])
@pytest.mark.parametrize("top_k", [1, 2])
def test_exact_tie_lower_height_before_lower_orientation(vertical_on, top_k):
    """Two candidates with exactly equal scores: a bar along the image rows (reached by
    orientation 0) on one height and a bar along the columns (orientation 1, 90 degrees) on the
    other, far apart. docs/fge.md section 3 ranks ties by lower height level first, then lower
    orientation index, so height 0's bar ranks first whichever orientation reaches it; with
    ``vertical_on = 0`` that is a lower height at a higher orientation, which a ranking by
    orientation before height would put second. Expected picks written down from the
    construction (no collision pixels, stiffness 1: score = A_t / |T_t| = 62 / 63 for both)."""
    H = W = 64
    T2 = HandTemplates(10, 1, 2, 2, px_per_m=1000.0, opening=21 / 1000.0)  # 3 x 21, K = 2
    horizontal = np.zeros((H, W), bool)
    horizontal[14:17, 8:29] = True  # rows 14-16, columns 8-28: centre (15, 18)
    horizontal[15, 18] = False  # A_t = 62 at the centre
    vertical = np.zeros((H, W), bool)
    vertical[30:51, 44:47] = True  # rows 30-50, columns 44-46: centre (40, 45)
    vertical[40, 45] = False
    t = [vertical, horizontal] if vertical_on == 0 else [horizontal, vertical]
    centre = {"h": (15, 18), "v": (40, 45)}
    lv = ["v", "h"] if vertical_on == 0 else ["h", "v"]
    ang = {"h": 0, "v": 1}
    none = np.zeros((H, W), bool)
    codes = encode_levels(t, [none, none])
    levels = [LevelSpec(T2, min_contact_px=1)] * 2
    stiff = quantize_stiffness(np.ones((H, W)))
    want = [(0, ang[lv[0]], centre[lv[0]]), (1, ang[lv[1]], centre[lv[1]])][:top_k]
    for keep_maps in (False, True):
        got, _ = evaluate(
            codes,
            levels,
            kind="g_st",
            stiffness_q=stiff,
            top_k=top_k,
            nms_radius_px=6.0,
            keep_maps=keep_maps,
        )
        assert [(p.level, p.angle_index, (p.row, p.col)) for p in got] == want
        assert [p.score for p in got] == pytest.approx([62 / 63] * top_k, abs=1e-12)
        assert got[0].score == got[-1].score  # an exact tie, not a near one
