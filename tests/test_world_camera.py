"""SR305 intrinsics and the seeded depth-noise model."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from gentlegrasp.world import DepthNoiseParams, apply_depth_noise, sr305_intrinsics, surface_normals


def test_intrinsics_fov_and_resize():
    K = sr305_intrinsics()
    assert (K.width, K.height) == (640, 480)
    h, v = K.fov_deg
    assert h == pytest.approx(69.0) and v == pytest.approx(54.0)
    K2 = sr305_intrinsics(256, 256)  # centre crop 480x480 -> 256x256
    assert (K2.width, K2.height) == (256, 256)
    assert K2.fov_deg[1] == pytest.approx(54.0, abs=1e-6)
    assert K2.fx / K2.fy == pytest.approx(K.fx / K.fy)  # pixel aspect kept (square-ish)
    assert (K2.cx, K2.cy) == pytest.approx((127.5, 127.5))
    K3 = sr305_intrinsics(320, 240)  # same aspect: plain resize
    assert K3.fov_deg == pytest.approx((69.0, 54.0))


def test_docs_state_the_intrinsics_the_code_gives():
    """Review 38 D7: docs/world.md said "resized per axis" and fx = 465.9. By hand: fx = 320 /
    tan 34.5 deg, fy = 240 / tan 27 deg; 96 x 96 is a centre crop to 480 x 480 and one uniform
    scale 0.2 (a per-axis resize would scale fx by 0.15)."""
    fx, fy = 320 / math.tan(math.radians(34.5)), 240 / math.tan(math.radians(27.0))
    K = sr305_intrinsics()
    assert (K.fx, K.fy) == pytest.approx((fx, fy))
    K96 = sr305_intrinsics(96, 96)
    assert (K96.fx, K96.fy) == pytest.approx((0.2 * fx, 0.2 * fy))
    doc = (Path(__file__).resolve().parents[1] / "docs" / "world.md").read_text()
    assert "per axis" not in doc.split("## Camera and noise model")[1].split("\n## ")[0]
    quoted = {float(v) for v in re.findall(r"fx = (\d+\.\d+)", doc)}
    assert quoted == {round(fx, 2), round(0.2 * fx, 2), round(256 / 480 * fx, 2), 69.84}
    assert f"fy = {0.2 * fy:.2f}" in doc and f"fy = {fy:.2f}" in doc


def _plane(K, z0, tilt_deg=0.0):
    """Depth of a plane through (0, 0, z0) tilted about the camera y axis (closed form)."""
    t = math.radians(tilt_deg)
    n = np.array([math.sin(t), 0.0, -math.cos(t)])
    u = np.arange(K.width)[None, :]
    v = np.arange(K.height)[:, None]
    rx = (u - K.cx) / K.fx
    ry = (v - K.cy) / K.fy
    denom = n[0] * rx + n[1] * ry + n[2]
    z = (n[2] * z0) / denom
    return np.broadcast_to(z, (K.height, K.width)).astype(np.float32).copy()


def test_normals_of_tilted_plane():
    K = sr305_intrinsics(160, 120)
    d = _plane(K, 0.5, 30.0)
    n = surface_normals(d, K)
    centre = n[60, 80]
    t = math.radians(30)
    expected = -np.array([math.sin(t), 0, -math.cos(t)])
    expected = expected if expected[2] < 0 else -expected
    np.testing.assert_allclose(centre, expected, atol=1e-6)


#: The SR305 axial noise the model is meant to reproduce (docs/world.md): std 0.5 mm + 2.5 mm/m^2
#: z^2 (1.1 mm at 0.5 m, 6.1 mm at 1.5 m) for a surface facing the ray, divided by cos(incidence).
SPEC_SIGMA0_M, SPEC_SIGMA2_M_PER_M2 = 0.5e-3, 2.5e-3


def test_noise_is_seeded_and_distance_dependent():
    """A fronto-parallel plane z = z0: a pixel's view ray meets it at cos = 1 / sqrt(1 + x^2 + y^2)
    (x, y the normalised image coordinates), so the error's std over the window is the spec's
    sigma(z0) times the RMS of sqrt(1 + x^2 + y^2) (~1.09 here). Tolerance 4 %: the white part's
    sample std is within 0.5 % on ~56 k pixels, the smooth part (16 x 16 control values, unit std
    over the whole image) moves the std of the cropped window by a few per cent; 1/8 mm
    quantisation adds (0.125 mm)^2 / 12 to the variance (< 0.1 %)."""
    K = sr305_intrinsics(320, 240)
    p = DepthNoiseParams(dropout=0.0, holes_per_image=0.0)
    win = (slice(20, -20), slice(20, -20))
    u = np.arange(K.width)[None, :]
    v = np.arange(K.height)[:, None]
    inv_cos2 = 1 + ((u - K.cx) / K.fx) ** 2 + ((v - K.cy) / K.fy) ** 2
    rms_gain = math.sqrt(float(inv_cos2[win].mean()))
    for z0 in (0.5, 1.0, 1.4):
        spec = (SPEC_SIGMA0_M + SPEC_SIGMA2_M_PER_M2 * z0 * z0) * rms_gain
        d = np.full((240, 320), z0, np.float32)
        a = apply_depth_noise(d, K, 7, p)
        b = apply_depth_noise(d, K, 7, p)
        np.testing.assert_array_equal(a, b)
        c = apply_depth_noise(d, K, 8, p)
        assert not np.array_equal(a, c)
        for out in (a, c):
            err = (out.astype(np.float64) - z0)[win]
            assert np.isfinite(err).all()
            assert float(np.std(err)) == pytest.approx(spec, rel=0.04), z0
            assert abs(float(np.mean(err))) < 0.2 * spec  # unbiased


def test_out_of_range_and_dropout_are_nan():
    K = sr305_intrinsics(64, 48)
    d = np.full((48, 64), 0.5, np.float32)
    d[:, :10] = 0.1  # too near
    d[:, -10:] = 2.0  # too far
    d[0, 20] = np.nan
    out = apply_depth_noise(d, K, 0, DepthNoiseParams(dropout=0.0, holes_per_image=0.0))
    assert np.isnan(out[:, :10]).all() and np.isnan(out[:, -10:]).all()
    assert np.isnan(out[0, 20])
    assert out.dtype == np.float32
    frac = np.isnan(
        apply_depth_noise(
            np.full((48, 64), 0.5, np.float32),
            K,
            1,
            DepthNoiseParams(dropout=0.1, holes_per_image=0),
        )
    ).mean()
    assert 0.06 < frac < 0.16


def test_missing_pixels_at_discontinuities_and_oblique_surfaces():
    K = sr305_intrinsics(320, 240)
    d = np.full((240, 320), 0.55, np.float32)
    d[80:160, 100:220] = 0.45  # a 10 cm box top
    out = apply_depth_noise(d, K, 3, DepthNoiseParams(dropout=0.0, holes_per_image=0.0))
    miss = np.isnan(out)
    band = np.zeros_like(miss)
    band[77:83, 96:224] = True
    band[157:163, 96:224] = True
    flat = np.zeros_like(miss)
    flat[100:140, 130:190] = True
    flat[190:230, 20:300] = True
    assert miss[band].mean() > 0.3
    assert miss[flat].mean() < 0.01
    # steep plane (80 deg) loses most pixels, a 20 deg plane almost none
    steep = apply_depth_noise(
        _plane(K, 0.6, 80.0), K, 4, DepthNoiseParams(dropout=0.0, holes_per_image=0.0)
    )
    mild = apply_depth_noise(
        _plane(K, 0.6, 20.0), K, 4, DepthNoiseParams(dropout=0.0, holes_per_image=0.0)
    )
    inner = (slice(10, -10), slice(10, -10))
    assert np.isnan(steep[inner]).mean() > 0.5
    assert np.isnan(mild[inner]).mean() < 0.01


def test_noise_rejects_bad_shape():
    K = sr305_intrinsics(64, 48)
    with pytest.raises(ValueError, match="expected shape"):
        apply_depth_noise(np.zeros((10, 10), np.float32), K, 0)


def _interleaved_normals_and_cos(depth: np.ndarray, K) -> tuple[np.ndarray, np.ndarray]:
    """The (H, W, 3) formulation the generator used before its planar rewrite: np.cross,
    np.linalg.norm and np.sum over the last axis (the reference the rewrite must match bit for
    bit, or the saved datasets would change)."""
    H, W = depth.shape
    u = np.arange(W, dtype=np.float64)[None, :]
    v = np.arange(H, dtype=np.float64)[:, None]
    z = depth.astype(np.float64)
    P = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=-1)
    du = np.full_like(P, np.nan)
    dv = np.full_like(P, np.nan)
    du[:, 1:-1] = P[:, 2:] - P[:, :-2]
    dv[1:-1] = P[2:] - P[:-2]
    n = np.cross(du, dv)
    with np.errstate(invalid="ignore", divide="ignore"):
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        n[np.sum(n * P, axis=-1) > 0] *= -1
        ray = P / np.linalg.norm(P, axis=-1, keepdims=True)
        c = np.abs(np.sum(n * ray, axis=-1))
    return n, c


def test_normals_and_incidence_bitwise_equal_the_interleaved_formulation():
    """Bumpy surface with holes and steps at two sizes: the planar code gives the very same
    float64 numbers (not merely close: the noise thresholds and roundings downstream would
    turn a last-bit difference into a different pixel somewhere in a large dataset)."""
    from gentlegrasp.world.camera import _incidence_cos

    rng = np.random.default_rng(7)
    for W, H in ((96, 64), (160, 120), (48, 33)):  # 33 rows: a last block of one row
        K = sr305_intrinsics(W, H)
        yy, xx = np.mgrid[0:H, 0:W]
        d = 0.5 + 0.03 * np.sin(xx / 5.0) * np.cos(yy / 7.0) + 0.002 * rng.standard_normal((H, W))
        d[rng.random((H, W)) < 0.05] = np.nan
        d[:, W // 2 :] -= 0.08  # a depth step
        d = d.astype(np.float32)
        n_ref, c_ref = _interleaved_normals_and_cos(d, K)
        assert np.array_equal(surface_normals(d, K), n_ref, equal_nan=True)
        assert np.array_equal(_incidence_cos(d.astype(np.float64), K), c_ref, equal_nan=True)


def _reference_erf(x: np.ndarray) -> np.ndarray:
    s = np.sign(x)
    a = np.abs(x)
    t = 1.0 / (1.0 + 0.3275911 * a)
    y = 1.0 - (
        ((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t + 0.254829592
    ) * t * np.exp(-a * a)
    return s * y


def _reference_depth_noise(depth, K, seed, p):
    """The noise model as first written (whole-image temporaries, the interleaved normals
    above): the reference the in-place, blocked implementation must match bit for bit."""
    import cv2

    rng = np.random.default_rng(seed)
    H, W = depth.shape
    scale = W / 640
    z = depth.astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    zf = np.where(valid, z, p.far * 2).astype(np.float32)
    w = max(1, int(round(p.edge_width_px * scale)))
    k = np.ones((2 * w + 1, 2 * w + 1), np.uint8)
    zmax = cv2.dilate(zf, k)
    zmin = cv2.erode(zf, k)
    jump = zmax - zmin
    edge = jump > (p.edge_jump + p.edge_rel * zmin)
    far_side = (zf - zmin) > 0.5 * jump
    prob_edge = np.where(far_side, p.edge_drop_far, p.edge_drop_near) * edge
    cosang = _interleaved_normals_and_cos(depth, K)[1]
    ang = np.degrees(np.arccos(np.clip(np.nan_to_num(cosang, nan=1.0), 0.0, 1.0)))
    prob_obl = np.clip(
        (ang - p.oblique_start_deg) / (p.oblique_full_deg - p.oblique_start_deg), 0, 1
    )
    u = rng.random((H, W)).astype(np.float32)
    u = cv2.GaussianBlur(u, (0, 0), max(0.5, 0.8 * scale))
    u = (u - u.mean()) / max(float(u.std()), 1e-6)
    u = 0.5 * (1 + _reference_erf(u / math.sqrt(2)))
    missing = u < np.maximum(prob_edge, prob_obl)
    cos_c = np.clip(np.nan_to_num(cosang, nan=1.0), 0.25, 1.0)
    sigma = p.sigma(zf) / cos_c
    white = rng.standard_normal((H, W))
    lh, lw = max(2, H // 16), max(2, W // 16)
    low = cv2.resize(
        rng.standard_normal((lh, lw)).astype(np.float32), (W, H), interpolation=cv2.INTER_CUBIC
    )
    low = low / max(float(low.std()), 1e-6)
    r = p.lowfreq_ratio
    noisy = z + sigma * (math.sqrt(1 - r * r) * white + r * low)
    if p.quantum > 0:
        noisy = np.round(noisy / p.quantum) * p.quantum
    missing |= rng.random((H, W)) < p.dropout
    n_holes = rng.poisson(p.holes_per_image)
    if n_holes:
        hole = np.zeros((H, W), np.uint8)
        for _ in range(n_holes):
            cx, cy = int(rng.integers(0, W)), int(rng.integers(0, H))
            rad = max(1, int(round(rng.uniform(1.0, p.hole_radius_px) * scale)))
            cv2.circle(hole, (cx, cy), rad, 1, -1)
        missing |= hole.astype(bool)
    out = np.where(valid & ~missing, noisy, np.nan)
    with np.errstate(invalid="ignore"):
        out[(out < p.near) | (out > p.far)] = np.nan
    return out.astype(np.float32)


@pytest.mark.parametrize(
    "params",
    [
        DepthNoiseParams(),
        DepthNoiseParams(oblique_start_deg=30.0, oblique_full_deg=40.0, quantum=0.0),
        DepthNoiseParams(oblique_start_deg=0.2),  # a ramp from 0 degrees: no shortcut
        DepthNoiseParams(oblique_start_deg=80.0, oblique_full_deg=70.0),  # a falling ramp
        DepthNoiseParams(dropout=0.3, holes_per_image=20.0, near=0.45, far=0.52),
    ],
)
def test_noise_bitwise_equals_the_reference_formulation(params):
    """Bumpy, stepped, holed surfaces and a steep plane (grazing angles near the ramp's start),
    float32 and float64 input, several seeds: the very same float32 bits (NaN where missing).
    The dataset rounds depth to millimetres, so only this catches a last-bit change."""
    rng = np.random.default_rng(3)
    for W, H in ((96, 64), (48, 33), (131, 70)):
        K = sr305_intrinsics(W, H)
        yy, xx = np.mgrid[0:H, 0:W]
        bumpy = 0.5 + 0.03 * np.sin(xx / 5.0) * np.cos(yy / 7.0)
        bumpy = bumpy + 0.002 * rng.standard_normal((H, W))
        bumpy[rng.random((H, W)) < 0.05] = np.nan
        bumpy[:, W // 2 :] -= 0.08
        bumpy[0, 0], bumpy[-1, -1] = 0.0, -1.0
        t = math.radians(68.2)
        steep = 0.6 / (math.cos(t) - math.sin(t) * (xx - K.cx) / K.fx)
        steep = np.where(steep > 0, steep, np.nan)
        for d in (bumpy.astype(np.float32), steep.astype(np.float32), bumpy):
            for seed in range(3):
                ref = _reference_depth_noise(d, K, seed, params)
                got = apply_depth_noise(d, K, seed, params)
                assert got.dtype == np.float32
                assert np.array_equal(got, ref, equal_nan=True), (W, H, d.dtype, seed)


def test_inplace_erf_bitwise_equals_the_reference():
    """The noise model's in-place erf gives the reference's float32 bits (a last-bit change
    there rarely moves a pixel across its drop threshold, so the noise test alone misses it)."""
    from gentlegrasp.world.camera import _erf_inplace

    x = np.random.default_rng(0).standard_normal(10_001).astype(np.float32) * 3
    x[:5] = (0.0, -0.0, 1e-30, 9.0, -9.0)
    ref = _reference_erf(x)
    got = _erf_inplace(x.copy())
    assert got.dtype == np.float32 and np.array_equal(got.view(np.uint32), ref.view(np.uint32))
