"""Option models of pix2stiffness (pydantic, no torch import) and the named presets.

Names follow pytorch-CycleGAN-and-pix2pix (``ngf``, ``ndf``, ``n_layers_D``, ``norm``,
``num_downs``, ``lambda_L1``, ``lr``, ``beta1``, ``n_epochs``, ``n_epochs_decay``,
``use_dropout``, ``gan_mode``, ``init_type``, ``init_gain``) so users of that code know them.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import ConfigDict, Field, field_validator, model_validator

from gentlegrasp.config import StrictModel  # refuses a boolean for a number (batch_size: true)

__all__ = [
    "INPUT_CHANNELS",
    "MAX_THREADS",
    "PRESETS",
    "AugmentConfig",
    "ModelConfig",
    "PreprocessOptions",
    "TrainConfig",
    "model_config_from_preset",
]

#: Input modality -> number of generator input channels (output is always 1 channel).
INPUT_CHANNELS: dict[str, int] = {"depth": 1, "rgb": 3, "rgbd": 4}

#: The most torch CPU threads ``--threads`` and the estimator's ``threads`` take: torch starts
#: every one of them (100,000 ended in ``can't start new thread`` and a segfault).
MAX_THREADS = 256

#: Every option model here refuses NaN and +-inf for float options (``lambda_L1: inf`` would
#: otherwise pass ``ge=0`` and make every weight non-finite after one step).
_FINITE = ConfigDict(allow_inf_nan=False)

# Upper bounds of the float options that have no natural one (review 23 D5: `--l1-item-weight
# 1e308` ended in torch's "value cannot be converted to type float without overflow", exit 1,
# `--lambda-L1 1e308` / `--lr 1e308` in a non-finite loss after the first step). G's L1 term is
# a mean of w * |G(x) - s| with |G(x) - s| <= 2 on the [-1, 1] scale, so it is at most
# 2 * MAX_LAMBDA_L1 * MAX_L1_ITEM_WEIGHT = 2e7 and its gradients' squares (Adam's second moment)
# stay far below float32's 3.4e38; Adam moves a weight by about lr per step, so lr <= 1 keeps
# the first steps' weights finite (a run that diverges later is stopped by the loss check).
#: Largest ``lambda_L1`` (the reference uses 100).
MAX_LAMBDA_L1 = 1e4
#: Largest ``l1_item_weight`` (the tables use 4 and 10).
MAX_L1_ITEM_WEIGHT = 1e3
#: Largest Adam learning rate ``lr`` (the reference uses 2e-4).
MAX_LR = 1.0
#: Largest ``init_gain`` (the reference's normal init uses 0.02, xavier / orthogonal 1; a
#: ReLU gain ``torch.nn.init.calculate_gain('relu')`` is sqrt(2), review 27 D1). A training
#: bound only: a checkpoint's ``init_gain`` is never checked on load.
MAX_INIT_GAIN = 10.0
#: The ``ModelConfig`` options that only the first weight initialisation reads: a checkpoint's
#: values are not checked on load (they play no part at inference, review 27 D1).
TRAINING_ONLY_MODEL_OPTIONS = ("init_type", "init_gain")
#: Largest ``depth_near`` / ``depth_far`` in metres (float32 depth beyond ~3e38 is inf).
MAX_DEPTH_M = 100.0


class PreprocessOptions(StrictModel):
    """Depth preprocessing (paper §5), applied identically in training and inference.

    Missing pixels (NaN, or 0 in a dataset PNG) are filled by Oliveira's fast digital
    inpainting (``inpaint``), then the depth is contrast-emphasised to [0, 1], near = 1
    (``contrast``); without contrast emphasis the depth is mapped linearly with
    ``(depth_far - d) / (depth_far - depth_near)`` and clipped.
    """

    model_config = _FINITE

    inpaint: bool = True
    inpaint_iterations: int = Field(default=100, ge=1, le=10000)
    contrast: bool = True
    contrast_mode: Literal["percentile", "height"] = Field(
        default="percentile",
        description="percentile: 1-99 percentile stretch of the image (scale-free); height: "
        "height above the support over `height_range` metres (keeps absolute heights)",
    )
    height_range: float = Field(
        default=0.3, gt=0.0, le=2.0, description="m, for contrast_mode height"
    )
    depth_near: float = Field(
        default=0.2, ge=0.0, le=MAX_DEPTH_M, description="m, used when contrast is off"
    )
    depth_far: float = Field(
        default=1.0, gt=0.0, le=MAX_DEPTH_M, description="m, used when contrast is off"
    )

    @model_validator(mode="after")
    def _check_range(self) -> PreprocessOptions:
        if self.depth_far <= self.depth_near:
            raise ValueError(
                f"depth_far ({self.depth_far}) must exceed depth_near ({self.depth_near})"
            )
        return self


class ModelConfig(StrictModel):
    """What defines a pix2stiffness network; stored in every checkpoint.

    ``size`` is the square working resolution (frames are resized to it and the prediction
    resized back); it must be a multiple of ``2 ** num_downs``.
    """

    model_config = _FINITE

    preset: str | None = None
    input: Literal["depth", "rgb", "rgbd"] = "depth"
    size: int = Field(default=256, ge=32, le=2048)
    ngf: int = Field(default=64, ge=1, le=512)
    ndf: int = Field(default=64, ge=1, le=512)
    num_downs: int = Field(default=8, ge=5, le=10)
    n_layers_D: int = Field(default=3, ge=1, le=6)
    norm: Literal["batch", "instance", "none"] = "batch"
    use_dropout: bool = True
    dropout_scope: Literal["inner", "all"] = Field(
        default="inner",
        description="inner: dropout in the num_downs-5 innermost ngf*8 decoder blocks "
        "(reference); all: in every decoder block except the outermost (paper's wording)",
    )
    init_type: Literal["normal", "xavier", "kaiming", "orthogonal"] = "normal"
    init_gain: float = Field(default=0.02, gt=0.0, le=MAX_INIT_GAIN)
    preprocess: PreprocessOptions = Field(default_factory=PreprocessOptions)

    @property
    def input_nc(self) -> int:
        return INPUT_CHANNELS[self.input]

    @property
    def output_nc(self) -> int:
        return 1

    @model_validator(mode="after")
    def _check_size(self) -> ModelConfig:
        step = 2**self.num_downs
        if self.size % step:
            raise ValueError(
                f"size {self.size} must be a multiple of 2**num_downs = {step} "
                f"(e.g. {max(step, round(self.size / step) * step)})"
            )
        return self


#: Named presets (partial ModelConfig values). ``unet_256`` is the reference's netG
#: unet_256 + netD basic; ``paper`` is the seven-layer encoder/decoder at 256x256 with dropout
#: in all decoder blocks; ``cpu`` is the small default that trains on 2 CPU cores; ``cpu256`` is
#: ``cpu`` at the paper's 256x256 (the same layers and weight shapes, so the same 10.5 MB, with a
#: 2x2 bottleneck; about 3x the training time per sample).
PRESETS: dict[str, dict[str, Any]] = {
    "unet_256": {
        "size": 256,
        "ngf": 64,
        "ndf": 64,
        "num_downs": 8,
        "norm": "batch",
        "use_dropout": True,
    },
    "unet_128": {
        "size": 128,
        "ngf": 64,
        "ndf": 64,
        "num_downs": 7,
        "norm": "batch",
        "use_dropout": True,
    },
    "paper": {
        "size": 256,
        "ngf": 64,
        "ndf": 64,
        "num_downs": 7,
        "norm": "batch",
        "use_dropout": True,
        "dropout_scope": "all",
    },
    "cpu": {
        "size": 128,
        "ngf": 16,
        "ndf": 16,
        "num_downs": 7,
        "norm": "batch",
        "use_dropout": True,
    },
    "cpu256": {
        "size": 256,
        "ngf": 16,
        "ndf": 16,
        "num_downs": 7,
        "norm": "batch",
        "use_dropout": True,
    },
    "tiny": {"size": 32, "ngf": 4, "ndf": 4, "num_downs": 5, "n_layers_D": 2, "norm": "batch"},
}


def model_config_from_preset(preset: str | None = None, **overrides: Any) -> ModelConfig:
    """A ModelConfig from a preset name plus explicit overrides (unknown preset: ValueError)."""
    values: dict[str, Any] = {}
    if preset is not None:
        if preset not in PRESETS:
            raise ValueError(
                f"unknown pix2stiffness preset {preset!r}; choose one of {', '.join(PRESETS)}"
            )
        values.update(PRESETS[preset])
        values["preset"] = preset
    values.update({k: v for k, v in overrides.items() if v is not None})
    return ModelConfig.model_validate(values)


class AugmentConfig(StrictModel):
    """Training augmentation (per-sample random draws seeded by (seed, epoch, index)).

    Geometric ops act on input and target alike. ``holes_prob``: chance of punching
    1..``holes_max`` elliptic dropout holes (radius up to ``holes_radius`` of the image side)
    into the depth before inpainting, like an SR305 loses returns. ``depth_scale`` /
    ``depth_offset``: after contrast emphasis the [0, 1] depth is mapped
    ``x * U(1 - s, 1 + s) + U(-o, o)`` and clipped (before it, they would cancel out in the
    percentile stretch). ``rgb_jitter``: brightness/contrast jitter of RGB inputs.
    """

    model_config = _FINITE

    enabled: bool = True
    hflip: bool = True
    vflip: bool = True
    rot90: bool = True
    holes_prob: float = Field(default=0.5, ge=0.0, le=1.0)
    holes_max: int = Field(default=4, ge=0, le=64)
    holes_radius: float = Field(default=0.06, ge=0.0, le=0.5)
    depth_scale: float = Field(default=0.05, ge=0.0, le=0.5)
    depth_offset: float = Field(default=0.03, ge=0.0, le=0.5)
    rgb_jitter: float = Field(default=0.1, ge=0.0, le=0.5)


class TrainConfig(StrictModel):
    """Everything about a training run (stored in the run's checkpoints)."""

    model_config = _FINITE

    model: ModelConfig = Field(default_factory=ModelConfig)
    gan_mode: Literal["vanilla", "lsgan"] = "vanilla"
    lambda_L1: float = Field(default=100.0, ge=0.0, le=MAX_LAMBDA_L1)
    l1_item_weight: float = Field(
        default=1.0,
        ge=1.0,
        le=MAX_L1_ITEM_WEIGHT,
        description="factor on the L1 term of ground-truth item pixels (target stiffness > 0); "
        "the loss stays the mean over all pixels, so the background term keeps its scale; "
        "1 = the plain L1 of pix2pix",
    )
    lr: float = Field(default=2e-4, gt=0.0, le=MAX_LR)
    beta1: float = Field(default=0.5, ge=0.0, lt=1.0)
    beta2: float = Field(default=0.999, ge=0.0, lt=1.0)
    n_epochs: int = Field(default=100, ge=0, description="epochs at the initial learning rate")
    n_epochs_decay: int = Field(default=100, ge=0, description="epochs of linear decay to 0")
    batch_size: int = Field(default=1, ge=1, le=1024)
    seed: int = Field(default=0, ge=0, le=2**63 - 1)
    depth_source: Literal["auto", "noisy", "ideal"] = Field(
        default="auto",
        description="depth_noisy.png (noisy), depth.png (ideal), auto: noisy if present",
    )
    max_samples: int | None = Field(default=None, ge=1)
    init_generator: str | None = Field(
        default=None,
        description="model .safetensors or run folder whose generator weights start a new run "
        "(fine-tuning; the U-Net is fully convolutional, so the `cpu` 128 px weights fit "
        "`cpu256`: same input, ngf and num_downs, any size); not read on resume",
    )
    augment: AugmentConfig = Field(default_factory=AugmentConfig)
    save_every_steps: int | None = Field(default=None, ge=1)
    sample_images: int = Field(
        default=4, ge=0, le=32, description="rows in each epoch's sample PNG"
    )

    @property
    def total_epochs(self) -> int:
        return self.n_epochs + self.n_epochs_decay

    @field_validator("init_generator")
    @classmethod
    def _init_generator_not_empty(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError(
                "empty path; expected a model .safetensors or a run folder, or leave it out"
            )
        return v

    @model_validator(mode="after")
    def _check_epochs(self) -> TrainConfig:
        if self.total_epochs < 1:
            raise ValueError("n_epochs + n_epochs_decay must be at least 1")
        return self


#: TrainConfig keys that may change when a run is resumed (extending or re-paced training).
RESUMABLE_CHANGES = frozenset({"n_epochs", "n_epochs_decay", "save_every_steps", "sample_images"})


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def config_differences(saved: TrainConfig, new: TrainConfig) -> list[str]:
    """``key: saved -> new`` for every setting that differs and may not change on resume."""
    a, b = _flatten(saved.model_dump(mode="json")), _flatten(new.model_dump(mode="json"))
    return [
        f"{k}: {a.get(k)!r} -> {b.get(k)!r}"
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k) and k not in RESUMABLE_CHANGES and k != "model.preset"
    ]


def saved_train_state(info: Any, path: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(train, state)`` of a training-state checkpoint's ``info``, checked for shape
    (readable errors naming ``path``)."""
    train_info = info.get("train") if isinstance(info, dict) else None
    st = info.get("state") if isinstance(info, dict) else None
    if not isinstance(train_info, dict) or not isinstance(train_info.get("model"), dict):
        raise ValueError(f"{path}: corrupt training state: 'info.train' is not a training config")
    need = {"epoch": int, "batch": int, "step": int, "n_samples": int, "rng": dict}
    if not isinstance(st, dict) or any(not isinstance(st.get(k), t) for k, t in need.items()):
        raise ValueError(
            f"{path}: corrupt training state: 'info.state' needs integer epoch, batch, step, "
            "n_samples and an rng object"
        )
    return train_info, st


def checked_model_config(info: Any, path: Any) -> ModelConfig:
    """The :class:`ModelConfig` of a checkpoint's metadata ``info`` (a dict), after checking the
    metadata that loading and ``evaluate`` read: ``info.model`` (each option's range, except the
    training-only :data:`TRAINING_ONLY_MODEL_OPTIONS`, which fall back to their defaults when
    invalid), and
    ``info.trained.item_stiffness_median`` when present (null, or a number in [0, 1]: a NaN
    there made ``stiffness_metrics.json`` invalid JSON, review 23 D4). Raises ``ValueError``,
    one line naming ``path``, the key, the value and what is allowed (review 23 D10: it was
    pydantic's multi-line text with a URL)."""
    import contextlib
    import math

    from pydantic import ValidationError

    from gentlegrasp.validation import format_validation_error, short_repr

    model = info.get("model") if isinstance(info, dict) else None
    if not isinstance(model, dict):
        raise ValueError(
            f"{path}: corrupt checkpoint metadata: 'info.model' must be a JSON object, "
            f"got {type(model).__name__}"
        )
    used = {k: v for k, v in model.items() if k not in TRAINING_ONLY_MODEL_OPTIONS}
    try:  # what inference uses (shapes, preprocessing); training-only options never refuse
        cfg = ModelConfig.model_validate(used)
    except ValidationError as e:
        msg = format_validation_error(e, ModelConfig, where="info.model")
        raise ValueError(f"{path}: invalid checkpoint metadata: {msg}") from None
    with contextlib.suppress(ValidationError):  # saved init options kept when valid
        cfg = ModelConfig.model_validate(model)
    trained = info.get("trained")
    if isinstance(trained, dict) and "item_stiffness_median" in trained:
        v = trained["item_stiffness_median"]
        ok = v is None or (
            isinstance(v, (int, float))
            and not isinstance(v, bool)
            and math.isfinite(v)
            and 0.0 <= v <= 1.0
        )
        if not ok:
            raise ValueError(
                f"{path}: invalid checkpoint metadata: info.trained.item_stiffness_median: "
                "expected null or a number 0-1 (the training set's median item stiffness), "
                f"got {short_repr(v)}"
            )
    return cfg


def checked_train_config(train_info: Any, path: Any) -> TrainConfig:
    """The :class:`TrainConfig` a training state's ``info.train`` holds; one ``ValueError`` line
    naming ``path``, the key, the value and what is allowed otherwise."""
    from pydantic import ValidationError

    from gentlegrasp.validation import format_validation_error

    try:
        return TrainConfig.model_validate(train_info)
    except ValidationError as e:
        msg = format_validation_error(e, TrainConfig, where="info.train")
        raise ValueError(f"{path}: invalid training config in checkpoint: {msg}") from None


#: What a floating tensor of a network may be stored as (cast to the network's on load:
#: ``--export-dtype float16`` writes F16); safetensors' spelling.
FLOAT_DTYPES = ("F32", "F16", "BF16")


def dtype_error(path: Any, name: str, got: str, allowed: tuple[str, ...]) -> ValueError:
    """The error for checkpoint tensor ``name`` stored as ``got`` (a safetensors dtype name)
    where ``allowed`` are the dtypes it may have: raised from the header before torch loads
    (:func:`header_dtype_problem`) and, for what the header cannot tell, by the loader."""
    return ValueError(
        f"{path}: tensor {name}: dtype {got}, expected {'/'.join(allowed)} "
        "(a damaged or foreign checkpoint)"
    )


def header_dtype_problem(header: dict[str, Any], path: Any) -> ValueError | None:
    """The first tensor of a checkpoint's safetensors ``header`` (the file's own JSON, read
    without torch) whose dtype no network of this plugin takes, as :func:`dtype_error`, else
    None. The rule is the loader's (``_checkpoint.check_dtype``) with the network's dtypes
    known by name: BatchNorm's ``num_batches_tracked`` is I64, every other ``G.`` / ``D.``
    tensor (weights, biases, running statistics) and Adam's ``exp_avg`` / ``exp_avg_sq``
    moments floating point (:data:`FLOAT_DTYPES`); other tensors (``rng.torch``, Adam's
    ``step``) are not checked here, as on load."""
    for name, t in header.items():
        if name == "__metadata__" or not isinstance(t, dict):
            continue
        if name.startswith(("G.", "D.")):
            integer = name.endswith(".num_batches_tracked")
        elif name.startswith(("optimizer_G.", "optimizer_D.")):
            if not name.endswith((".exp_avg", ".exp_avg_sq")):
                continue
            integer = False
        else:
            continue
        allowed = ("I64",) if integer else FLOAT_DTYPES
        got = t.get("dtype")
        if got not in allowed:
            return dtype_error(path, name, str(got), allowed)
    return None


def parse_checkpoint_info(raw: Any, path: Any) -> dict[str, Any]:
    """A checkpoint header's ``info`` string as a dict, its model config checked
    (:func:`checked_model_config`); ``ValueError`` naming ``path`` otherwise."""
    from gentlegrasp.io import loads_json
    from gentlegrasp.validation import parse_error_text

    try:
        info = loads_json(raw if isinstance(raw, str) else "")
    except (ValueError, RecursionError) as e:  # JSONDecodeError, a duplicate key, digit limit
        raise ValueError(f"{path}: corrupt checkpoint metadata ({parse_error_text(e)})") from None
    if not isinstance(info, dict):
        raise ValueError(
            f"{path}: corrupt checkpoint metadata: 'info' must be a JSON object, "
            f"got {type(info).__name__}"
        )
    checked_model_config(info, path)
    return info
