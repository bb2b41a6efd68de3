"""``gentlegrasp run CONFIG --view``: a viewer served while the pipeline runs, updated as each
stage finishes (the captured cloud, then the stiffness map, the candidates and the outcome),
and switched to the written result folder at the end."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..pipeline import frame_arrays
from ..types import Frame, GraspCandidate, GraspOutcome, GripperSpec, StiffnessMap
from .sources import Collection, Pick, Scene
from .text import PanelText


class LiveView:
    """A viser server showing a pipeline run as it progresses."""

    def __init__(
        self,
        gripper: GripperSpec,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        out: str | Path | None = None,
        scorer: str = "run",
    ):
        """``out``: the run's OUT (the panel's Data line names it); ``scorer``: the label of
        its pick, the name the written result shows (``result.json``'s scorer type)."""
        from ..viewer import start_server

        self.server, self.url = start_server(host, port)
        self.gripper = gripper
        self.out = Path(out) if out is not None else None
        self.scorer = scorer
        self.scored = False  # whether the score stage has finished
        self.frame: Frame | None = None
        self.stiffness: StiffnessMap | None = None
        self.cands: list[GraspCandidate] = []
        self.outcome: GraspOutcome | None = None
        self.log: list[str] = []
        self.status: Any = None
        self.view: Any = None
        self._status("waiting for the first stage")

    def _status(self, line: str) -> None:
        self.log.append(line)
        text = "**run**  \n" + "  \n".join(self.log[-12:])
        if self.status is None:
            self.status = PanelText(self.server.gui, text, order=-1)
        else:
            self.status.content = text

    def progress(self, step: str, seconds: float) -> None:
        self._status(f"{step} done in {seconds:.2f} s")

    def observe(self, step: str, value: Any) -> None:
        """Keep the stage's output and redraw (never raises: the run goes on)."""
        try:
            if step == "capture" and isinstance(value, Frame):
                self.frame = value
            elif step == "estimate" and isinstance(value, StiffnessMap):
                self.stiffness = value
            elif step == "score" and isinstance(value, list):
                self.cands = [c for c in value if isinstance(c, GraspCandidate)]
                self.scored = True
            elif step == "execute" and isinstance(value, GraspOutcome):
                self.outcome = value
            else:
                return
            if self.frame is not None:
                self._redraw()
        except Exception as e:  # noqa: BLE001 - the viewer must not break the run
            self._status(f"(viewer: could not show {step}: {type(e).__name__}: {e})")

    def _redraw(self) -> None:
        assert self.frame is not None
        result = {
            "candidates": [c.to_dict() for c in self.cands[:20]],
            "outcome": self.outcome.to_dict() if self.outcome else None,
        }
        if not self.scored:
            result["waiting_for"] = "score"  # the panel says so, not "no candidate found"
        note = "the stages finished so far; OUT is written when the run finishes"
        sc = Scene("live", frame_arrays(self.frame, self.stiffness), self.gripper,
                   {self.scorer: Pick(self.scorer, result)}, note=note)  # fmt: skip
        root = self.out if self.out is not None else Path("(not written yet)")
        self._show(Collection("run (live)", root, ["live"], {"live": lambda: sc}))

    def _show(self, col: Collection) -> None:
        """Show ``col``: built on the first stage, then updated in place, keeping what the
        user set (colouring, point size, density, camera, rank, ...; ``SceneView.replace``)."""
        from ..viewer import build_scene

        first = self.view is None
        self.view = build_scene(self.server, col, keep=not first)["view"]
        if first:  # the panel was built anew: the log goes back on top of it
            self.status = None
            self._status(self.log.pop() if self.log else "")

    def show_folder(self, folder: str | Path) -> None:
        """Switch to the written result folder (keeping what the user set)."""
        from .sources import open_folder

        self._show(open_folder(folder))
        self._status(f"finished: showing {folder}")
