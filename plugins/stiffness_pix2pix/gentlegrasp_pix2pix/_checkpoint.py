"""Checkpoints: safetensors for every tensor + JSON for everything else. Nothing is pickled.

A checkpoint is ``NAME.safetensors`` with

* tensors ``G.<param>`` (generator state dict), and for training states also ``D.<param>``,
  ``optimizer_G.<index>.<slot>`` / ``optimizer_D.<index>.<slot>`` (Adam ``step``, ``exp_avg``,
  ``exp_avg_sq`` per parameter index) and ``rng.torch`` (the torch CPU generator state);
* header metadata ``format`` = ``gentlegrasp.pix2stiffness/1``, ``kind`` (``model`` or
  ``train_state``) and ``info``: a JSON string with the model config (and for training states
  the training config, epoch/step counters, numpy and Python RNG states).

Next to it ``NAME.json`` holds the same ``info`` (pretty-printed, for people) plus the file's
SHA-256 (no file name, so the pair can be copied or renamed together). Loading reads the
safetensors file only, so a stale or missing JSON cannot mislead it.
Both files are written atomically (temp file + rename), the tensors first. The header's
metadata keys are written in sorted order, so identical checkpoints are identical files (the
same SHA-256, which evaluation manifests record).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from ._config import (
    FLOAT_DTYPES,
    ModelConfig,
    checked_model_config,
    dtype_error,
    parse_checkpoint_info,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "MAX_ABS_WEIGHT",
    "FLOAT_DTYPES",
    "Checkpoint",
    "check_dtype",
    "check_finite_tensors",
    "load_checkpoint",
    "resolve_checkpoint_path",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "gentlegrasp.pix2stiffness/1"

#: Largest weight magnitude a checkpoint may hold. Trained pix2pix weights are O(1) (the
#: shipped default's largest value, a BatchNorm running variance, is 54); values beyond this
#: bound make float32 activations overflow to inf and the outputs NaN, so they are refused.
MAX_ABS_WEIGHT = 1e6


@dataclass
class Checkpoint:
    """A loaded checkpoint: ``tensors`` by prefixed name, ``info`` the JSON metadata."""

    path: Path
    kind: str
    info: dict[str, Any]
    tensors: dict[str, torch.Tensor] = field(repr=False)

    @property
    def model_config(self) -> ModelConfig:
        return checked_model_config(self.info, self.path)

    def group(self, prefix: str) -> dict[str, torch.Tensor]:
        """Tensors whose names start with ``prefix + '.'``, with the prefix removed."""
        p = prefix + "."
        return {k[len(p) :]: v for k, v in self.tensors.items() if k.startswith(p)}


def resolve_checkpoint_path(path: str | Path) -> Path:
    """A run folder -> its ``model.safetensors``; ``X.json`` -> ``X.safetensors``."""
    p = Path(path)
    if p.is_dir():
        p = p / "model.safetensors"
    elif p.suffix == ".json":
        p = p.with_suffix(".safetensors")
    return p


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist"):
        return x.tolist()
    return x


def _metadata_in_order(data: bytes) -> bytes:
    """``data`` (a safetensors file) with its header's ``__metadata__`` keys sorted. safetensors
    writes them in the order of a Rust ``HashMap``, which differs from call to call, so two
    identical checkpoints were different files (review 30 D11: an evaluation's manifest, which
    records the checkpoint's sha256, refused a resume after an identical retraining). The
    tensor entries (sorted by the library: dtype, then name) and the data are kept as they are;
    the header is written as the library writes it (compact JSON, padded with spaces to a
    multiple of 8 bytes), so the result is the file the library writes when its order happens
    to be the sorted one."""
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + n])  # a dict keeps the entries' order
    if "__metadata__" in header:
        header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode("utf-8")
    text += b" " * (-len(text) % 8)
    return len(text).to_bytes(8, "little") + text + data[8 + n :]


def save_checkpoint(
    path: str | Path, tensors: dict[str, torch.Tensor], info: dict[str, Any], *, kind: str
) -> Path:
    """Write ``tensors`` + ``info`` to ``path`` (.safetensors) and its ``.json`` sidecar."""
    from safetensors.torch import save

    from gentlegrasp.io import atomic_write_bytes, atomic_write_text

    path = Path(path)
    if path.suffix != ".safetensors":
        raise ValueError(f"{path}: checkpoint file name must end in .safetensors")
    from gentlegrasp.types import json_problem

    info = _jsonable(info)
    problem = json_problem(info, "info")
    if problem is not None:  # strict JSON only: a bare NaN is refused by JSON readers
        raise ValueError(f"{path}: checkpoint not written: {problem}")
    clean = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    meta = {
        "format": CHECKPOINT_FORMAT,
        "kind": kind,
        "info": json.dumps(info, sort_keys=True, allow_nan=False),
    }
    data = _metadata_in_order(save(clean, metadata=meta))
    atomic_write_bytes(path, data)
    side = {
        "format": CHECKPOINT_FORMAT,
        "kind": kind,
        "sha256": hashlib.sha256(data).hexdigest(),
        "bytes": len(data),
        **info,
    }
    atomic_write_text(
        path.with_suffix(".json"),
        json.dumps(side, indent=1, sort_keys=True, allow_nan=False) + "\n",
    )
    return path


def load_checkpoint(
    path: str | Path, *, kinds: tuple[str, ...] = ("model", "train_state")
) -> Checkpoint:
    """Read a checkpoint (safetensors only; never unpickles). Errors name the file and problem."""
    from safetensors import SafetensorError, safe_open

    p = resolve_checkpoint_path(path)
    if not p.is_file():
        raise ValueError(f"{p}: checkpoint not found")
    try:
        with safe_open(str(p), framework="pt", device="cpu") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118 - safe_open API
    except (SafetensorError, OSError, RuntimeError, ValueError) as e:
        raise ValueError(
            f"{p}: not a readable safetensors checkpoint (truncated or corrupt?): {e}"
        ) from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(
            f"{p}: not a pix2stiffness checkpoint (metadata format {meta.get('format')!r}, "
            f"expected {CHECKPOINT_FORMAT!r})"
        )
    kind = meta.get("kind", "")
    if kind not in kinds:
        raise ValueError(f"{p}: checkpoint kind {kind!r}, expected one of {', '.join(kinds)}")
    info = parse_checkpoint_info(meta.get("info"), p)  # the error names the file and key
    check_finite_tensors(tensors, source=p)
    return Checkpoint(p, kind, info, tensors)


def check_finite_tensors(
    tensors: dict[str, torch.Tensor], *, source: Path, max_abs: float = MAX_ABS_WEIGHT
) -> None:
    """Refuse floating tensors holding NaN / inf, and network tensors (``G.*``, ``D.*``:
    weights and BatchNorm statistics) with values beyond ``max_abs`` (a damaged or diverged
    checkpoint would otherwise give NaN stiffness maps). Optimizer moments may be large and
    get only the finiteness check; RNG states are bytes, skipped."""
    for name, t in tensors.items():
        if not t.is_floating_point() or t.numel() == 0:
            continue
        bad = ~torch.isfinite(t)
        if bool(bad.any()):
            raise ValueError(
                f"{source}: tensor {name} holds {int(bad.sum())} non-finite value(s) (NaN/inf); "
                "the checkpoint is damaged or its training diverged"
            )
        if not name.startswith(("G.", "D.")):
            continue
        big = float(t.abs().max())
        if big > max_abs:
            raise ValueError(
                f"{source}: tensor {name} holds a value of magnitude {big:.3g}, beyond the "
                f"plausible bound {max_abs:g} for trained weights (damaged or diverged checkpoint)"
            )


def load_state_into(
    module: torch.nn.Module,
    state: dict[str, torch.Tensor],
    *,
    source: Path,
    what: str,
    prefix: str = "",
) -> None:
    """``module.load_state_dict(state)`` with a readable error on any key, shape or dtype
    mismatch (see :func:`check_dtype`); ``prefix`` (``"G."``) names the tensors as the file
    does."""
    own = module.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    shapes = [
        f"{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(v.shape)}"
        for k, v in own.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    if missing or unexpected or shapes:
        parts = []
        if shapes:
            parts.append(
                "shape mismatch " + "; ".join(shapes[:3]) + (" ..." if len(shapes) > 3 else "")
            )
        if missing:
            parts.append(f"{len(missing)} missing tensor(s), e.g. {missing[0]!r}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected tensor(s), e.g. {unexpected[0]!r}")
        raise ValueError(
            f"{source}: {what} weights do not match the configuration stored with them "
            f"(another configuration or a damaged file): " + "; ".join(parts)
        )
    for k, v in own.items():  # before load_state_dict casts it (I32 read as F32: review 23)
        check_dtype(f"{prefix}{k}", state[k], v.dtype, source=source)
    cast = {k: v.to(dtype=own[k].dtype) for k, v in state.items()}
    module.load_state_dict(cast, strict=True)


#: Safetensors' names of the dtypes (the file header's spelling).
_DTYPE_NAMES = {
    "float32": "F32",
    "float16": "F16",
    "bfloat16": "BF16",
    "float64": "F64",
    "int64": "I64",
    "int32": "I32",
    "int16": "I16",
    "int8": "I8",
    "uint8": "U8",
    "bool": "BOOL",
}


def dtype_name(dtype: torch.dtype) -> str:
    """``torch.float32`` -> ``F32``, as a safetensors header spells it."""
    name = str(dtype).removeprefix("torch.")
    return _DTYPE_NAMES.get(name, name.upper())


def check_dtype(name: str, t: torch.Tensor, want: torch.dtype, *, source: Path) -> None:
    """Refuse tensor ``name`` of a checkpoint whose dtype is not what the network's ``want``
    allows: a floating parameter / statistic takes F32, F16 or BF16 (values cast on load), any
    other (BatchNorm's I64 ``num_batches_tracked``) exactly ``want``. Integers relabelled as
    floats' bytes, or the reverse, loaded silently before (``load_state_dict`` casts): a
    saturated stiffness map. Commands check the same rule from the file's header before
    torch is imported (:func:`._config.header_dtype_problem`)."""
    got = dtype_name(t.dtype)
    allowed = FLOAT_DTYPES if want.is_floating_point else (dtype_name(want),)
    if got not in allowed:
        raise dtype_error(source, name, got, allowed)


def optimizer_tensors(opt: torch.optim.Optimizer, prefix: str) -> dict[str, torch.Tensor]:
    """Flatten an optimizer's per-parameter state into ``prefix.<index>.<slot>`` tensors."""
    out: dict[str, torch.Tensor] = {}
    for idx, st in opt.state_dict()["state"].items():
        for slot, val in st.items():
            if not isinstance(val, torch.Tensor):
                val = torch.tensor(val)
            out[f"{prefix}.{idx}.{slot}"] = val
    return out


def load_optimizer_tensors(
    opt: torch.optim.Optimizer, flat: dict[str, torch.Tensor], *, source: Path, what: str
) -> None:
    """Inverse of :func:`optimizer_tensors`; hyper-parameters (param_groups) stay as built."""
    sd = opt.state_dict()
    n_params = len(sd["param_groups"][0]["params"]) if sd["param_groups"] else 0
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, val in flat.items():
        idx_s, _, slot = key.partition(".")
        try:
            idx = int(idx_s)
        except ValueError:
            raise ValueError(f"{source}: malformed optimizer tensor name {what}.{key}") from None
        if idx >= n_params:
            raise ValueError(
                f"{source}: {what} state for parameter {idx}, but the model has {n_params}"
            )
        state.setdefault(idx, {})[slot] = val
    params = [p for g in opt.param_groups for p in g["params"]]
    for idx, st in state.items():
        for slot in ("exp_avg", "exp_avg_sq"):
            if slot in st:
                check_dtype(f"{what}.{idx}.{slot}", st[slot], params[idx].dtype, source=source)
            if slot in st and st[slot].shape != params[idx].shape:
                raise ValueError(
                    f"{source}: {what} state {idx}.{slot} has shape {tuple(st[slot].shape)}, "
                    f"parameter has {tuple(params[idx].shape)}"
                )
    opt.load_state_dict({"state": state, "param_groups": sd["param_groups"]})
