"""``l1_item_weight``: the L1 term with ground-truth item pixels counted more (issue 10 item 4)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from pydantic import ValidationError

from gentlegrasp_pix2pix._config import TrainConfig, model_config_from_preset
from gentlegrasp_pix2pix._networks import ItemWeightedL1Loss


def test_weighted_l1_equals_a_hand_computation() -> None:
    """[-1, 1] scale; target -1 = background (weight 1), above -1 = item (weight 3); the sum is
    divided by the number of pixels (6), not by the sum of the weights."""
    fake = torch.tensor([[[[0.0, 0.5, -1.0], [-0.5, 1.0, -0.75]]]])
    real = torch.tensor([[[[-1.0, 1.0, -1.0], [0.0, -1.0, -0.5]]]])
    # |e|: 1.0 (bg), 0.5 (item), 0 (bg), 0.5 (item), 2.0 (bg), 0.25 (item)
    want = (1.0 + 3 * 0.5 + 0.0 + 3 * 0.5 + 2.0 + 3 * 0.25) / 6
    got = ItemWeightedL1Loss(3.0)(fake, real)
    assert float(got) == pytest.approx(want, abs=1e-7)
    fake.requires_grad_(True)
    ItemWeightedL1Loss(3.0)(fake, real).backward()
    sign = torch.sign(fake.detach() - real)
    w = torch.tensor([[[[1.0, 3.0, 1.0], [3.0, 1.0, 3.0]]]])
    assert torch.allclose(fake.grad, sign * w / 6)


def test_weight_one_is_exactly_the_plain_l1() -> None:
    """Weight 1 gives ``nn.L1Loss`` bit for bit (loss and gradient): today's pix2pix loss."""
    g = torch.Generator().manual_seed(0)
    fake = torch.rand(2, 1, 16, 16, generator=g) * 2 - 1
    real = torch.where(torch.rand(2, 1, 16, 16, generator=g) < 0.7, -1.0, 0.3)
    a, b = fake.clone().requires_grad_(True), fake.clone().requires_grad_(True)
    la, lb = ItemWeightedL1Loss(1.0)(a, real), torch.nn.L1Loss()(b, real)
    assert torch.equal(la, lb)
    la.backward()
    lb.backward()
    assert torch.equal(a.grad, b.grad)
    assert TrainConfig().l1_item_weight == 1.0  # the default is today's loss
    # and a weight above 1 really changes it (items are 30 % of these pixels)
    assert float(ItemWeightedL1Loss(4.0)(fake, real)) > float(lb.detach()) * 1.2


@pytest.mark.parametrize(
    ("value", "needle"),
    [
        (0, "greater than or equal to 1"),
        (0.5, "greater than or equal to 1"),
        (-2.0, "greater than or equal to 1"),
        (float("nan"), "finite number"),
        (float("inf"), "finite number"),
        (True, "expected a number, got the boolean true"),
    ],
)
def test_config_refuses_bad_weights(value: object, needle: str) -> None:
    with pytest.raises(ValidationError, match=rf"l1_item_weight\n.*{needle}"):
        TrainConfig(l1_item_weight=value)
    if isinstance(value, float) and not math.isnan(value) and value != float("inf"):
        with pytest.raises(ValueError, match="expected a finite number >= 1"):
            ItemWeightedL1Loss(value)


def test_training_uses_and_records_the_weight(tmp_path: Path) -> None:
    """From the same seed the first step's G_L1 is affine in the weight (the background part
    fixed, the item part times the weight): L(5) - L(3) == L(3) - L(1) > 0. model.json and
    config.json record the weight."""
    from test_pix2pix_train import write_dataset

    from gentlegrasp_pix2pix import load_checkpoint, train

    data = write_dataset(tmp_path / "data", n=4)
    first: dict[float, float] = {}
    for w in (1.0, 3.0, 5.0):
        cfg = TrainConfig(
            model=model_config_from_preset("tiny"), n_epochs=1, n_epochs_decay=0, batch_size=2,
            sample_images=0, seed=3, l1_item_weight=w,
        )  # fmt: skip
        seen: list[float] = []
        out = tmp_path / f"w{w:g}"
        train(data, out, cfg, device="cpu", progress=False, verbose=False,
              on_step=lambda s, losses, seen=seen: seen.append(losses["G_L1"]))  # fmt: skip
        first[w] = seen[0]
        assert load_checkpoint(out).info["trained"]["l1_item_weight"] == w
        assert json.loads((out / "config.json").read_text())["l1_item_weight"] == w
    d1, d2 = first[3.0] - first[1.0], first[5.0] - first[3.0]
    assert d1 > 0.05 * first[1.0]
    assert d2 == pytest.approx(d1, rel=1e-4)
