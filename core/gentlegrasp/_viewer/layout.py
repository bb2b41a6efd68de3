"""Write a scene folder that ``gentlegrasp view`` opens (see docs/viewer.md, "Layouts"):

    SCENE/frame.npz              the frame (pipeline.write_frame), shared by the scorers
    SCENE/SCORER/result.json     gentlegrasp.result/1: candidates (best first), chosen, outcome

Used by ``gentlegrasp demo`` (``OUT/scenes/ITEM-pK``); an evaluation can call it per scene.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from ..io import atomic_write_text
from ..types import Frame, GraspCandidate, GripperSpec, StiffnessMap

_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(name: str) -> str:
    """A folder name made of ``[A-Za-z0-9._-]`` (others become ``_``; never empty or dots)."""
    s = _SAFE.sub("_", name).strip(".") or "_"
    return s[:100]


def write_scene_folder(
    folder: str | Path,
    frame: Frame,
    stiffness: StiffnessMap | None,
    picks: dict[str, tuple[list[GraspCandidate], dict[str, Any] | None]],
    gripper: GripperSpec,
    *,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``folder/frame.npz`` and, per scorer label, ``folder/LABEL/result.json`` with its
    candidates (best first) and the outcome of candidate 0 (``GraspOutcome.to_dict`` or None).
    ``extra`` keys are added to every result.json. Returns ``folder``."""
    from ..pipeline import write_frame

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_frame(folder / "frame.npz", frame, stiffness)
    for label, (cands, outcome) in picks.items():
        d = {
            "format": "gentlegrasp.result/1",
            "scorer": label,
            "num_candidates": len(cands),
            "candidates": [c.to_dict() for c in cands],
            "chosen": cands[0].to_dict() if cands else None,
            "outcome": outcome,
            "gripper": dataclasses.asdict(gripper),
            "frame": "../frame.npz",
            **(extra or {}),
        }
        sub = folder / safe_name(label)
        sub.mkdir(exist_ok=True)
        atomic_write_text(sub / "result.json", json.dumps(d, indent=1))
    return folder
