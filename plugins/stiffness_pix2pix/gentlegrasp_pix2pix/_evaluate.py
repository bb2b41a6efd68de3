"""Table-1 evaluation of a checkpoint on a dataset folder (paper §4.1)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from ._metrics import mssim_regions, rmse_255, ssim_gaussian

__all__ = ["PAPER_TABLE1", "evaluate_checkpoint"]

#: Paper Table 1 (RMSE on 0-255, MSSIM over N = 100 regions).
PAPER_TABLE1 = {"rgb": {"rmse": 47.68, "mssim": 0.7250}, "depth": {"rmse": 32.91, "mssim": 0.8552}}


def evaluate_checkpoint(
    data: str | Path,
    checkpoint: str | Path,
    *,
    device: str = "auto",
    batch_size: int = 8,
    max_samples: int | None = None,
    depth_source: str | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Predict every sample of ``data`` with ``checkpoint`` and compute the metrics.

    The prediction (at the model's size) is resized back to the sample's H x W and compared
    with ``stiffness.png`` there; both are on the 0-255 scale (prediction = 255 * S_pre, not
    rounded). ``depth_source`` defaults to the one the checkpoint was trained with.

    Returns:
        ``{"checkpoint", "data", "input", "n", "depth_source", "seconds", "metrics":
        {"rmse", "rmse_pooled", "rmse_items", "mssim", "ssim"}, "per_sample": [...]}``;
        ``rmse``/``mssim``/``ssim`` are means of the per-image values, ``rmse_pooled`` is eq. 11
        over all pixels of all images, ``rmse_items`` over ground-truth item pixels (s > 0).
    """
    from ._data import StiffnessDataset, resize_plane
    from ._estimator import Pix2StiffnessConfig, Pix2StiffnessEstimator

    t0 = time.perf_counter()
    est = Pix2StiffnessEstimator(
        Pix2StiffnessConfig(checkpoint=str(checkpoint), device=device, batch_size=batch_size)
    )  # type: ignore[arg-type]
    cfg = est.model_config
    trained = est.checkpoint_info.get("trained", {})
    src = depth_source or trained.get("depth_source") or "auto"
    ds = StiffnessDataset(data, cfg, depth_source=src, max_samples=max_samples, cache=False)
    per: list[dict[str, Any]] = []
    sq_sum, px, sq_items, px_items = 0.0, 0, 0.0, 0
    prog = None
    if progress:
        from rich.progress import Progress

        prog = Progress(transient=True)
        prog.start()
        task = prog.add_task(f"evaluate {est.checkpoint_path.name}", total=len(ds))
    try:
        for s in range(0, len(ds), batch_size):
            idx = list(range(s, min(s + batch_size, len(ds))))
            x = np.stack([ds.base(i)[0] for i in idx])
            y = est.predict(x)
            for i, yi in zip(idx, y, strict=True):
                gt = ds.read_target(i).astype(np.float64)
                pred = np.clip(resize_plane(yi, gt.shape), 0.0, 1.0).astype(np.float64) * 255.0
                d2 = (gt - pred) ** 2
                items = gt > 0
                sq_sum += float(d2.sum())
                px += d2.size
                sq_items += float(d2[items].sum())
                px_items += int(items.sum())
                per.append(
                    {
                        "sample": ds.dirs[i].name,
                        "rmse": rmse_255(gt, pred),
                        "mssim": mssim_regions(gt, pred),
                        "ssim": ssim_gaussian(gt, pred),
                        "rmse_items": float(np.sqrt(d2[items].mean())) if items.any() else None,
                    }
                )
            if prog is not None:
                prog.update(task, advance=len(idx))
    finally:
        if prog is not None:
            prog.stop()
    metrics = {
        "rmse": float(np.mean([p["rmse"] for p in per])),
        "rmse_pooled": float(np.sqrt(sq_sum / px)),
        "rmse_items": float(np.sqrt(sq_items / px_items)) if px_items else None,
        "mssim": float(np.mean([p["mssim"] for p in per])),
        "ssim": float(np.mean([p["ssim"] for p in per])),
    }
    return {
        "checkpoint": str(est.checkpoint_path),
        "data": str(Path(data)),
        "dataset_split": ds.meta.get("split"),
        "input": cfg.input,
        "model": cfg.model_dump(mode="json"),
        "n": len(per),
        "depth_source": ds.depth_source,
        "seconds": time.perf_counter() - t0,
        "metrics": metrics,
        "definitions": {
            "rmse": "eq. 11 on 0-255, mean over images",
            "rmse_pooled": "eq. 11 on 0-255 over all pixels of all images",
            "rmse_items": "eq. 11 on 0-255 over ground-truth pixels with s > 0",
            "mssim": "eq. 12: mean SSIM of 10x10 = 100 evenly divided regions, global region statistics, "
            "C1=(0.01*255)^2, C2=(0.03*255)^2, population variances; mean over images",
            "ssim": "Wang et al. 2004 sliding-window SSIM: Gaussian 11x11, sigma 1.5, population covariance, "
            "same C1/C2, mean over valid windows (= skimage gaussian_weights=True, use_sample_covariance=False); "
            "mean over images",
        },
        "per_sample": per,
    }
