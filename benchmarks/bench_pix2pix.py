"""pix2stiffness speed: inference ms/image (batch 1 and 8), achieved GFLOP/s next to torch.mm
GFLOP/s measured in the same run, and the training-step time; CPU, and CUDA when available
(fp32 and bf16 autocast, with an accuracy check against fp32).

    python benchmarks/bench_pix2pix.py                       # the `cpu` preset at 256x256
    python benchmarks/bench_pix2pix.py --preset unet_256 --threads 2
    python benchmarks/bench_pix2pix.py --candidates          # default-config candidates at their own size

Writes a table and benchmarks/results/pix2pix.json (``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import torch
from _machine import cpu_model
from torch.utils.flop_counter import FlopCounterMode

from gentlegrasp_pix2pix import GANLoss, TrainConfig, define_D, define_G, model_config_from_preset

CANDIDATES = [
    # name, overrides of ModelConfig
    ("ngf16_nd7_128", {"preset": "cpu", "ngf": 16, "ndf": 16, "num_downs": 7, "size": 128}),
    ("ngf32_nd7_128", {"preset": "cpu", "ngf": 32, "ndf": 32, "num_downs": 7, "size": 128}),
    ("ngf16_nd8_256", {"preset": "cpu", "ngf": 16, "ndf": 16, "num_downs": 8, "size": 256}),
    ("ngf32_nd8_256", {"preset": "cpu", "ngf": 32, "ndf": 32, "num_downs": 8, "size": 256}),
    ("ngf16_nd7_256", {"preset": "cpu", "ngf": 16, "ndf": 16, "num_downs": 7, "size": 256}),
    ("ngf24_nd7_128", {"preset": "cpu", "ngf": 24, "ndf": 24, "num_downs": 7, "size": 128}),
]


def _time(fn: Any, iters: int, warmup: int = 1, sync: Any = None) -> float:
    """Median seconds of ``fn()`` over ``iters`` runs after ``warmup``."""
    for _ in range(warmup):
        fn()
    if sync:
        sync()
    ts = []
    for _ in range(iters):
        t = time.perf_counter()
        fn()
        if sync:
            sync()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def count_flops(net: torch.nn.Module, x: torch.Tensor) -> int:
    """FLOPs of one forward (FlopCounterMode: 2 per multiply-add of conv / transposed conv)."""
    with torch.no_grad(), FlopCounterMode(display=False) as fc:
        net(x)
    return int(fc.get_total_flops())


def mm_gflops(
    device: torch.device, n: int, iters: int, dtype: torch.dtype = torch.float32
) -> float:
    a = torch.randn(n, n, device=device, dtype=dtype)
    b = torch.randn(n, n, device=device, dtype=dtype)
    sync = torch.cuda.synchronize if device.type == "cuda" else None
    t = _time(lambda: torch.mm(a, b), iters, warmup=2, sync=sync)
    return 2 * n**3 / t / 1e9


def train_step_fn(cfg: Any, device: torch.device, batch: int, size: int) -> Any:
    tc = TrainConfig(model=cfg)
    G, D = define_G(cfg).to(device).train(), define_D(cfg).to(device).train()
    gan, l1 = GANLoss(tc.gan_mode).to(device), torch.nn.L1Loss()
    oG = torch.optim.Adam(G.parameters(), lr=tc.lr, betas=(tc.beta1, 0.999))
    oD = torch.optim.Adam(D.parameters(), lr=tc.lr, betas=(tc.beta1, 0.999))
    A = torch.rand(batch, cfg.input_nc, size, size, device=device) * 2 - 1
    B = torch.rand(batch, 1, size, size, device=device) * 2 - 1

    def step() -> None:
        fake = G(A)
        for p in D.parameters():
            p.requires_grad_(True)
        oD.zero_grad()
        (
            (gan(D(torch.cat([A, fake.detach()], 1)), False) + gan(D(torch.cat([A, B], 1)), True))
            * 0.5
        ).backward()
        oD.step()
        for p in D.parameters():
            p.requires_grad_(False)
        oG.zero_grad()
        (gan(D(torch.cat([A, fake], 1)), True) + l1(fake, B) * tc.lambda_L1).backward()
        oG.step()

    return step


def bench_model(
    cfg: Any,
    device: torch.device,
    *,
    size: int,
    iters: int,
    batches: tuple[int, ...],
    train_iters: int,
    mm: float,
    train_batch: int = 1,
) -> dict[str, Any]:
    G = define_G(cfg).to(device).eval()
    sync = torch.cuda.synchronize if device.type == "cuda" else None
    n_params = sum(p.numel() for p in G.parameters())
    res: dict[str, Any] = {
        "size": size,
        "G_params": n_params,
        "G_fp32_MB": round(n_params * 4 / 1e6, 2),
        "G_fp16_MB": round(n_params * 2 / 1e6, 2),
        "D_params": sum(p.numel() for p in define_D(cfg).parameters()),
        "inference": {},
    }
    for b in batches:
        x = torch.rand(b, cfg.input_nc, size, size, device=device) * 2 - 1
        flops = count_flops(G, x)
        with torch.inference_mode():
            t = _time(lambda x=x: G(x), iters, warmup=1, sync=sync)
        gf = flops / t / 1e9
        res["inference"][f"batch{b}"] = {
            "ms_per_image": round(t / b * 1e3, 3),
            "gflop_per_image": round(flops / b / 1e9, 4),
            "gflops": round(gf, 2),
            "ratio_to_mm": round(gf / mm, 3),
        }
        if device.type == "cuda":
            with torch.inference_mode():
                ref = G(x).float()
                with torch.autocast("cuda", dtype=torch.bfloat16):
                    tb = _time(lambda x=x: G(x), iters, warmup=1, sync=sync)
                    out = G(x).float()
            err = float((out - ref).abs().max())
            res["inference"][f"batch{b}"]["bf16"] = {
                "ms_per_image": round(tb / b * 1e3, 3),
                "gflops": round(flops / tb / 1e9, 2),
                "max_abs_err_vs_fp32": err,
                "stiffness_err_0_255": err / 2 * 255,  # tanh [-1,1] -> [0,255]
                "accurate": err / 2 * 255 < 2.0,
            }
    if train_iters:
        step = train_step_fn(cfg, device, 1, size)
        res["train_step_s_batch1"] = round(_time(step, train_iters, warmup=1, sync=sync), 4)
        if train_batch > 1:
            step = train_step_fn(cfg, device, train_batch, size)
            t = _time(step, train_iters, warmup=1, sync=sync)
            res[f"train_step_s_batch{train_batch}"] = round(t, 4)
            res["train_ms_per_sample"] = round(t / train_batch * 1e3, 2)
    return res


def main() -> None:
    from _args import ArgumentParser, check_out_file, int_range, positive

    from gentlegrasp_pix2pix import PRESETS

    ap = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="cpu", choices=sorted(PRESETS))
    ap.add_argument("--input", default="depth", choices=["depth", "rgb", "rgbd"])
    ap.add_argument(
        "--size",
        type=int,
        default=256,
        help="inference resolution (default 256): a multiple of the preset's 2**num_downs",
    )
    ap.add_argument("--iters", type=positive, default=3)
    ap.add_argument("--train-iters", type=int_range(0), default=3, help="0: no training step")
    ap.add_argument("--threads", type=int_range(1, 1024), default=2)
    ap.add_argument("--mm-n", type=int_range(1, 16384), default=1024)
    ap.add_argument(
        "--train-batch",
        type=int_range(1, 1024),
        default=4,
        help="also time a training step at this batch size",
    )
    ap.add_argument(
        "--candidates",
        action="store_true",
        help="measure default-config candidates at their own size",
    )
    ap.add_argument("--no-cuda", action="store_true")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "pix2pix.json")
    args = ap.parse_args()
    step = 2 ** model_config_from_preset(args.preset, input=args.input).num_downs
    if not 32 <= args.size <= 2048 or args.size % step:
        ap.error(
            f"--size {args.size}: expected a multiple of 2**num_downs = {step} (preset "
            f"{args.preset}) from 32 to 2048"
        )
    check_out_file(ap, args.out)
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    from rich.console import Console
    from rich.table import Table

    devices = [torch.device("cpu")]
    if torch.cuda.is_available() and not args.no_cuda:
        devices.append(torch.device("cuda"))
    report: dict[str, Any] = {
        "torch": torch.__version__,
        "threads": args.threads,
        "machine": cpu_model(),
        "platform": platform.platform(),
        "command": "python benchmarks/bench_pix2pix.py "
        + " ".join(
            f"--{k.replace('_', '-')} {v}"
            for k, v in vars(args).items()
            if k != "out" and v not in (False, None)
        ),
        "devices": {},
    }
    console = Console(width=150)
    for dev in devices:
        mm = mm_gflops(dev, args.mm_n, max(args.iters, 5))
        entry: dict[str, Any] = {"mm_gflops": round(mm, 2), "mm_n": args.mm_n, "models": {}}
        if dev.type == "cuda":
            entry["device_name"] = torch.cuda.get_device_name(0)
        if args.candidates:
            for name, ov in CANDIDATES:
                ov = dict(ov)
                preset = ov.pop("preset")
                cfg = model_config_from_preset(preset, input=args.input, **ov)
                entry["models"][name] = bench_model(
                    cfg,
                    dev,
                    size=cfg.size,
                    iters=args.iters,
                    batches=(1,),
                    train_iters=args.train_iters,
                    mm=mm,
                    train_batch=args.train_batch,
                )
                entry["models"][name]["config"] = cfg.model_dump(
                    mode="json", exclude={"preprocess"}
                )
        else:
            cfg = model_config_from_preset(args.preset, input=args.input)
            step = 2**cfg.num_downs
            size = max(step, math.ceil(args.size / step) * step)
            entry["models"][args.preset] = bench_model(
                cfg,
                dev,
                size=size,
                iters=args.iters,
                batches=(1, 8),
                train_iters=args.train_iters,
                mm=mm,
                train_batch=args.train_batch,
            )
            entry["models"][args.preset]["config"] = cfg.model_dump(
                mode="json", exclude={"preprocess"}
            )
        report["devices"][dev.type] = entry

        t = Table(
            title=f"pix2stiffness on {dev.type} ({args.threads} threads), torch.mm {mm:.1f} GFLOP/s (n={args.mm_n})"
        )
        for c in (
            "model",
            "size",
            "batch",
            "ms/img",
            "GFLOP/img",
            "GFLOP/s",
            "vs mm",
            "train step s",
            "train ms/sample",
            "G MB fp32/fp16",
        ):
            t.add_column(c, justify="left" if c == "model" else "right")
        for name, m in entry["models"].items():
            for b, r in m["inference"].items():
                t.add_row(
                    name,
                    str(m["size"]),
                    b.removeprefix("batch"),
                    f"{r['ms_per_image']:.1f}",
                    f"{r['gflop_per_image']:.3f}",
                    f"{r['gflops']:.1f}",
                    f"{r['ratio_to_mm']:.0%}",
                    f"{m.get('train_step_s_batch1', float('nan')):.3f}",
                    f"{m.get('train_ms_per_sample', float('nan')):.1f}",
                    f"{m['G_fp32_MB']:.1f}/{m['G_fp16_MB']:.1f}",
                )
                if "bf16" in r:
                    bf = r["bf16"]
                    t.add_row(
                        f"{name} bf16",
                        str(m["size"]),
                        b.removeprefix("batch"),
                        f"{bf['ms_per_image']:.2f}",
                        "",
                        f"{bf['gflops']:.1f}",
                        "",
                        f"err {bf['stiffness_err_0_255']:.2f}/255",
                        "",
                        "",
                    )
        console.print(t)
    from gentlegrasp.io import atomic_write_text

    atomic_write_text(args.out, json.dumps(report, indent=1) + "\n")
    console.print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
