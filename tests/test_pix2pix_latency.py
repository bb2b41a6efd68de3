"""pix2stiffness's latency settings change the speed, not the stiffness: the folded batch norms
and the channels-last / native-kernel CPU path against the generator run as loaded (default
layout, oneDNN), the warm-up at build, and the ``threads`` option."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gentlegrasp.errors import ConfigError
from gentlegrasp.validation import validate_model
from gentlegrasp_pix2pix import DEFAULT_CHECKPOINT, Pix2StiffnessConfig, Pix2StiffnessEstimator
from gentlegrasp_pix2pix._checkpoint import load_checkpoint, load_state_into
from gentlegrasp_pix2pix._networks import define_G


@pytest.fixture(scope="module")
def est() -> Pix2StiffnessEstimator:
    return Pix2StiffnessEstimator(Pix2StiffnessConfig(device="cpu"))


def _inputs(n: int, c: int, s: int) -> np.ndarray:
    """(n, c, s, s) float32 in [0, 1]: smooth blobs on a flat floor, like height images."""
    rng = np.random.default_rng(7)
    yy, xx = np.mgrid[0:s, 0:s] / s
    out = np.zeros((n, c, s, s), np.float32)
    for i in range(n):
        for _ in range(3):
            cy, cx, r, h = (
                rng.uniform(0.2, 0.8),
                rng.uniform(0.2, 0.8),
                rng.uniform(0.05, 0.2),
                rng.uniform(0.2, 0.9),
            )
            out[i] += h * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / r**2)
    return np.clip(out, 0.0, 1.0)


def _reference(x: np.ndarray) -> np.ndarray:
    """The checkpoint's generator loaded here, default layout and kernels: (N, S, S) in [0, 1]."""
    ck = load_checkpoint(DEFAULT_CHECKPOINT)
    G = define_G(ck.model_config, init=False)
    load_state_into(G, ck.group("G"), source=ck.path, what="generator")
    assert torch.backends.mkldnn.enabled
    with torch.inference_mode():
        y = G.eval()(torch.from_numpy(x) * 2 - 1)[:, 0].numpy()
    return np.clip((y + 1.0) * 0.5, 0.0, 1.0)


@pytest.mark.parametrize("n", [1, 2, 5])  # native kernels for 1 and 2 frames, oneDNN for 5
def test_fast_cpu_path_gives_the_generators_stiffness(est, n):
    cfg = est.model_config
    x = _inputs(n, cfg.input_nc, cfg.size)
    got = est.predict(x)
    ref = _reference(x)
    assert got.shape == ref.shape == (n, cfg.size, cfg.size)
    assert float(np.ptp(ref)) > 0.2  # a real map, not a constant one
    assert np.abs(got - ref).max() < 1e-5
    # the batch norms were folded into the convolutions
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in est.G.modules())
    assert torch.backends.mkldnn.enabled  # restored after the native-kernel forward


def test_native_path_is_taken_for_one_frame(est, monkeypatch):
    """One frame runs with oneDNN off (the faster kernels), a large batch with it on."""
    seen: list[bool] = []
    hook = est.G.register_forward_pre_hook(lambda m, a: seen.append(torch.backends.mkldnn.enabled))
    try:
        cfg = est.model_config
        est.predict(_inputs(1, cfg.input_nc, cfg.size))
        est.predict(_inputs(est.NATIVE_CPU_MAX_BATCH + 1, cfg.input_nc, cfg.size))
    finally:
        hook.remove()
    assert seen == [False, True]


def test_native_path_is_thread_safe_and_keeps_a_users_setting():
    """Two overlapping one-frame forwards in two threads: oneDNN stays off until the second
    ends (the first one's end used to switch it back on under the second's feet), then is on
    again; a user's ``mkldnn.enabled = False`` is never switched on."""
    import threading

    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen: dict[str, list[bool]] = {"a": [], "b": []}

    def fake_G(name: str):
        def G(xb):
            seen[name].append(torch.backends.mkldnn.enabled)
            if name == "a":
                a_in.set()
                assert b_in.wait(10)
            else:
                b_in.set()
                assert a_out.wait(10)  # a has left _forward
            seen[name].append(torch.backends.mkldnn.enabled)
            return xb

        return G

    def est_of(name: str) -> Pix2StiffnessEstimator:
        e = object.__new__(Pix2StiffnessEstimator)
        e._cpu, e._torch, e.G = True, torch, fake_G(name)
        return e

    x = torch.zeros(1, 1, 4, 4)

    def run_a() -> None:
        est_of("a")._forward(x)
        a_out.set()

    ta = threading.Thread(target=run_a)
    ta.start()
    assert a_in.wait(10)
    tb = threading.Thread(target=lambda: est_of("b")._forward(x))
    tb.start()
    ta.join(10)
    tb.join(10)
    assert seen == {"a": [False, False], "b": [False, False]}
    assert torch.backends.mkldnn.enabled
    torch.backends.mkldnn.enabled = False
    try:
        one: list[bool] = []
        e = object.__new__(Pix2StiffnessEstimator)
        e._cpu, e._torch, e.G = True, torch, lambda xb: one.append(1) or xb
        e._forward(x)
        assert one == [1] and not torch.backends.mkldnn.enabled
    finally:
        torch.backends.mkldnn.enabled = True


def test_warmup_runs_the_generator_at_build_and_changes_nothing(est):
    cold = Pix2StiffnessEstimator(Pix2StiffnessConfig(device="cpu", warmup=False))
    assert est.warmup_s > 0.0 and cold.warmup_s == 0.0
    cfg = est.model_config
    x = _inputs(1, cfg.input_nc, cfg.size)
    assert np.array_equal(cold.predict(x), est.predict(x))


def test_threads_option_sets_torch_threads_once():
    before = torch.get_num_threads()
    try:
        target = 1 if before != 1 else 2
        Pix2StiffnessEstimator(Pix2StiffnessConfig(device="cpu", threads=target, warmup=False))
        assert torch.get_num_threads() == target
    finally:
        torch.set_num_threads(before)
    with pytest.raises(ConfigError, match="threads"):
        validate_model(Pix2StiffnessConfig, {"threads": 0}, where="estimator: ")
