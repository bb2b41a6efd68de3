"""The `cpu256` preset (issue 10 item 4) and the shipped training configs in configs/train/."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from gentlegrasp_pix2pix._cli import build_train_config
from gentlegrasp_pix2pix._config import model_config_from_preset
from gentlegrasp_pix2pix._networks import define_G

ROOT = Path(__file__).resolve().parents[1]


def test_cpu256_is_the_cpu_network_at_256_px() -> None:
    """Same layers and weight shapes as `cpu` (a 128 px checkpoint's weights fit it), working
    size 256, and a 256 x 256 input comes back 256 x 256 through the 2 x 2 bottleneck."""
    c128 = model_config_from_preset("cpu")
    c256 = model_config_from_preset("cpu256")
    assert (c256.size, c256.ngf, c256.ndf, c256.num_downs) == (256, 16, 16, 7)
    g128, g256 = define_G(c128), define_G(c256)
    shapes128 = {k: tuple(v.shape) for k, v in g128.state_dict().items()}
    shapes256 = {k: tuple(v.shape) for k, v in g256.state_dict().items()}
    assert shapes256 == shapes128
    g256.load_state_dict(g128.state_dict())  # strict: every key and shape matches
    g256.eval()
    with torch.no_grad():
        y = g256(torch.zeros(1, 1, 256, 256))
    assert y.shape == (1, 1, 256, 256)


@pytest.mark.parametrize(
    "name", sorted(p.name for p in (ROOT / "configs" / "train").glob("*.yaml"))
)
def test_shipped_train_configs_validate(name: str) -> None:
    """Every configs/train/*.yaml builds a TrainConfig the way `gentlegrasp train --config`
    does (preset -> file -> options); the 256 px one really is 256 px at batch 4."""
    cfg = build_train_config(
        config_file=ROOT / "configs" / "train" / name, preset=None, model_opts={}, train_opts={}
    )
    assert cfg.model.preprocess.contrast_mode == "height"
    if name == "cpu256_mixed.yaml":
        assert (cfg.model.preset, cfg.model.size, cfg.batch_size) == ("cpu256", 256, 4)
    if name == "cpu256_items.yaml":  # cpu256_finetune.yaml plus the item weight
        base = build_train_config(
            config_file=ROOT / "configs/train/cpu256_finetune.yaml",
            preset=None, model_opts={}, train_opts={},
        )  # fmt: skip
        assert cfg.l1_item_weight == 4.0 and base.l1_item_weight == 1.0
        assert cfg.model_copy(update={"l1_item_weight": 1.0}) == base
    if name == "depth_height.yaml":
        assert (cfg.model.preset, cfg.model.size) == ("cpu", 128)


def _params(g: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Trainable tensors only (BatchNorm running statistics move with every forward pass)."""
    skip = ("running_mean", "running_var", "num_batches_tracked")
    return {k: v.float() for k, v in g.items() if not k.endswith(skip)}


def test_init_generator_fine_tunes_from_a_checkpoint_at_another_size(tmp_path: Path) -> None:
    """`init_generator` starts a new run from a checkpoint's generator: trained at 32 px,
    fine-tuned at 64 px with a negligible learning rate the weights are still the 32 px
    ones; the same run without it starts from the seeded random init (far from them)."""
    import hashlib

    from test_pix2pix_train import write_dataset

    from gentlegrasp_pix2pix import TrainConfig, load_checkpoint, train

    data = write_dataset(tmp_path / "data", n=4)
    kw = {"n_epochs": 1, "n_epochs_decay": 0, "batch_size": 2, "sample_images": 0}
    small = model_config_from_preset("tiny", input="depth")
    train(data, tmp_path / "a", TrainConfig(model=small, seed=1, **kw), device="cpu",
          progress=False, verbose=False)  # fmt: skip
    a_path = tmp_path / "a" / "model.safetensors"
    a = _params(load_checkpoint(a_path).group("G"))

    big = model_config_from_preset("tiny", input="depth", size=64)
    ft = TrainConfig(model=big, seed=2, lr=1e-12, init_generator=str(tmp_path / "a"), **kw)
    for name, cfg in (("b", ft), ("c", ft.model_copy(update={"init_generator": None}))):
        train(data, tmp_path / name, cfg, device="cpu", progress=False, verbose=False)
    ck_b = load_checkpoint(tmp_path / "b")
    b = _params(ck_b.group("G"))
    c = _params(load_checkpoint(tmp_path / "c").group("G"))
    assert ck_b.model_config.size == 64 and b.keys() == a.keys()
    assert max(float((a[k] - b[k]).abs().max()) for k in a) < 1e-6
    assert max(float((a[k] - c[k]).abs().max()) for k in a) > 1e-3
    init = ck_b.info["trained"]["init_generator"]
    assert init["sha256"] == hashlib.sha256(a_path.read_bytes()).hexdigest()
    assert init["size"] == 32
    assert load_checkpoint(tmp_path / "c").info["trained"]["init_generator"] is None


def test_init_generator_bad_file_fails_before_writing(tmp_path: Path) -> None:
    """A missing file or weights of another shape name the file; no run folder is left."""
    from test_pix2pix_train import write_dataset

    from gentlegrasp_pix2pix import TrainConfig, train

    data = write_dataset(tmp_path / "data", n=2)
    kw = {"n_epochs": 1, "n_epochs_decay": 0, "batch_size": 2, "sample_images": 0}
    with pytest.raises(ValueError, match=r"missing\.safetensors: checkpoint not found"):
        cfg = TrainConfig(
            model=model_config_from_preset("tiny"),
            init_generator=str(tmp_path / "missing.safetensors"),
            **kw,
        )
        train(data, tmp_path / "run", cfg, device="cpu", progress=False, verbose=False)
    assert not (tmp_path / "run").exists()
    train(data, tmp_path / "ngf4", TrainConfig(model=model_config_from_preset("tiny"), **kw),
          device="cpu", progress=False, verbose=False)  # fmt: skip
    other = TrainConfig(
        model=model_config_from_preset("tiny", ngf=8),
        init_generator=str(tmp_path / "ngf4"),
        **kw,
    )
    with pytest.raises(
        ValueError,
        match=r"init_generator: .*ngf4/model\.safetensors: a generator of another network "
        r"\(ngf 4\) than this run's \(ngf 8\); only the size may differ",
    ):
        train(data, tmp_path / "run2", other, device="cpu", progress=False, verbose=False)
    assert not (tmp_path / "run2").exists()


def test_init_generator_empty_path_is_refused() -> None:
    """An empty ``init_generator`` is an error, not the current folder as a run folder (it
    silently loaded ./model.safetensors)."""
    from gentlegrasp_pix2pix import TrainConfig

    for v in ("", "  "):
        with pytest.raises(ValueError, match=r"init_generator\n.*empty path"):
            TrainConfig(init_generator=v)


def test_cli_init_generator_bad_path_fails_before_torch_loads(tmp_path: Path) -> None:
    """``gentlegrasp train`` checks the init_generator file (header only) before importing
    torch, so a wrong path is reported in about a second, not after torch's import."""
    import os
    import subprocess
    import sys

    from test_pix2pix_train import write_dataset

    data = write_dataset(tmp_path / "data", n=2)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"init_generator: {tmp_path / 'missing.safetensors'}\n")
    root = Path(__file__).resolve().parents[1]
    code = ["core", "plugins/stiffness_pix2pix"]
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(root / c) for c in code] + [env.get("PYTHONPATH", "")])
    probe = (
        "import sys\n"
        "from gentlegrasp.cli import main\n"
        "try:\n"
        f"    main(['train', '--data', {str(data)!r}, '--out', {str(tmp_path / 'run')!r},\n"
        f"          '--preset', 'tiny', '--epochs', '1', '--config', {str(cfg)!r}])\n"
        "except SystemExit as e:\n"
        "    print('EXIT', e.code, 'torch' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], env=env, capture_output=True, text=True,
        timeout=120, check=False,
    )  # fmt: skip
    assert "EXIT 2 False" in out.stdout, out.stdout + out.stderr
    assert "init_generator:" in out.stderr and "missing.safetensors" in out.stderr
    assert not (tmp_path / "run").exists()
