"""UR5 arm, Robotiq 2F-140 gripper and the SR305 wrist mount: one simulator-neutral description.

Kinematics follow the UR5's published standard Denavit-Hartenberg parameters (``T_i = Rz(q_i)
Tz(d_i) Tx(a_i) Rx(alpha_i)``), so ``fk(q)`` is the DH closed form and the URDF / MJCF files made
by :mod:`gentlegrasp.world.urdf` and :mod:`gentlegrasp.world.mjcf` reproduce it joint by joint.

Frames:
    * ``base``: the UR5 base, z up, at :data:`T_WORLD_BASE` in the world (on the table top).
    * ``flange``: tool flange, z out of the flange (DH frame 6).
    * ``tcp``: centre between the fingertips (the bottom ends of the pads), z = approach,
      x = closing direction; ``T_flange_tcp = TCP_FROM_FLANGE``.
    * ``cam``: SR305 optical frame (OpenCV: x right, y down, z forward), looking along the approach
      axis, offset sideways from the fingers; ``T_flange_cam = CAMERA_FROM_FLANGE``.

All lengths in metres, masses in kilograms, angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..types import GripperSpec
from .transforms import invert, make_pose, rot_x, translation

__all__ = [
    "ARM_JOINT_NAMES",
    "ARM_LINKS",
    "CAMERA_FROM_FLANGE",
    "DH_A",
    "DH_ALPHA",
    "DH_D",
    "FINGER_JOINT_NAMES",
    "GRIPPER",
    "GRIPPER_LINKS",
    "HOME_Q",
    "JOINT_LIMITS",
    "JOINT_ORIGINS",
    "LINK_MASSES",
    "LinkGeometry",
    "PARK_Q",
    "Shape",
    "T_WORLD_BASE",
    "TCP_FROM_FLANGE",
    "dh_transform",
    "elbow_height",
    "finger_joint_range",
    "fk",
    "fk_all",
    "flange_from_camera",
    "flange_from_tcp",
    "ik",
    "ik_analytic",
    "ik_solutions",
    "jacobian",
]

# --------------------------------------------------------------------------- UR5 kinematics
#: DH link offsets d_i (m), lengths a_i (m) and twists alpha_i (rad) of the UR5.
DH_D = np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823])
DH_A = np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0])
DH_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])

ARM_JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
#: (6, 2) joint limits in rad: UR5 datasheet +-360 deg; the elbow is limited to +-180 deg
#: (the arm hits itself beyond, as in Universal Robots' own description).
JOINT_LIMITS = np.array([[-2 * math.pi, 2 * math.pi]] * 6)
JOINT_LIMITS[2] = [-math.pi, math.pi]
#: Joint speed limit (rad/s) and effort limits (N m) from the datasheet / UR description.
JOINT_MAX_VELOCITY = np.array([math.pi] * 6)
JOINT_MAX_EFFORT = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])
#: Masses (kg) of the moving links 1..6: shoulder, upper arm, forearm, wrist 1, 2, 3.
LINK_MASSES = np.array([3.7, 8.393, 2.275, 1.219, 1.219, 0.1879])
BASE_MASS = 4.0
#: Robot base pose in the world: on the table top (z = 0), 0.5 m behind the workspace centre.
T_WORLD_BASE = translation(-0.5, 0.0, 0.0)
#: Elbow-up configuration of the default observation pose (camera 0.5 m above the workspace
#: centre, looking down); IK seeds from here so both backends pick the same branch.
HOME_Q = np.array([2.862, -1.314, 0.949, 1.936, 1.571, -0.280])
#: Parking configuration (arm turned away from the bin) while items drop and settle.
PARK_Q = np.array([2.862 - math.pi, -1.314, 0.949, 1.936, 1.571, -0.280])


def dh_transform(theta: float, d: float, a: float, alpha: float) -> np.ndarray:
    """(4, 4) standard DH transform ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``."""
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _check_q(q: np.ndarray | list | tuple) -> np.ndarray:
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (6,) or not np.all(np.isfinite(qa)):
        raise ValueError(f"UR5 joint vector: expected 6 finite angles (rad), got {qa.shape} {qa!r}")
    return qa


def fk_all(q: np.ndarray | list | tuple, *, base: np.ndarray | None = None) -> list[np.ndarray]:
    """Poses of DH frames 0..6 ((4, 4) each; frame 6 = flange) in the base frame, or in the world
    when ``base`` (T_world_base, (4, 4)) is given."""
    qa = _check_q(q)
    T = np.eye(4) if base is None else np.asarray(base, dtype=np.float64).copy()
    out = [T]
    for i in range(6):
        T = T @ dh_transform(qa[i], DH_D[i], DH_A[i], DH_ALPHA[i])
        out.append(T)
    return out


def fk(q: np.ndarray | list | tuple, *, base: np.ndarray | None = None) -> np.ndarray:
    """Tool flange pose (4, 4) for joint angles ``q`` (6,) rad: in the base frame, or in the
    world when ``base`` (T_world_base) is given."""
    return fk_all(q, base=base)[-1]


def jacobian(q: np.ndarray | list | tuple) -> np.ndarray:
    """(6, 6) geometric Jacobian of the flange in the base frame: rows (v_xyz, w_xyz)."""
    frames = fk_all(q)
    p = frames[-1][:3, 3]
    J = np.zeros((6, 6))
    for i in range(6):
        z, o = frames[i][:3, 2], frames[i][:3, 3]
        J[:3, i] = np.cross(z, p - o)
        J[3:, i] = z
    return J


def _rot_error(R_target: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Axis-angle vector (3,) of R_target R^T (the rotation still to be applied)."""
    Re = R_target @ R.T
    c = np.clip((np.trace(Re) - 1) / 2, -1.0, 1.0)
    ang = math.acos(c)
    v = np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
    s = math.sin(ang)
    if s > 1e-6:
        return v * (ang / (2 * s))
    if ang < 1e-6:
        return v / 2
    # near pi: axis from the symmetric part
    M = (Re + np.eye(3)) / 2
    axis = np.sqrt(np.clip(np.diag(M), 0, None))
    k = int(np.argmax(axis))
    axis = M[k] / max(axis[k], 1e-12)
    return axis / np.linalg.norm(axis) * ang


def ik_analytic(T: np.ndarray) -> np.ndarray:
    """All closed-form UR5 inverse-kinematics solutions for flange pose ``T`` (4, 4, base frame).

    Returns (K, 6) angles in (-pi, pi], K <= 8 (0 when out of reach). Wrist singularities
    (sin q5 ~ 0) get q6 = 0.
    """
    T = np.asarray(T, dtype=np.float64)
    d1, d4, d5, d6 = DH_D[0], DH_D[3], DH_D[4], DH_D[5]
    a2, a3 = DH_A[1], DH_A[2]
    R, p = T[:3, :3], T[:3, 3]
    p05 = p - d6 * R[:, 2]
    r = math.hypot(p05[0], p05[1])
    sols = []
    if r < abs(d4) - 1e-12:
        return np.zeros((0, 6))
    phi = math.atan2(p05[1], p05[0])
    psi = math.acos(np.clip(d4 / r, -1.0, 1.0))
    for s1 in (1, -1):
        q1 = phi + s1 * psi + math.pi / 2
        c1, sn1 = math.cos(q1), math.sin(q1)
        c5 = (p[0] * sn1 - p[1] * c1 - d4) / d6
        if abs(c5) > 1 + 1e-9:
            continue
        for s5 in (1, -1):
            q5 = s5 * math.acos(np.clip(c5, -1.0, 1.0))
            sin5 = math.sin(q5)
            if abs(sin5) < 1e-9:
                q6 = 0.0
            else:
                q6 = math.atan2(
                    (-R[0, 1] * sn1 + R[1, 1] * c1) / sin5, (R[0, 0] * sn1 - R[1, 0] * c1) / sin5
                )
            T01 = dh_transform(q1, d1, 0.0, DH_ALPHA[0])
            T45 = dh_transform(q5, d5, 0.0, DH_ALPHA[4])
            T56 = dh_transform(q6, d6, 0.0, DH_ALPHA[5])
            T14 = invert(T01) @ T @ invert(T45 @ T56)
            p13 = T14 @ np.array([0.0, -d4, 0.0, 1.0])
            p13x, p13y = p13[0], p13[1]
            L2 = p13x * p13x + p13y * p13y
            c3 = (L2 - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1 + 1e-9:
                continue
            for s3 in (1, -1):
                q3 = s3 * math.acos(np.clip(c3, -1.0, 1.0))
                L = math.sqrt(L2)
                q2 = -math.atan2(p13y, -p13x) + math.asin(np.clip(a3 * math.sin(q3) / L, -1.0, 1.0))
                T12 = dh_transform(q2, 0.0, a2, 0.0)
                T23 = dh_transform(q3, 0.0, a3, 0.0)
                T34 = invert(T12 @ T23) @ T14
                q4 = math.atan2(T34[1, 0], T34[0, 0])
                sols.append([q1, q2, q3, q4, q5, q6])
    if not sols:
        return np.zeros((0, 6))
    out = np.array(sols)
    return (out + math.pi) % (2 * math.pi) - math.pi


def _wrap_near(q: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Shift each angle by multiples of 2 pi to lie nearest ``seed`` and within the limits."""
    out = q + 2 * math.pi * np.round((seed - q) / (2 * math.pi))
    for i in range(6):
        lo, hi = JOINT_LIMITS[i]
        while out[i] > hi:
            out[i] -= 2 * math.pi
        while out[i] < lo:
            out[i] += 2 * math.pi
    return out


def _within_limits(q: np.ndarray) -> bool:
    return bool(np.all(q >= JOINT_LIMITS[:, 0] - 1e-9) and np.all(q <= JOINT_LIMITS[:, 1] + 1e-9))


def elbow_height(q: np.ndarray | list | tuple) -> float:
    """Height (m) of the elbow above the straight line from the shoulder to wrist 1 (DH frame
    origins 1, 2, 3), measured along the base z: > 0 elbow up, < 0 elbow down."""
    Ts = fk_all(q)
    s, e, w = Ts[1][:3, 3], Ts[2][:3, 3], Ts[3][:3, 3]
    d = w - s
    t = float(np.dot(e - s, d) / max(float(np.dot(d, d)), 1e-12))
    return float(e[2] - (s[2] + t * d[2]))


#: Elbow heights (m) within this of the shoulder-wrist line do not name a branch.
_ELBOW_SIDE_TOL = 1e-3


def _elbow_side(q: np.ndarray) -> int:
    h = elbow_height(q)
    return 0 if abs(h) < _ELBOW_SIDE_TOL else (1 if h > 0 else -1)


def _dls(T: np.ndarray, q0: np.ndarray, *, iters: int, tol: float) -> tuple[np.ndarray, float]:
    q = q0.copy()
    lam = 1e-3
    err = np.inf
    for _ in range(iters):
        Tq = fk(q)
        e = np.concatenate([T[:3, 3] - Tq[:3, 3], _rot_error(T[:3, :3], Tq[:3, :3])])
        err = float(np.linalg.norm(e))
        if err < tol:
            break
        J = jacobian(q)
        dq = J.T @ np.linalg.solve(J @ J.T + lam * np.eye(6), e)
        q = q + dq
    return q, err


def ik_solutions(
    T: np.ndarray,
    q_seed: np.ndarray | list | tuple | None = None,
    *,
    base: np.ndarray | None = None,
    tol: float = 1e-6,
) -> list[np.ndarray]:
    """Every closed-form solution (6,) rad for flange pose ``T`` (4, 4) within
    :data:`JOINT_LIMITS`, refined by damped least squares to ``tol`` (m / rad), best first:
    those on the seed's elbow side (:func:`elbow_height`) before the others, each group by
    joint-space distance to ``q_seed`` (default :data:`HOME_Q`). ``T`` is in the base frame, or
    in the world when ``base`` (T_world_base) is given. Empty when none is reachable.

    The elbow side comes first because joint-space distance alone flips the branch: over the
    bin's far half (x > 0.05 m) the elbow-up solutions with the wrist turned over are farther
    from the observation pose than the elbow-down ones, whose elbow hangs 0.08-0.2 m above
    the bin floor, among the items.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"ik: expected a finite (4, 4) pose, got shape {T.shape}")
    if base is not None:
        T = invert(np.asarray(base, dtype=np.float64)) @ T
    seed = HOME_Q.copy() if q_seed is None else _check_q(q_seed)
    cands = [_wrap_near(s, seed) for s in ik_analytic(T)]
    cands = [c for c in cands if _within_limits(c)]
    side = _elbow_side(seed)
    cands.sort(
        key=lambda c: (side != 0 and _elbow_side(c) == -side, float(np.sum((c - seed) ** 2)))
    )
    out = []
    for c in cands:
        q, err = _dls(T, c, iters=20, tol=tol)
        if err < max(tol, 1e-6) * 10 and _within_limits(q):
            out.append(q)
    return out


def ik(
    T: np.ndarray,
    q_seed: np.ndarray | list | tuple | None = None,
    *,
    base: np.ndarray | None = None,
    tol: float = 1e-6,
) -> np.ndarray:
    """Joint angles (6,) rad that put the flange at ``T`` (4, 4): the first of
    :func:`ik_solutions` (nearest ``q_seed`` on its elbow side), or a numeric solution from
    the seed near singular configurations. ``T`` is in the base frame, or in the world when
    ``base`` (T_world_base) is given. Raises ``ValueError`` when the pose is out of reach.
    """
    sols = ik_solutions(T, q_seed, base=base, tol=tol)
    if sols:
        return sols[0]
    T = np.asarray(T, dtype=np.float64)
    if base is not None:
        T = invert(np.asarray(base, dtype=np.float64)) @ T
    seed = HOME_Q.copy() if q_seed is None else _check_q(q_seed)
    # numeric fall-back (near singular configurations)
    q, err = _dls(T, seed, iters=300, tol=tol)
    if err < 1e-4 and _within_limits(q):
        return q
    p = T[:3, 3]
    raise ValueError(
        f"ik: flange pose at {np.round(p, 3).tolist()} m (base frame) is out of the UR5's reach "
        f"(residual {err:.3g})"
    )


# --------------------------------------------------------------------------- link geometry
@dataclass(frozen=True)
class Shape:
    """A primitive in a link frame.

    ``kind`` is ``"cylinder"`` (``size = (radius, length)``, axis = local z) or ``"box"``
    (``size = (hx, hy, hz)`` half extents); ``pose`` is the (4, 4) shape pose in the link frame.
    ``collide`` False makes it visual only.
    """

    kind: str
    size: tuple[float, ...]
    pose: np.ndarray
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.72, 1.0)
    collide: bool = True

    @property
    def volume(self) -> float:
        if self.kind == "cylinder":
            r, h = self.size
            return math.pi * r * r * h
        hx, hy, hz = self.size
        return 8 * hx * hy * hz

    def inertia_local(self, mass: float) -> np.ndarray:
        """(3, 3) inertia (kg m^2) of a solid primitive of ``mass`` about its own centre."""
        if self.kind == "cylinder":
            r, h = self.size
            ixx = mass * (3 * r * r + h * h) / 12
            return np.diag([ixx, ixx, mass * r * r / 2])
        hx, hy, hz = (2 * s for s in self.size)
        return np.diag(
            [mass * (hy**2 + hz**2) / 12, mass * (hx**2 + hz**2) / 12, mass * (hx**2 + hy**2) / 12]
        )


@dataclass(frozen=True)
class LinkGeometry:
    """A rigid link: name, mass (kg) and primitives; inertia from the primitives as solids of
    uniform density."""

    name: str
    mass: float
    shapes: tuple[Shape, ...]
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

    def mass_properties(self) -> tuple[np.ndarray, np.ndarray]:
        """(com (3,) m, inertia (3, 3) kg m^2 about the com) in the link frame."""
        if "mp" not in self._cache:
            shapes = [s for s in self.shapes if s.collide] or list(self.shapes)
            vols = np.array([s.volume for s in shapes])
            masses = self.mass * vols / vols.sum()
            centres = np.array([s.pose[:3, 3] for s in shapes])
            com = (masses[:, None] * centres).sum(0) / self.mass
            inertia = np.zeros((3, 3))
            for s, m, c in zip(shapes, masses, centres, strict=True):
                R = s.pose[:3, :3]
                d = c - com
                inertia += R @ s.inertia_local(m) @ R.T + m * (d @ d * np.eye(3) - np.outer(d, d))
            self._cache["mp"] = (com, inertia)
        return self._cache["mp"]


def _cyl(p0: tuple, p1: tuple, r: float, rgba=(0.7, 0.7, 0.72, 1.0)) -> Shape:
    """Cylinder of radius ``r`` from point p0 to p1 (link frame)."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return Shape("cylinder", (r, length), make_pose(np.column_stack([x, y, z]), (a + b) / 2), rgba)


def _box(half: tuple, centre: tuple, rgba=(0.2, 0.2, 0.22, 1.0), collide: bool = True) -> Shape:
    return Shape("box", tuple(float(h) for h in half), make_pose(t=centre), rgba, collide)


_BLUE = (0.35, 0.55, 0.75, 1.0)
_GREY = (0.75, 0.76, 0.78, 1.0)
_D1, _D4, _D5, _D6 = DH_D[0], DH_D[3], DH_D[4], DH_D[5]
_A2, _A3 = DH_A[1], DH_A[2]
_SHOULDER_OFF = 0.13585  # upper arm offset along the shoulder-lift axis (UR5 CAD)
_ELBOW_OFF = _SHOULDER_OFF - 0.1197  # forearm offset

#: The fixed base and the six moving links. Each link frame is the frame *after* its joint's
#: rotation (DH frame i-1 rotated by q_i about its z); see :data:`JOINT_ORIGINS`.
ARM_LINKS: tuple[LinkGeometry, ...] = (
    LinkGeometry("base_link", BASE_MASS, (_cyl((0, 0, 0), (0, 0, 0.05), 0.075, _GREY),)),
    LinkGeometry(
        "shoulder_link",
        LINK_MASSES[0],
        (
            _cyl((0, 0, 0.05), (0, 0, _D1 + 0.05), 0.06, _BLUE),
            _cyl((0, -0.03, _D1), (0, -0.17, _D1), 0.06, _BLUE),
        ),
    ),
    LinkGeometry(
        "upper_arm_link",
        LINK_MASSES[1],
        (
            _cyl((0, 0, _SHOULDER_OFF - 0.06), (0, 0, _SHOULDER_OFF + 0.06), 0.06, _BLUE),
            _cyl((0, 0, _SHOULDER_OFF), (_A2, 0, _SHOULDER_OFF), 0.054, _GREY),
        ),
    ),
    LinkGeometry(
        "forearm_link",
        LINK_MASSES[2],
        (
            _cyl((0, 0, _ELBOW_OFF - 0.05), (0, 0, _SHOULDER_OFF - 0.065), 0.055, _BLUE),
            _cyl((0, 0, _ELBOW_OFF), (_A3, 0, _ELBOW_OFF), 0.04, _GREY),
        ),
    ),
    LinkGeometry(
        "wrist_1_link", LINK_MASSES[3], (_cyl((0, 0, 0.06), (0, 0, _D4 + 0.045), 0.045, _BLUE),)
    ),
    LinkGeometry(
        "wrist_2_link", LINK_MASSES[4], (_cyl((0, 0, 0.05), (0, 0, _D5 + 0.045), 0.045, _BLUE),)
    ),
    LinkGeometry(
        "wrist_3_link", LINK_MASSES[5], (_cyl((0, 0, 0.045), (0, 0, _D6 - 0.002), 0.0375, _GREY),)
    ),
)


def _joint_origins() -> tuple[np.ndarray, ...]:
    """Fixed transforms parent-link -> joint frame for joints 1..6 and the flange."""
    out = [np.eye(4)]
    for i in range(6):
        out.append(
            translation(0, 0, DH_D[i]) @ translation(DH_A[i], 0, 0) @ make_pose(rot_x(DH_ALPHA[i]))
        )
    return tuple(out)


#: (4, 4) origins of joints 1..6 in their parent link frames (joint axis = local z), then of the
#: fixed flange frame in ``wrist_3_link``: ``Tz(d_{i-1}) Tx(a_{i-1}) Rx(alpha_{i-1})``.
JOINT_ORIGINS: tuple[np.ndarray, ...] = _joint_origins()

# --------------------------------------------------------------------------- 2F-140 gripper
#: The Robotiq 2F-140 as a parallel-pad gripper (stroke 0-140 mm, force 10-125 N).
GRIPPER = GripperSpec()
_COUPLING_H = 0.014
_HOUSING_H = 0.110
_HOUSING_BOTTOM = _COUPLING_H + _HOUSING_H  # z of the finger joints in the flange frame
_LINKAGE_H = 0.035  # finger part above the pad, set back 8 mm (touches a pad sunk deeper)
FINGER_LENGTH = _LINKAGE_H + GRIPPER.finger_length
#: Flange -> TCP (fingertip level, between the pads): 0.224 m along the approach axis.
TCP_FROM_FLANGE = translation(0.0, 0.0, _HOUSING_BOTTOM + FINGER_LENGTH)
FINGER_JOINT_NAMES = ("left_finger_joint", "right_finger_joint")
GRIPPER_MASS = 1.025  # kg, datasheet


def finger_joint_range() -> tuple[float, float]:
    """Range (m) of each prismatic finger joint = half the opening (inner pad face to axis)."""
    return (GRIPPER.min_opening / 2, GRIPPER.max_opening / 2)


def _finger(sign: int) -> LinkGeometry:
    t, w = GRIPPER.finger_thickness, GRIPPER.finger_width
    L = GRIPPER.finger_length
    pad = _box(
        (t / 2, w / 2, L / 2), (sign * t / 2, 0, _LINKAGE_H + L / 2), (0.12, 0.12, 0.12, 1.0)
    )
    linkage = _box(
        (t / 2, w / 2, _LINKAGE_H / 2),
        (sign * (t / 2 + 0.008), 0, _LINKAGE_H / 2),
        (0.25, 0.25, 0.27, 1.0),
    )
    name = "right_finger" if sign > 0 else "left_finger"
    return LinkGeometry(name, 0.08, (pad, linkage))


#: Gripper body (fixed to the flange; includes the SR305 housing) and the two fingers. Finger
#: link frames sit at the finger joint (flange z = 0.124 m) and move along +x (right) / -x (left);
#: the pad's inner face lies at the joint value from the axis.
GRIPPER_LINKS: tuple[LinkGeometry, ...] = (
    LinkGeometry(
        "gripper_base",
        GRIPPER_MASS - 0.16,
        (
            _cyl((0, 0, 0), (0, 0, _COUPLING_H), 0.0375, (0.2, 0.2, 0.22, 1.0)),
            _box((0.0745, 0.035, _HOUSING_H / 2), (0, 0, _COUPLING_H + _HOUSING_H / 2)),
            # SR305 housing (visual + collision), 0.1 m to the side of the fingers
            _box((0.0695, 0.0115, 0.0125), (0, 0.105, 0.045), (0.1, 0.1, 0.1, 1.0)),
            _box((0.01, 0.036, 0.01), (0, 0.0535, 0.045), (0.3, 0.3, 0.3, 1.0)),
        ),
    ),
    _finger(-1),
    _finger(+1),
)
#: Finger joint origins in the ``gripper_base`` frame (= flange frame).
FINGER_JOINT_ORIGIN = translation(0.0, 0.0, _HOUSING_BOTTOM)

# --------------------------------------------------------------------------- SR305 mount
#: Flange -> camera optical frame: camera x = flange x (closing direction), y = flange y,
#: z = flange z (approach); the lens sits 0.105 m to the side of the gripper axis and 0.058 m
#: below the flange, so the fingers (reaching 0.224 m) stay just outside the 54 deg vertical FOV.
CAMERA_FROM_FLANGE = translation(0.0, 0.105, 0.058)


def flange_from_tcp(T_world_tcp: np.ndarray) -> np.ndarray:
    """Flange pose (4, 4) that puts the TCP at ``T_world_tcp``."""
    return np.asarray(T_world_tcp, dtype=np.float64) @ invert(TCP_FROM_FLANGE)


def flange_from_camera(T_world_cam: np.ndarray) -> np.ndarray:
    """Flange pose (4, 4) that puts the wrist camera at ``T_world_cam``."""
    return np.asarray(T_world_cam, dtype=np.float64) @ invert(CAMERA_FROM_FLANGE)
