"""Default stiffness estimators: a stiffness-blind baseline and the simulator's oracle."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from ..config import StrictModel
from ..hookspecs import hookimpl
from ..types import Frame, StiffnessMap


class ConstantConfig(StrictModel):
    value: float = Field(default=0.5, ge=0.0, le=1.0, description="stiffness everywhere")


class ConstantEstimator:
    """Uniform stiffness map: a stiffness-blind baseline (stiffness_fge then behaves like FGE)."""

    def __init__(self, config: ConstantConfig | None = None) -> None:
        self.value = (config or ConstantConfig()).value

    def estimate(self, frame: Frame) -> StiffnessMap:
        return StiffnessMap(np.full(frame.shape, self.value, np.float32), source="constant")


class GroundTruthEstimator:
    """The simulator's ground-truth stiffness map carried on the frame: the oracle."""

    #: Needs Frame.stiffness_gt, which only a simulated sensor on a backend provides.
    needs_backend = True
    #: Handed Frame.stiffness_gt (and segmentation) at all: an oracle, labelled so in tables.
    needs_ground_truth = True

    def estimate(self, frame: Frame) -> StiffnessMap:
        if frame.stiffness_gt is None:
            raise ValueError(
                "estimator 'ground_truth': this frame carries no ground-truth stiffness map "
                "(Frame.stiffness_gt is None); it needs a simulated sensor, e.g. sensor type 'sr305' "
                "on a simulator backend"
            )
        return StiffnessMap(frame.stiffness_gt.astype(np.float32, copy=True), source="ground_truth")


@hookimpl
def register_stiffness_estimators(register) -> None:
    register(
        "constant",
        ConstantEstimator,
        config=ConstantConfig,
        description=ConstantEstimator.__doc__.splitlines()[0],
    )
    register(
        "ground_truth",
        GroundTruthEstimator,
        description=GroundTruthEstimator.__doc__.splitlines()[0],
    )
