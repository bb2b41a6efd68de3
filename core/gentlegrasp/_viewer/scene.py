"""The viser scene of ``gentlegrasp view``: a framed point cloud, the 2F-140 drawn for every
candidate (coloured by score, the selected one opaque, the others faded), camera buttons, the
stiffness colourings with legends and 2D maps, and the outcome panel."""

from __future__ import annotations

import contextlib
import math
import threading
from typing import Any

import numpy as np

from .._palette import distinct_colours
from .._validate import finite_float
from ..types import GraspCandidate
from . import colors
from .geometry import (
    UNIT_CUBE,
    camera_views,
    frustum_boxes,
    frustum_corners,
    gripper_boxes,
    transform,
)
from .sources import Collection, Scene, _number
from .text import PanelText

#: Opacity of the candidates that are not selected.
FADED = 0.22
#: Colour of the camera frustum's edges (RGB).
FRUSTUM_COLOUR = (210, 210, 225)
#: How every box (gripper parts, frustum edges) is drawn: instances of one unit cube, flat
#: shaded, no shadows. The opaque ones (the selected gripper, the frustum) share one shader
#: program; the faded grippers (per-instance opacities, transparent) need a second.
BOX_MATERIAL: dict[str, Any] = {
    "vertices": UNIT_CUBE[0],
    "faces": UNIT_CUBE[1],
    "lod": "off",
    "flat_shading": True,
    "cast_shadow": False,
    "receive_shadow": False,
}
#: Vertical field of view of the viewer's camera, radians.
VIEW_FOV = math.radians(50.0)
#: Width (canvas pixels) the GUI panel takes on the right of the canvas: viser's "medium"
#: control width (20 em = 320 px) and its 15 px margin on either side (measured in Chromium at
#: 1000, 1200 and 1600 px: the panel spans x = W - 335 to W - 15). The framed views frame the
#: scene in the part left of it.
PANEL_PX = 350
#: Narrower canvases (viser's mobile layout, below Mantine's xs breakpoint of 36 em) show the
#: panel as a bottom sheet: the whole width is framed.
PANEL_MIN_CANVAS_PX = 576
#: viser's client shows its own notification when the page's WebGL is a software renderer
#: (``BrowserWarning.tsx``: this id, at the canvas' top left, 8 lines tall, never closing on
#: its own): at 1000 x 700 it covered the framed camera frustum's apex. Every page is sent an
#: update of it (a no-op where the page has none: Mantine updates only a notification that is
#: shown): the same notice in two lines, above the framed scene, and closing after
#: ``SOFTWARE_NOTICE_S`` (or with its close button).
SOFTWARE_NOTICE_ID = "webgl-software-rendering"
SOFTWARE_NOTICE = ("Software WebGL (no GPU)", "The 3D view draws slower than on a GPU.")
#: Seconds the shortened notice stays (from the page's connection; after a cold page load
#: has settled, so the viewer benchmark's judged frames do not see it close).
SOFTWARE_NOTICE_S = 10.0
#: The canvas assumed until a page reports its own (viser's initial camera, "Reset View").
DEFAULT_CANVAS = (1200, 800)


def panel_share(width: int) -> float:
    """The share of a ``width``-pixel canvas the GUI panel covers (0 on a mobile layout)."""
    return 0.0 if width < PANEL_MIN_CANVAS_PX else min(PANEL_PX / width, 0.6)


#: What the cloud can be coloured by: value -> (label, array needed).
COLOUR_MODES = {
    "rgb": ("RGB", None),
    "stiffness": ("stiffness: estimated", "stiffness"),
    "stiffness_gt": ("stiffness: ground truth", "stiffness_gt"),
    "error": ("stiffness: |estimated - truth|", ("stiffness", "stiffness_gt")),
}
ALL = "all scorers (side by side)"


def _wxyz(R: np.ndarray) -> tuple[float, float, float, float]:
    from ..world.transforms import quat_wxyz

    q = quat_wxyz(R)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def item_mask(arrays: dict[str, np.ndarray]) -> np.ndarray | None:
    """(H, W) bool: pixels of items (segmentation > 0, else ground truth > 0), or None."""
    if "segmentation" in arrays:
        return arrays["segmentation"] > 0
    if "stiffness_gt" in arrays:
        return np.nan_to_num(arrays["stiffness_gt"]) > 0
    return None


def error_scale(arrays: dict[str, np.ndarray]) -> float:
    """Upper end of the |error| colour scale: the 99th percentile on items, at least 0.05."""
    err = stiffness_values(arrays, "error")
    v = err[np.isfinite(err)]
    return max(0.05, float(np.percentile(v, 99))) if v.size else 1.0


def stiffness_values(arrays: dict[str, np.ndarray], mode: str) -> np.ndarray:
    """(H, W) float values of a colouring mode (NaN = no value: off the items)."""
    mask = item_mask(arrays)
    if mode == "error":
        v = np.abs(arrays["stiffness"].astype(float) - arrays["stiffness_gt"].astype(float))
    else:
        v = arrays[mode].astype(float).copy()
    if mask is not None:
        v[~mask] = np.nan
    return v


def colour_image(arrays: dict[str, np.ndarray], mode: str) -> np.ndarray:
    """(H, W, 3) uint8 colours of ``mode``: the RGB image, or viridis stiffness on [0, 1]
    (|error| on [0, :func:`error_scale`]) with off-item pixels in :data:`colors.NO_VALUE`."""
    if mode == "rgb":
        return arrays["rgb"]
    hi = error_scale(arrays) if mode == "error" else 1.0
    return colors.apply(colors.VIRIDIS, stiffness_values(arrays, mode), 0.0, hi)


def modes_of(arrays: dict[str, np.ndarray]) -> list[str]:
    out = []
    for m, (_, need) in COLOUR_MODES.items():
        needs = (need,) if isinstance(need, str) else (need or ())
        if all(n in arrays for n in needs):
            out.append(m)
    return out


def to_candidate(c: dict[str, Any]) -> GraspCandidate:
    """A result.json candidate dict as a GraspCandidate (for drawing and metrics)."""
    ang = finite_float(c.get("angle_rad"))  # None: missing, NaN or a 400-digit int
    ang = math.radians(c["angle_deg"]) if ang is None else ang
    return GraspCandidate(
        int(c["row"]),
        int(c["col"]),
        min(max(ang, 0.0), math.pi * (1 - 1e-12)),
        max(float(c["opening_m"]), 1e-6),
        float(c["depth_m"]),
        float(c["score"]),
    )


def _fmt(v: Any, scale: float = 1.0, unit: str = "", spec: str = ".2f") -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if (f := finite_float(v)) is not None:
        return f"{f * scale:{spec}}{unit}"
    if isinstance(v, int):  # an int beyond float range (an edited file's 400 digits)
        return "n/a (not a finite number)"
    return "n/a" if v is None else str(v)[:60]


#: Why a candidate has no outcome (the Outcome folder's text).
NOT_EXECUTED = {
    "detect": "not executed (`gentlegrasp detect` plans grasps, it executes none)",
    "none": "nothing executed (no grasp candidate was found)",
    "rank": "not executed (only the chosen grasp, rank 0, of a run is executed)",
    "off": "not executed (execution was off: `execute.enabled: false` in the run's config)",
    "unknown": "not executed (the result records no outcome for it)",
    "live": "not executed yet (the run has not finished `execute`, or execution is off)",
    "waiting": "not executed yet (`run --view`: waiting for the `score` stage)",
}


def describe_outcome(o: dict[str, Any] | None, why: str = "rank") -> str:
    """Markdown of a GraspOutcome.to_dict, or (``o`` None) why there is none: a key of
    :data:`NOT_EXECUTED`."""
    if not isinstance(o, dict):
        return f"**outcome**: {NOT_EXECUTED[why]}"
    return "  \n".join(
        [
            f"**success** {_fmt(o.get('success'))} (reason: {_fmt(o.get('reason'))})",
            f"**l_c** {_fmt(o.get('l_c_m'), 1000, ' mm')}, **l_g** {_fmt(o.get('l_g_m'), 1000, ' mm')}",
            f"**deformation** {_fmt(o.get('deformation_rate_pct'), 1, ' %')}",
            f"**slip** close {_fmt(o.get('slip_close_m'), 1000, ' mm')}, "
            f"lift {_fmt(o.get('slip_lift_m'), 1000, ' mm')} (slipped: {_fmt(o.get('slipped'))})",
            f"**force** {_fmt(o.get('force_n'), 1, ' N', '.1f')}, "
            f"**item** {_fmt(o.get('item_name'))}",
        ]
    )


def _outcome_of(result: dict[str, Any], rank: int) -> dict[str, Any] | None:
    """The outcome of candidate ``rank`` of a pick: ``result["outcomes"][rank]`` when the pick
    lists one per candidate (an evaluation's attempts in order), else ``result["outcome"]`` for
    rank 0 (a run executes only its chosen grasp)."""
    per = result.get("outcomes")
    if isinstance(per, list):
        return per[rank] if rank < len(per) and isinstance(per[rank], dict) else None
    return result.get("outcome") if rank == 0 else None


class DrawnGripper:
    """One candidate's gripper as drawn: its boxes are instances of the two batched meshes of
    :class:`SceneView` (``batches``); ``opacity`` is the one they are drawn with (1 selected,
    :data:`FADED` the others, 0 hidden), ``visible`` whether they are drawn at all."""

    def __init__(self, view: SceneView, index: int) -> None:
        self.view, self.index = view, index

    @property
    def opacity(self) -> float:
        o = self.view.box_opacities()[self.view.box_owner == self.index]
        return float(o.max()) if o.size else 0.0

    @property
    def visible(self) -> bool:
        return self.opacity > 0


class SceneView:
    """The viewer state on one viser server (one per server, shared by its clients).

    The 3D scene is drawn from the view's own state (``colour_mode``, ``point_scale``,
    ``stride``, ``frustum_on``, ``scorer_mode``, ``only_selected``, ``selected``), never from
    the panel's widgets: the widgets show that state and their callbacks change it. So the
    first scene is drawn before the panel is built, with the panel's widgets created at their
    final values: a page that connects gets the scene's messages first and the panel's after
    them (viser replays its messages in the order they were sent), and no widget update is
    re-sent (docs/viewer.md, "Where a load's time goes": the order did not change the cold load
    time measurably)."""

    def __init__(self, server: Any, col: Collection) -> None:
        self.server, self.col = server, col
        self.lock = threading.RLock()
        #: the two batched meshes of all gripper boxes (others, selected), or [] when none
        self.batches: list[Any] = []
        #: one :class:`DrawnGripper` per candidate with a pose (the drawn grippers)
        self.grasps: list[DrawnGripper] = []
        self.cloud: Any = None
        self.frustum: Any = None
        self.frustum_pts: np.ndarray | None = None
        self.entries: list[dict[str, Any]] = []
        self.scene: Scene | None = None
        self.views: dict[str, Any] = {}  # framed for DEFAULT_CANVAS; per canvas: views_for
        self._views_by_canvas: dict[tuple[int, int], dict[str, Any]] = {}
        self.box_owner = np.zeros(0, int)
        self.box_arrays: tuple[np.ndarray, ...] | None = None
        self.selected = -1
        # what the scene is drawn with (the panel's widgets start from these values)
        self.modes = ["rgb"]
        self.colour_mode = "rgb"
        self.point_scale = 1.0
        self.frustum_on = True
        self.only_selected = False
        self.stride = 1
        self.density_options = ["every pixel"]
        self.density_choice: str | None = None  # a *Cloud points* the user chose, else None
        self.scorer_options = [ALL]
        self.scorer_mode = ALL
        self.entry_scorers: list[str] = []
        self.score_range = (0.0, 1.0)
        self._syncing = False  # the panel is being set from the state: its callbacks wait
        server.scene.reset()
        server.gui.reset()
        server.gui.configure_theme(dark_mode=True, show_share_button=False, control_width="medium")
        # software WebGL: no environment map, no shadows, and none of viser's default lights
        # (cascaded shadow-map lights: every lit shader compiles and shades slower); a
        # hemisphere light (no face of a gripper is black) and one directional light instead
        server.scene.configure_environment_map(None)
        server.scene.configure_default_lights(False, cast_shadow=False)
        server.scene.add_light_hemisphere(
            "/light",
            sky_color=(255, 255, 255),
            ground_color=(140, 140, 150),
            intensity=1.5,
            position=(0.0, 0.0, 1.0),
        )
        server.scene.add_light_directional("/light_sun", intensity=1.2, position=(0.3, -0.4, 1.0))
        sc, error = self._open(col.names[0])
        self.scene_name: str | None = None  # the name of the scene shown, None before one
        if sc is not None:
            self.scene_name = col.names[0]
            self._draw_scene(sc)  # the 3D scene first, then the panel (see the class docstring)
        self._build_gui()
        if sc is None:
            self.note.content = error

    # ---------------------------------------------------------------- GUI
    def _build_gui(self) -> None:
        """The panel, its widgets created with the values the scene is drawn with."""
        gui = self.server.gui
        col = self.col
        with gui.add_folder("Data"):
            self.scene_dd = gui.add_dropdown("Scene", col.names, initial_value=col.names[0])
            self.scorer_dd = gui.add_dropdown(
                "Scorer",
                self.scorer_options,
                initial_value=self.scorer_mode,
                visible=len(self.scorer_options) > 1,
            )
            self.note = PanelText(gui, self._note_text())
        with gui.add_folder("View"):
            self.view_btn = gui.add_button_group("Camera", ["framed", "top", "side", "sensor"])
            self.frustum_cb = gui.add_checkbox("Camera frustum", initial_value=self.frustum_on)
            self.colour = gui.add_dropdown("Colour by", self.modes, initial_value=self.colour_mode)
            self.psize = gui.add_slider("Point size", 0.25, 4.0, 0.25, self.point_scale)
            self.density = gui.add_dropdown(
                "Cloud points", self.density_options, initial_value=self.density_options[0]
            )
        n = len(self.entries)
        sel = max(self.selected, 0)
        with gui.add_folder("Candidates"):
            self.rank = gui.add_slider("Rank", 0, max(n - 1, 1), 1, sel, disabled=n <= 1)
            labels = self._labels()
            self.pick = gui.add_dropdown("Candidate", labels, initial_value=labels[sel])
            self.only = gui.add_checkbox("Show selected only", initial_value=self.only_selected)
            bar, legend = self._score_legend()
            self.score_bar = gui.add_image(
                colors.colour_bar(colors.PLASMA), label="score", format="png", visible=bar
            )
            self.score_legend = PanelText(gui, legend)
            self.info = PanelText(gui, self._info_text())
        with gui.add_folder("Outcome"):
            self.outcome = PanelText(gui, self._outcome_text())
        with gui.add_folder("Stiffness", expand_by_default=True):
            bar, legend = self._stiffness_legend()
            self.stiff_bar = gui.add_image(
                colors.colour_bar(colors.VIRIDIS), label="viridis", format="png", visible=bar
            )
            self.stiff_legend = PanelText(gui, legend)
            # the 2D maps are sent on demand (not with the first page: less to decode and lay
            # out before the first frame); once on, they follow the selection
            self.maps_cb = gui.add_checkbox(
                "2D maps", initial_value=False, disabled=not self._has_maps()
            )
            blank = np.zeros((8, 8, 3), np.uint8)
            self.maps = {
                m: gui.add_image(blank, label=COLOUR_MODES[m][0], visible=False, format="png")
                for m in ("stiffness", "stiffness_gt", "error")
            }

        on = self._on_update
        on(self.scene_dd, lambda: self.load_scene(self.scene_dd.value))
        on(self.scorer_dd, self._on_scorer)
        on(self.rank, lambda: self.select(int(self.rank.value)))
        on(self.pick, self._on_pick)
        on(self.only, self._on_only)
        on(self.colour, self._on_colour)
        on(self.maps_cb, self._draw_maps)
        on(self.psize, self._on_point_size)
        on(self.density, self._on_density)
        on(self.frustum_cb, self._on_frustum)

        @self.view_btn.on_click
        def _(event: Any) -> None:
            with self.lock:  # like every other caller: a scene switch replaces the views
                self.set_view(event.target.value, [event.client] if event.client else None)

    def _on_update(self, handle: Any, fn: Any) -> None:
        """Call ``fn()`` when ``handle`` changes, except while the panel is being set from the
        view's state (:meth:`_sync_panel`: the scene is drawn already)."""

        def cb(_e: Any) -> None:
            with self.lock:
                if not self._syncing:
                    fn()

        handle.on_update(cb)

    def _on_pick(self) -> None:
        labels = list(self.pick.options)
        if self.pick.value in labels and self.entries:
            self.rank.value = labels.index(self.pick.value)

    def _on_scorer(self) -> None:
        if self.scene is None or self.scorer_dd.value == self.scorer_mode:
            return
        self.scorer_mode = self.scorer_dd.value
        self._draw_candidates()
        self._sync_candidates_panel()

    def _on_only(self) -> None:
        self.only_selected = bool(self.only.value)
        self._restyle()

    def _on_colour(self) -> None:
        if self.colour.value in self.modes and self.colour.value != self.colour_mode:
            self.colour_mode = self.colour.value
            self._recolour()

    def _on_point_size(self) -> None:
        self.point_scale = float(self.psize.value)
        if self.cloud is not None:
            self._resize()

    def _on_density(self) -> None:
        stride = _stride_of(str(self.density.value))
        self.density_choice = str(self.density.value)
        if self.scene is not None and stride != self.stride:
            self.stride = stride
            self._redensify()

    def _on_frustum(self) -> None:
        self.frustum_on = bool(self.frustum_cb.value)
        if self.frustum is not None:
            self.frustum.visible = self.frustum_on
            # the framed views frame what is shown from now on (the cameras stay where they are)
            self._views_by_canvas = {}
            self.views = self.views_for(DEFAULT_CANVAS)

    def _sync_panel(self) -> None:
        """Set every widget and text of the panel from the view's state (after a scene was
        drawn); the widgets' callbacks do not draw anything meanwhile."""
        self._syncing = True
        try:
            self.colour.options = self.modes
            self.colour.value = self.colour_mode
            self.density.options = self.density_options
            self.density.value = _density_name(self.stride)
            self.scene_dd.options = self.col.names
            if self.scene_name is not None:
                self.scene_dd.value = self.scene_name
            self.maps_cb.disabled = not self._has_maps()
            self.scorer_dd.options = self.scorer_options
            self.scorer_dd.visible = len(self.scorer_options) > 1
            self.scorer_dd.value = self.scorer_mode
        finally:
            self._syncing = False
        self._legend()
        self._sync_candidates_panel()
        self.note.content = self._note_text()

    def _sync_candidates_panel(self) -> None:
        """The *Candidates* and *Outcome* folders from the drawn candidates and selection."""
        n = len(self.entries)
        self._syncing = True
        try:
            self.pick.options = self._labels()
            self.rank.max = max(n - 1, 1)
            self.rank.disabled = n <= 1
            self.rank.value = max(self.selected, 0)
            self.pick.value = self._labels()[max(self.selected, 0)]
        finally:
            self._syncing = False
        bar, legend = self._score_legend()
        self.score_bar.visible = bar
        self.score_legend.content = legend
        self._describe_selected()

    def _note_text(self) -> str:
        sc = self.scene
        return f"{self.col.kind}: `{self.col.root}`" + (
            f"  \n{sc.note}" if sc is not None and sc.note else ""
        )

    # ---------------------------------------------------------------- scene
    def _open(self, name: str) -> tuple[Scene | None, str]:
        """(scene ``name``, "") or (None, why it cannot be shown)."""
        from ..errors import UserError

        try:
            return self.col.scene(name), ""
        except UserError as e:
            return None, f"**cannot show {name}**: {e}"
        except Exception as e:  # noqa: BLE001 - a scene picked in the browser: viser's thread
            # would only log it; the panel says what failed instead (a bug, not bad input)
            return None, (
                f"**cannot show {name}**: {type(e).__name__}: {str(e)[:200]} (a bug in the "
                "viewer: please report it with the folder)"
            )

    def load_scene(self, name: str) -> None:
        """Show scene ``name``: cloud, frustum, framing, stiffness maps, candidates (the
        colouring, point size and frustum kept, the density and scorer reset)."""
        with self.lock:
            sc, error = self._open(name)
            if sc is None:
                # the shown scene stays, and so does its name in the dropdown
                if self.scene_name is not None and self.scene_dd.value != self.scene_name:
                    self._syncing = True
                    try:
                        self.scene_dd.value = self.scene_name
                    finally:
                        self._syncing = False
                self.note.content = error + (
                    f"  \nstill shown: {self.scene_name}" if self.scene_name is not None else ""
                )
                return
            self.scene_name = name
            self.density_choice = None
            self._draw_scene(sc)
            self._sync_panel()

    def replace(self, col: Collection) -> None:
        """Show ``col`` (its first scene) in place of what is shown, as a stage of ``run
        --view`` adds to the scene: everything the user set is kept (the colouring where the
        new scene has it, point size, the *Cloud points* choice, frustum, *Show selected
        only*, the scorer where the new scene has it, the selected rank where it exists, and
        the cameras, left where the users put them); only the 3D scene and the panel's texts
        are redrawn (the panel's widgets are not rebuilt)."""
        with self.lock:
            self.col = col
            sc, error = self._open(col.names[0])
            if sc is None:
                self.note.content = error
                return
            self.scene_name = col.names[0]
            keep_rank, keep_scorer = self.selected, self.scorer_mode
            self._draw_scene(sc, keep=True)
            if keep_scorer in self.scorer_options and keep_scorer != self.scorer_mode:
                self.scorer_mode = keep_scorer
                self._draw_candidates()
            if keep_rank > 0 and self.entries:
                self.selected = min(keep_rank, len(self.entries) - 1)
                self._restyle()
            self._sync_panel()

    def _draw_scene(self, sc: Scene, keep: bool = False) -> None:
        """Draw scene ``sc`` in 3D (cloud, frustum, framing, the first scorer's candidates)
        from the view's state; reads no widget. ``keep``: keep the user's *Cloud points*
        choice and leave the cameras where they are (:meth:`replace`)."""
        self.scene = sc
        a = sc.arrays
        sc_scene = self.server.scene
        self.modes = modes_of(a)
        if self.colour_mode not in self.modes:
            self.colour_mode = "rgb"
        K = a["K"]
        H, W = a["depth"].shape
        self.auto_stride = display_stride((H, W))
        self.density_options = _density_options(H, W, self.auto_stride)
        chosen = self.density_choice if keep else None
        self.stride = _stride_of(chosen) if chosen in self.density_options else self.auto_stride
        self.pts, self.ok = _backproject(a, self.stride)
        z = (
            np.nanmedian(a["depth"][np.isfinite(a["depth"])])
            if np.isfinite(a["depth"]).any()
            else 0.5
        )
        self.base_size = float(1.3 * z / K[0, 0])
        self.cloud = sc_scene.add_point_cloud(
            "/cloud",
            self.pts,
            self._cloud_colours(),
            point_size=self._point_size(),
            point_shape="square",
        )
        T = a["T_world_cam"]
        # the frustum's edges as thin opaque boxes, drawn with the selected gripper's
        # material (the same shader program: viser's frustum lines would be one more
        # program to compile on a cold page load in software WebGL)
        fov, aspect = float(2 * np.arctan(H / (2 * K[1, 1]))), float(W / H)
        fp, fq, fs = frustum_boxes(fov, aspect, 0.15 * z, 0.003 * z)
        #: the drawn frustum's apex and image corners in the world (framed with the cloud)
        self.frustum_pts = transform(T.astype(float), frustum_corners(fov, aspect, 0.15 * z))
        self.frustum = sc_scene.add_batched_meshes_simple(
            "/camera",
            batched_wxyzs=fq,
            batched_positions=fp,
            batched_scales=fs,
            batched_colors=np.tile(np.array(FRUSTUM_COLOUR, np.uint8), (len(fp), 1)),
            wxyz=_wxyz(T[:3, :3]),
            position=tuple(map(float, T[:3, 3])),
            visible=self.frustum_on,
            **BOX_MATERIAL,
        )
        self._views_by_canvas: dict[tuple[int, int], dict[str, Any]] = {}
        self.views = self.views_for(DEFAULT_CANVAS)
        ic = self.server.initial_camera
        v = self.views["initial"]
        ic.fov = VIEW_FOV
        ic.position, ic.look_at, ic.up = v.position, v.look_at, v.up
        if not keep:
            self.set_view("framed")
        picks = list(sc.picks)
        self.scorer_options = ([ALL] if len(picks) > 1 else []) + picks or ["(none)"]
        self.scorer_mode = self.scorer_options[0]
        self._draw_candidates()

    def views_for(self, canvas: tuple[int, int]) -> dict[str, Any]:
        """The camera views (:func:`camera_views`) of the scene on a ``canvas`` (W, H) pixels:
        its aspect, the scene framed left of the GUI panel (:func:`panel_share`); the framed
        ones show the cloud and, while it is on, the camera frustum."""
        if canvas not in self._views_by_canvas:
            W, H = canvas
            T = self.scene.arrays["T_world_cam"] if self.scene is not None else np.eye(4)
            self._views_by_canvas[canvas] = camera_views(
                self.pts,
                T,
                fov=VIEW_FOV,
                aspect=W / H,
                margin=1.1,
                panel=panel_share(W),
                show=self.frustum_pts if self.frustum_on else None,
            )
        return self._views_by_canvas[canvas]

    def set_view(self, which: str, clients: list[Any] | None = None) -> None:
        """Move the clients' cameras (all when ``clients`` is None) to view ``which``, framed
        for each client's canvas where it has reported one (:func:`track_canvases`)."""
        if not self.views:
            return
        sizes = canvases(self.server)
        for c in clients if clients is not None else self.server.get_clients().values():
            views = self.views_for(sizes[c.client_id]) if c.client_id in sizes else self.views
            v = views.get("initial" if which == "framed" else which)
            if v is None:
                continue
            fov = VIEW_FOV
            if which == "sensor":
                fov = self.sensor_fov(sizes.get(c.client_id, DEFAULT_CANVAS))
            with c.atomic():
                c.camera.fov = fov
                c.camera.position = v.position
                c.camera.look_at = v.look_at
                c.camera.up_direction = v.up

    def sensor_fov(self, canvas: tuple[int, int]) -> float:
        """Vertical field of view (radians) of the *sensor* view on a ``canvas`` (W, H): the
        sensor's own, 2 atan(H / 2 fy) from its intrinsics, so that the captured image fills
        the canvas' height; widened where the image is wider than the canvas (W / 2 fx over
        the canvas' aspect), so that all of it is on the canvas."""
        if self.scene is None:
            return VIEW_FOV
        K = self.scene.arrays["K"]
        H, W = self.scene.arrays["depth"].shape
        cw, ch = canvas
        t = max(H / (2 * float(K[1, 1])), W / (2 * float(K[0, 0])) / max(cw / max(ch, 1), 1e-6))
        return float(2 * math.atan(t))

    def _cloud_colours(self) -> np.ndarray:
        img = colour_image(self.scene.arrays, self.colour_mode)
        s = self.stride
        return np.ascontiguousarray(img[::s, ::s][self.ok], dtype=np.uint8)

    def _point_size(self) -> float:
        return self.base_size * self.stride * self.point_scale

    def _recolour(self) -> None:
        with self.lock:
            self.cloud.colors = self._cloud_colours()
            self._legend()

    def _resize(self) -> None:
        self.cloud.point_size = self._point_size()

    def _redensify(self) -> None:
        with self.lock:
            self.pts, self.ok = _backproject(self.scene.arrays, self.stride)
            self.cloud.points = self.pts
            self.cloud.colors = self._cloud_colours()
            self._resize()

    def _has_maps(self) -> bool:
        """Whether the drawn scene has a stiffness map (else *2D maps* is disabled)."""
        return any(m in self.modes for m in ("stiffness", "stiffness_gt", "error"))

    def _stiffness_legend(self) -> tuple[bool, str]:
        """(whether the viridis bar is shown, the legend's text) of the drawn scene."""
        has = [m for m in ("stiffness", "stiffness_gt", "error") if m in self.modes]
        if self.scene is None:
            return False, ""
        if not has:
            return False, "no stiffness map in this result (so no 2D maps either)"
        e = f"; |error| 0 to {error_scale(self.scene.arrays):.2f}" if "error" in has else ""
        bg = (
            "; grey = background (no item)"
            if item_mask(self.scene.arrays) is not None
            else "; no segmentation or true map here to tell the items from the background: "
            "the background is coloured by its estimated stiffness too"
        )
        return True, "viridis: stiffness 0 (soft, left) to 1 (hard, right)" + e + bg

    def _legend(self) -> None:
        bar, text = self._stiffness_legend()
        self.stiff_bar.visible = bar
        self.stiff_legend.content = text

    def _draw_maps(self) -> None:
        """The panel's 2D maps (estimated, true, |error|) with the selected grasp's pads, when
        the *2D maps* checkbox is on (else hidden, and nothing is sent)."""
        from .. import viz

        if self.scene is None:
            return
        a = self.scene.arrays
        sel = self.entries[self.selected] if 0 <= self.selected < len(self.entries) else None
        for m, h in self.maps.items():
            if m not in self.modes or not self.maps_cb.value:
                if h.visible:
                    h.visible = False
                continue
            img = colour_image(a, m)
            if sel is not None:
                c = to_candidate(sel["c"])
                img = viz.draw_grasps(
                    img,
                    [c],
                    px_per_m=float(a["K"][0, 0] / max(c.depth, 1e-6)),
                    finger_width=self.scene.gripper.finger_width,
                    finger_thickness=self.scene.gripper.finger_thickness,
                    colors=[(255, 60, 60)],
                )
            h.image = _thumbnail(img)
            h.visible = True

    # ---------------------------------------------------------------- candidates
    def _draw_candidates(self) -> None:
        """(Re)draw the candidates of ``scorer_mode``: every candidate of one scorer coloured
        by score, or each scorer's pick (rank 0) in the scorer's colour; the first selected."""
        with self.lock:
            for h in self.batches:
                h.remove()
            self.batches, self.grasps, self.entries = [], [], []
            sc = self.scene
            mode = self.scorer_mode
            if mode == ALL or not sc.picks:
                labels = list(sc.picks)
            else:
                labels = [mode if mode in sc.picks else next(iter(sc.picks))]
            self.entry_scorers = labels
            for k, lab in enumerate(labels):
                p = sc.picks[lab]
                cands = p.result.get("candidates", [])
                for r, c in enumerate(cands if mode != ALL else cands[:1]):
                    self.entries.append(
                        {
                            "label": lab,
                            "rank": r,
                            "c": c,
                            "outcome": _outcome_of(p.result, r),
                            "colour_index": k,
                        }
                    )
            scores = np.array([e["c"]["score"] for e in self.entries], float)
            lo, hi = (float(scores.min()), float(scores.max())) if len(scores) else (0.0, 1.0)
            self.score_range = (lo, hi)
            palette = distinct_colours(len(labels))  # one colour per scorer, any number
            for e in self.entries:
                if mode == ALL:
                    e["colour"] = palette[e["colour_index"]][1]
                else:  # one score (one candidate, or all alike): the top colour, no range
                    v, a, b = (e["c"]["score"], lo, hi) if hi > lo else (1.0, 0.0, 1.0)
                    e["colour"] = tuple(int(x) for x in colors.apply(colors.PLASMA, v, a, b))
            self._add_grippers()
            self.selected = 0 if self.entries else -1
            self._restyle()

    def _score_legend(self) -> tuple[bool, str]:
        """(whether the plasma bar is shown, the legend's text) of the drawn candidates."""
        if self.scene is None:
            return False, ""
        if self.scorer_mode == ALL:
            names = distinct_colours(len(self.entry_scorers))
            return False, "each scorer's pick (all drawn opaque): " + ", ".join(
                f"{names[k][0]} = {lab}" for k, lab in enumerate(self.entry_scorers)
            )
        if not self.entries:
            return False, ""
        lo, hi = self.score_range
        if hi <= lo:  # no range to show: the bar would read "X (left) to X (right)"
            n = len(self.entries)
            what = "one candidate" if n == 1 else f"all {n} candidates"
            return False, f"{what}, score {lo:.4g} (drawn in plasma's top colour)"
        return True, f"plasma: score {lo:.4g} (left) to {hi:.4g} (right)"

    def _labels(self) -> list[str]:
        return [self._label(i) for i in range(len(self.entries))] or ["(none)"]

    def _label(self, i: int) -> str:
        e = self.entries[i]
        return f"#{i}: {e['label']} rank {e['rank']}, score {e['c']['score']:.4f}"

    def _add_grippers(self) -> None:
        """Draw every candidate's gripper as boxes of two batched (instanced) unit cubes:
        ``/grasps/others`` (all candidates, faded; the selected one's boxes at opacity 0) and
        ``/grasps/selected`` (the selected candidate, opaque). Two scene nodes and two draw
        calls for any number of candidates; a click on a box selects its candidate."""
        pos, quat, size, col, owner = [], [], [], [], []
        for i, e in enumerate(self.entries):
            c = e["c"]
            if c.get("pose_world") is None:
                continue
            P = np.asarray(c["pose_world"], float)
            q = _wxyz(P[:3, :3])
            for b in gripper_boxes(float(c["opening_m"]), self.scene.gripper):
                pos.append(transform(P, np.asarray(b.centre, float)[None])[0])
                quat.append(q)
                size.append(b.size)
                col.append(e["colour"])
                owner.append(i)
        self.box_owner = np.asarray(owner, int)
        self.box_arrays = None
        if not owner:
            return
        self.box_arrays = (
            np.asarray(pos, np.float32),
            np.asarray(quat, np.float32),
            np.asarray(size, np.float32),
            np.asarray(col, np.uint8),
        )
        P_, Q_, S_, C_ = self.box_arrays
        others = self.server.scene.add_batched_meshes_simple(
            "/grasps/others",
            batched_wxyzs=Q_,
            batched_positions=P_,
            batched_scales=S_,
            batched_colors=C_,
            batched_opacities=np.full(len(owner), self._others_opacity(), np.float32),
            opacity=1.0,
            **BOX_MATERIAL,
        )
        k = self.box_owner == self.box_owner[0]
        sel = self.server.scene.add_batched_meshes_simple(
            "/grasps/selected",
            batched_wxyzs=Q_[k],
            batched_positions=P_[k],
            batched_scales=S_[k],
            batched_colors=C_[k],
            **BOX_MATERIAL,
        )

        @others.on_click
        def _(event: Any) -> None:
            j = event.instance_index
            if j is None or not 0 <= j < len(self.box_owner):
                return
            if self.only_selected:  # the others are hidden: nothing there to click
                return
            self.rank.value = int(self.box_owner[j])

        self.batches = [others, sel]
        self.grasps = [DrawnGripper(self, int(i)) for i in dict.fromkeys(self.box_owner.tolist())]

    def select(self, i: int) -> None:
        """Highlight candidate ``i`` (of the shown ones) and describe it."""
        with self.lock:
            n = len(self.entries)
            self.selected = int(min(max(i, 0), n - 1)) if n else -1
            self._restyle()
            if n and self.pick.value != self._label(self.selected):
                self.pick.value = self._label(self.selected)
            self._describe_selected()

    def _describe_selected(self) -> None:
        """The panel's text about the selected candidate, its outcome and 2D maps."""
        self.info.content = self._info_text()
        self.outcome.content = self._outcome_text()
        self._draw_maps()

    def _info_text(self) -> str:
        if self.scene is None:
            return ""
        if not self.entries:
            if self._waiting():
                return "Waiting for the `score` stage: the candidates appear when it finishes."
            return "No grasp candidate was found."
        return self._describe(self.entries[self.selected])

    def _waiting(self) -> bool:
        """Whether the shown scene is a live run's before its ``score`` stage finished (the
        pick's result says ``waiting_for: score``, :mod:`gentlegrasp._viewer.live`)."""
        return self.scene is not None and any(
            p.result.get("waiting_for") == "score" for p in self.scene.picks.values()
        )

    def _outcome_text(self) -> str:
        if self.scene is None:
            return ""
        if self.col.kind == "detect":
            return describe_outcome(None, "detect")
        if not self.entries:
            return describe_outcome(None, "waiting" if self._waiting() else "none")
        e = self.entries[self.selected]
        if e["outcome"] is not None:
            return describe_outcome(e["outcome"])
        if e["rank"] > 0:
            return describe_outcome(None, "rank")
        if self.col.kind == "run (live)":
            return describe_outcome(None, "live")
        cfg = self.scene.picks[e["label"]].result.get("config")
        ex = cfg.get("execute") if isinstance(cfg, dict) else None
        off = isinstance(ex, dict) and ex.get("enabled") is False
        return describe_outcome(None, "off" if off else "unknown")

    def box_opacities(self) -> np.ndarray:
        """(B,) opacity of every gripper box as drawn: 1 for the selected candidate's boxes
        (in ``/grasps/selected``), :data:`FADED` (1 side by side) or 0 (hidden) for the
        others'."""
        if self.box_arrays is None:
            return np.zeros(0)
        others, sel = self.batches
        on = self.box_owner == self.selected
        fade = np.asarray(others.batched_opacities) if others.visible else 0.0 * on
        return np.where(on, 1.0 if sel.visible else 0.0, fade)

    def _restyle(self) -> None:
        """Show the selected candidate opaque in ``/grasps/selected`` and fade (or, with
        *Show selected only*, hide) the others."""
        if self.box_arrays is None:
            return
        others, sel = self.batches
        on = self.box_owner == self.selected
        sel.visible = bool(on.any())
        if on.any():
            P_, Q_, S_, C_ = self.box_arrays
            with self.server.atomic():
                sel.batched_positions = P_[on]
                sel.batched_wxyzs = Q_[on]
                sel.batched_scales = S_[on]
                sel.batched_colors = C_[on]
        others.batched_opacities = np.where(on, 0.0, self._others_opacity()).astype(np.float32)
        others.visible = not self.only_selected

    def _others_opacity(self) -> float:
        """Opacity of the candidates that are not selected: :data:`FADED`, but opaque side by
        side (each scorer's pick, told apart by its colour, is found without stepping)."""
        return 1.0 if self.scorer_mode == ALL else FADED

    def _describe(self, e: dict[str, Any]) -> str:
        c = e["c"]
        attempt = c.get("attempt")
        head = f"**{e['label']}**, rank {e['rank']}" + (
            f" (attempt {attempt})" if isinstance(attempt, int) else ""
        )
        lines = [
            f"{head}: **score** {c['score']:.4f}",
            f"**pixel** ({c['row']}, {c['col']}), **angle** {c['angle_deg']:.1f} deg",
            f"**opening** {c['opening_m'] * 1000:.1f} mm, **fingertip depth** {c['depth_m'] * 1000:.1f} mm",
        ]
        info = c.get("info") or {}
        lines += _info_lines(info if isinstance(info, dict) else {})
        return "  \n".join(lines + self._stiffness_lines(c))

    def _stiffness_lines(self, c: dict[str, Any]) -> list[str]:
        """The mean of stiffness (eqs 13-14) of candidate ``c``, each number labelled with
        its map, its mask and where it comes from: the value the output recorded where it
        recorded one (the scorer's ``info.mean_stiffness`` on the map it got, masked by its
        contact image I_t; the evaluation's or demo's on the true map), else computed here on
        the shown frame as the scorer and the evaluation define it (the estimated map masked
        by the segmentation, as with ``contact_source: segmentation``; the true map, 0 off
        the items, unmasked); nothing is computed on a frame the grasp was not planned on."""
        a = self.scene.arrays
        attempt = c.get("attempt")
        later = isinstance(attempt, int) and attempt > 0  # clutter: a later capture, not kept
        rec = c.get("recorded") or {}
        out = []
        est = (c.get("info") or {}).get("mean_stiffness")
        if _number(est) is not None:
            out.append(
                f"**mean of stiffness, estimated map** {est:.4f} "
                "(recorded by the scorer: the map it got, on its contact image I_t)"
            )
        elif not later:
            # an evaluation's pick: its own estimator's map (every kept one is loaded)
            key = f"est__{c['estimator']}" if c.get("estimator") else "stiffness"
            mask = item_mask(a)
            how = "the segmentation" if "segmentation" in a else "the true map > 0"
            if key in a and mask is not None:
                m = self._mean_of_stiffness(c, a[key], mask)
                if m is not None:
                    out.append(
                        f"**mean of stiffness, estimated map** {m:.4f} (computed here, I_t = {how})"
                    )
            elif key in a:
                out.append(
                    "**mean of stiffness, estimated map**: n/a (no segmentation to tell the "
                    "items from the background)"
                )
        if "mean_of_stiffness_true" in rec:
            v = rec["mean_of_stiffness_true"]
            out.append(
                f"**mean of stiffness, true map** {_fmt(v, spec='.4f')} (recorded in {rec['by']})"
            )
        elif not later and "stiffness_gt" in a:
            m = self._mean_of_stiffness(c, a["stiffness_gt"], None)
            if m is not None:
                out.append(
                    f"**mean of stiffness, true map** {m:.4f} "
                    "(computed here, as the evaluation does)"
                )
        if later:
            out.append(
                f"**frame**: attempt {attempt} was planned on a later capture, after the "
                "previous attempts; the cloud and maps are the episode's first capture (the "
                "evaluation keeps no other), so nothing is computed on them for it"
            )
        return out

    def _mean_of_stiffness(
        self, c: dict[str, Any], stiffness: np.ndarray, contact: np.ndarray | None
    ) -> float | None:
        """:func:`gentlegrasp.metrics.mean_of_stiffness` of ``c`` on the shown frame (image
        scale fx / fingertip depth, as the evaluation), or None when it cannot be computed."""
        from ..metrics import mean_of_stiffness

        cand = to_candidate(c)
        try:
            return mean_of_stiffness(
                cand,
                np.nan_to_num(stiffness).astype(np.float32),
                px_per_m=float(self.scene.arrays["K"][0, 0] / max(cand.depth, 1e-6)),
                finger_width=self.scene.gripper.finger_width,
                contact=contact,
            )
        except (ValueError, IndexError):
            return None


#: Most numeric ``info`` keys the panel lists (the rest are counted: "... and N more").
MAX_INFO_KEYS = 16
#: ``info`` keys listed first: what the score is (``score_kind``) and a re-rank's pool score
#: (the graspability of its pool, where the shown score is the mean of stiffness).
INFO_FIRST = ("score_kind", "pool_score", "pool_rank", "graspability")


def _info_lines(info: dict[str, Any]) -> list[str]:
    """The panel's *scorer info* line: the score's kind (``score_kind``; a re-rank's is its
    pool's, named with its ``pool_score``) and the pool score first, then every numeric key
    in the scorer's order (``mean_stiffness`` has its own, labelled line); past
    :data:`MAX_INFO_KEYS` numbers the rest are counted, not dropped silently."""
    keys = [k for k in INFO_FIRST if k in info] + [k for k in info if k not in INFO_FIRST]
    kind = info.get("score_kind")
    kind = kind[:40] if isinstance(kind, str) and kind else None
    pooled = _number(info.get("pool_score")) is not None
    head = [f"score kind {kind}"] if kind and not pooled else []
    nums = [
        f"{k}{f' ({kind})' if k == 'pool_score' and kind else ''} {info[k]:.4g}"
        for k in keys
        if k != "mean_stiffness" and _number(info[k]) is not None
    ]
    if not head and not nums:
        return []
    more = len(nums) - MAX_INFO_KEYS
    tail = [f"... and {more} more (result.json's `info`)"] if more > 0 else []
    return ["**scorer info** " + ", ".join(head + nums[:MAX_INFO_KEYS] + tail)]


#: Most points drawn by default: software WebGL draws a 640 x 480 cloud (307 200 points) at
#: about 1.5 frames/s on a busy 2-core machine, 77 000 points at over 20; the *Cloud points*
#: dropdown shows every pixel.
MAX_DISPLAY_POINTS = 50_000
#: Width of the panel's 2D maps, pixels (the panel is about this wide; smaller = less to send).
MAP_WIDTH = 280


def _thumbnail(img: np.ndarray) -> np.ndarray:
    """``img`` scaled (nearest) to at most :data:`MAP_WIDTH` pixels wide."""
    import cv2

    H, W = img.shape[:2]
    if W <= MAP_WIDTH:
        return img
    size = (MAP_WIDTH, max(1, round(H * MAP_WIDTH / W)))
    return cv2.resize(img, size, interpolation=cv2.INTER_AREA)


def display_stride(shape: tuple[int, int], budget: int = MAX_DISPLAY_POINTS) -> int:
    """Smallest pixel stride s with ceil(H / s) * ceil(W / s) <= ``budget``."""
    H, W = shape
    s = 1
    while -(-H // s) * -(-W // s) > budget:
        s += 1
    return s


def _backproject(a: dict[str, np.ndarray], stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) float32 of the valid depth pixels on every ``stride``-th row and
    column, and the validity mask of that (ceil(H / stride), ceil(W / stride)) grid."""
    K = a["K"]
    depth = a["depth"][::stride, ::stride]
    H, W = a["depth"].shape
    v, u = np.mgrid[0:H:stride, 0:W:stride]
    ok = np.isfinite(depth) & (depth > 0)
    z = depth[ok].astype(np.float64)
    x = (u[ok] - K[0, 2]) / K[0, 0] * z
    y = (v[ok] - K[1, 2]) / K[1, 1] * z
    pts = np.stack([x, y, z], axis=1)
    return transform(a["T_world_cam"].astype(np.float64), pts).astype(np.float32), ok


def _stride_of(choice: str) -> int:
    """The pixel stride of a *Cloud points* choice (``every pixel``, ``every 3rd pixel``, ...)."""
    return (
        int(choice.split()[1].rstrip("stndrh"))
        if choice.startswith("every ") and choice != "every pixel"
        else 1
    )


def _density_options(H: int, W: int, auto: int) -> list[str]:
    """The *Cloud points* choices, the default (``auto`` stride) first."""

    return [_density_name(auto)] + [_density_name(s) for s in (1, 2, 3, 4) if s != auto]


def _density_name(s: int) -> str:
    """The *Cloud points* choice of pixel stride ``s`` (the inverse of :func:`_stride_of`)."""
    if s == 1:
        return "every pixel"
    return f"every {s}{'nd' if s == 2 else 'rd' if s == 3 else 'th'} pixel"


def canvases(server: Any) -> dict[int, tuple[int, int]]:
    """``{client id: (W, H)}``: the canvas size each page reported in its first camera
    message (:func:`track_canvases`)."""
    return getattr(server, "_gentlegrasp_canvases", {})


def track_canvases(server: Any) -> None:
    """Once per server: keep each page's canvas size from its first camera message (sent when
    it connects, before anyone can turn the camera) and frame the page's camera for it
    (the view the server currently shows, ``server._gentlegrasp_view``); later camera
    messages (the user orbiting) change nothing."""
    if hasattr(server, "_gentlegrasp_canvases"):
        return
    sizes: dict[int, tuple[int, int]] = {}
    server._gentlegrasp_canvases = sizes
    first = threading.Lock()

    @server.on_client_disconnect
    def _(client: Any) -> None:
        sizes.pop(client.client_id, None)

    def frame(client: Any, cam: Any) -> None:
        """Frame ``client``'s camera for its canvas, once: on the first size it reports."""
        W, H = int(cam.image_width), int(cam.image_height)
        with first:
            if client.client_id in sizes or W <= 0 or H <= 0:
                return
            sizes[client.client_id] = (W, H)
        view = getattr(server, "_gentlegrasp_view", None)
        if view is not None:
            with view.lock:
                view.set_view("framed", [client])

    @server.on_client_connect
    def _(client: Any) -> None:
        client.camera.on_update(lambda cam: frame(client, cam))
        # viser calls this on its thread pool once the page's first camera message arrived
        # and meanwhile runs the camera callbacks registered for that message: the one just
        # registered can miss it, and the page was then left framed for DEFAULT_CANVAS until
        # its first turn of the camera (which jumped back to the framed view). The camera it
        # reported is framed here too; ``first`` lets one of the two do it.
        frame(client, client.camera)


def shorten_software_notice(server: Any) -> None:
    """Once per server: send each page that connects the shortened, self-closing form of
    viser's software-WebGL notification (``SOFTWARE_NOTICE_ID``). Cosmetic, through viser's
    internals (``_messages.NotificationProps`` / ``NotificationUpdateMessage``, a client's
    ``_websock_connection``): a viser without them keeps its own long notice."""
    if getattr(server, "_gentlegrasp_notice", False):
        return
    server._gentlegrasp_notice = True
    try:
        from viser import _messages

        title, body = SOFTWARE_NOTICE
        props = _messages.NotificationProps(
            title=title,
            body=body,
            loading=False,
            with_close_button=True,
            auto_close_seconds=SOFTWARE_NOTICE_S,
            color="orange",
        )
        update = _messages.NotificationUpdateMessage
    except Exception:  # noqa: BLE001 (another viser's internals: viser's own notice stays)
        return

    @server.on_client_connect
    def _(client: Any) -> None:
        # viser has no public handle for a notification its client made; this is the
        # message a NotificationHandle sends on an update, addressed by the client's id
        with contextlib.suppress(Exception):  # another viser's client: its own notice
            client._websock_connection.queue_message(update(SOFTWARE_NOTICE_ID, props))


def build(server: Any, col: Collection) -> SceneView:
    """Populate ``server`` with the viewer for ``col``; returns the state (its GUI handles)."""
    track_canvases(server)
    shorten_software_notice(server)
    server._gentlegrasp_view = view = SceneView(server, col)
    return view
