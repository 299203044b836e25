"""Rerun recordings of the three serves (floor 5, artifacts): ``recordings/serve_*.rrd``.

One ``.rrd`` per serve (``serve_flat.rrd``, ...) and ``serve_all.rrd`` with the serves side by side,
written with rerun-sdk 0.41 (open with ``rerun recordings/serve_all.rrd``, viewer 0.41 or newer).
Nothing here recomputes physics: the pipeline hands over every stage's output as a
:class:`ServeRecordingData` and this module only lays it out. Each file is encoded in memory
(:func:`recording_bytes`), then written atomically and verified; :func:`serve_recording` returns
the bytes for a notebook.

Ids
---
Application id ``servelib-serve`` for the single-serve files and ``servelib-compare`` for
``serve_all.rrd`` (:data:`APP_IDS`): the viewer keys stored layouts by application id, and the
single-serve files share one layout that names no serve. Recording ids derive from the inputs
digest, the mode and the serves (:func:`recording_id`): equal inputs, equal ids; different serves
or modes, different ids.

Frames and units
----------------
The 3-D scene is the paper's court frame (Sec. 2-3: ``x`` toward the server's dominant side, ``y``
toward the net, ``z`` up, m); the body frame is a translation of it by the server's position.
Angles are logged in degrees (as the paper plots them), torques in N m, speeds in m/s.

Timelines
---------
``time``
    Duration since the start of the swing (the ``t`` samples; the ball flight follows impact at
    ``T + t_ball``).
``time_to_impact``
    ``t - T``: negative before impact, 0 at impact, so the serves line up (the layout's timeline).
``sample``
    Sample index: ``0..N-1`` for the swing, ``N-1+k`` for the ``k``-th ball sample (the ghost,
    sampled at its own RK4 steps, is on the two duration timelines only).

Entity paths (``<serve>`` in ``flat, slice, kick``; ``<j>`` in ``1..12``)
-------------------------------------------------------------------------
Those of the paper's chain. Another chain (``ServeRecordingData.model``, :func:`chain_layout`) has
one capsule per body of its own (``arm14``: ``torso/clavicle/upper_arm/forearm/hand/racket``), one
joint point per body origin (with the elbow), its joints' axes, and ``angles/<joint>/<serve>``,
``torques/<joint>/<serve>/<part>`` named by its joint labels (``angles/elbow_flexion/flat``).

``world``                               view coordinates (right-handed, z up), static
``world/court/lines``, ``world/court/net``  court lines and net (cord, sticks, strap), static
``world/<serve>/body``                  static transform court <- body frame (the server's position)
``world/<serve>/body/stand_in``         pelvis and legs from the hip to the ground: a drawn stand-in,
                                        not modelled, static
``world/<serve>/body/torso[/clavicle[/arm[/hand[/racket]]]]``  one capsule per rigid body of
                                        Sec. 5, static in the body's frame, under a time-varying
                                        :func:`segment_transforms` transform relative to its parent
``.../racket/face``, ``.../racket/strings``  face outline and translucent string bed, static
``world/<serve>/ghost/torso/...``       the multiple-shooting forward-dynamics replay, translucent
``world/<serve>/joints``                5 points per sample: hip, sternum, shoulder, wrist, grip
``world/<serve>/joint_axes``            12 arrows per sample along the joint axes (Eq. 12's n_i)
``world/<serve>/racket/normal``         arrow along the face normal ``n_rkt`` (Eq. 9)
``world/<serve>/racket/velocity``       arrow along the racket-head velocity (``VELOCITY_ARROW_SCALE``)
``world/<serve>/racket/path``           the head's path over the whole swing, static
``world/<serve>/ball``                  the ball: at contact (``t = T``) one radius in front of the
                                        strings, then one point per flight sample
``world/<serve>/ball/path``             the whole flight to landing (centre at z = 0), from ``t = T``
``world/<serve>/events/impact``         labelled point at the racket head, at ``t = T``
``world/<serve>/events/bounce``         labelled point at the bounce, at ``t = T + t_bounce``
``speeds/racket_head/<serve>``          ``|v_head|`` (Eq. 11), m/s, over the swing
``speeds/ball/<serve>``                 ``|v_ball|``, m/s, after impact
``angles/theta<j>/<serve>``             ``theta_j``, deg
``torques/theta<j>/<serve>/total``      ``tau_j`` (Sec. 5.2), N m
``torques/theta<j>/<serve>/inertial``   ``tau_in,j`` (Sec. 5.3), N m
``torques/theta<j>/<serve>/gravity``    ``tau_g,j`` (Sec. 5.3), N m
``info/how_to_read``                    how to read the recording (Markdown), static
``info/table1``                         Table 1 (Markdown), static
``info/parameters``                     model parameters (Markdown table + ``AnyValues``), static
``info/provenance``                     inputs digest, package versions, command, mode, static
"""

from __future__ import annotations

import contextlib
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from servelib.errors import InputError, as_finite_array, check_range
from servelib.figures.body import RacketFace
from servelib.figures.style import MODES, SERVES
from servelib.io import atomic_write_bytes
from servelib.figures.body import joints_by_body
from servelib.kinematics import BODIES, N_JOINTS, ChainModel, ChainState, default_chain

#: Application ids, one per kind of file: the viewer keys its stored layouts by application id, so
#: a single-serve file never opens in the layout of the side-by-side file (or the reverse).
APP_IDS = {"serve": "servelib-serve", "compare": "servelib-compare"}
#: The five rigid bodies of Sec. 5 in chain order; each is the child of the one before it (the torso
#: of the body frame) and its segment runs from its frame origin to the named chain point.
SEGMENT_END = {"torso": "sternum", "clavicle": "shoulder", "arm": "wrist", "hand": "grip", "racket": "head"}
#: The chain points at the body-frame origins, with the paper's joints located there.
JOINT_POINTS = {"hip": "theta1-3", "sternum": "theta4-5", "shoulder": "theta6-8",
                "wrist": "theta9-10", "grip": "theta11-12"}
#: Anatomical names of theta_1..theta_12 (Sec. 2.2), short enough for a tab.
JOINT_LABELS = ("torso lateral flexion", "torso flexion/extension", "torso axial torsion",
                "shoulder elevation", "shoulder horizontal abduction", "humeral rotation (clavicular axis)",
                "distal-arm flexion", "distal-arm twist", "wrist flexion", "wrist radial/ulnar deviation",
                "grip angle alpha", "face inclination beta")
#: The joints of the paper's torque figures (Figs. torque7..torque10): the first tab group.
ARM_JOINTS = (7, 8, 9, 10)
TORQUE_PARTS = ("total", "inertial", "gravity")
# Drawing only (no physics depends on these): sizes in the 3-D view, m unless stated.
NORMAL_ARROW_LENGTH = 0.4   # m, length of the face-normal arrow
VELOCITY_ARROW_SCALE = 0.01  # s, arrow length per m/s of racket-head velocity (40 m/s -> 0.4 m)
JOINT_AXIS_LENGTH = 0.15     # m, joint-axis arrows
FACE_POINTS = 33             # vertices of the closed face outline
#: Capsule radii of the drawn bodies (a stick figure with some volume; the dynamics use Sec. 5's
#: inertias, not these).
SEGMENT_RADII = {"torso": 0.11, "clavicle": 0.045, "arm": 0.04, "upper_arm": 0.04, "forearm": 0.035, "hand": 0.03,
                 "racket": 0.012}
SEGMENT_RADIUS = 0.035       # m, a body of another chain not named in SEGMENT_RADII
GHOST_RADIUS_SCALE = 1.6     # the ghost's capsules are this much thicker, so they show around the body
#: The static stand-in below the hip (not modelled: the chain starts at the hip): pelvis half-width,
#: leg radius and the feet's half-spread, m.
STAND_IN = {"pelvis_half_width": 0.13, "pelvis_radius": 0.09, "leg_radius": 0.065, "foot_half_spread": 0.2}
JOINT_RADIUS = 0.035         # m, joint points
COURT_LINE_RADIUS = 0.025    # m, court lines
NET_RADIUS = 0.02            # m, net cord, sticks and strap
FACE_RADIUS = 0.008          # m, racket-face outline
HEAD_PATH_RADIUS = 0.006     # m, racket-head path
ARROW_RADIUS = 0.01          # m, face-normal and velocity arrows
BALL_PATH_RADIUS = 0.01      # m, ball flight path
BALL_POINTS = 5.0            # ball radius in screen points when no real radius is given
MARKER_POINTS = 7.0          # impact and bounce markers, screen points
#: The time panel's selection: from this long before impact to the bounce (or the second value
#: after impact when no bounce is given), s.
SELECTION = (0.005, 0.05)
EYE_OFFSET = (1.5, -2.4, 0.3)     # m, default camera relative to the look target, court frame
LOOK_OFFSET = (0.0, 0.3, -0.2)    # m, look target relative to the centre of the swing's chain points
# Torque parts told apart by width and by colour lightness: the total in the serve's colour, the
# parts mixed toward mid-grey (which reads on the viewer's light and dark themes alike).
_PART_STYLE = {"total": (0.0, 3.0), "inertial": (0.45, 1.6), "gravity": (0.75, 1.0)}
_GREY = np.array([128.0, 128.0, 128.0])
# Mid-tone colours with a contrast ratio >= 3 (WCAG 2) against both viewer themes' backgrounds
# (near black and near white): relative luminance between 0.11 and 0.28.
_COURT_RGB = (135, 135, 135)
_NET_RGB = (95, 110, 170)
_BALL_RGB = (195, 125, 0)
_STAND_IN_RGBA = (140, 140, 140, 110)
#: The serves' colours in the recordings: Okabe & Ito's colour-blind-safe palette (Okabe, M. & Ito, K.
#: 2008, "Color Universal Design": vermillion, bluish green, blue), the hues of the paper's red,
#: green and blue; told apart under simulated deuteranopia and protanopia (Machado, Oliveira &
#: Fernandes 2009; tests/test_recording.py) and each with a WCAG 2 contrast >= 3 on both themes.
SERVE_RGB = {"flat": (213, 94, 0), "slice": (0, 158, 115), "kick": (0, 114, 178)}
_COLOUR_NAMES = {"flat": "vermillion", "slice": "bluish green", "kick": "blue"}  # of SERVE_RGB
#: A serve's name in a recording (an entity path part): the paper's types, or a design's own name.
SERVE_NAME = r"[A-Za-z0-9_-]{1,64}"
#: A head above the sternal notch and a nose toward the torso's anterior axis (+y of the torso frame,
#: ISB thorax X): where the body faces. Drawing only, m: head radius, neck length, nose length and radius.
HEAD = {"radius": 0.1, "neck": 0.09, "nose_length": 0.07, "nose_radius": 0.025}
#: Where the speeds plot's legend sits (the racket's speed rises toward impact, at the right).
SPEEDS_LEGEND = "LeftTop"
#: Marker size of the gravity torque (drawn as points: total and inertial are lines), screen points.
GRAVITY_MARKER = 1.5
_GHOST_ALPHA = 70
_STRINGS_ALPHA = 60


def _mix(rgb, f: float) -> tuple:
    """``rgb`` mixed with mid-grey by the fraction ``f`` (0 = unchanged)."""
    return tuple(int(round(x)) for x in (1.0 - f) * np.asarray(rgb, float) + f * _GREY)


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _opt(name, v, shape=None):
    return None if v is None else _ro(as_finite_array(name, v, shape))


@dataclass(frozen=True)
class ChainLayout:
    """How a chain appears in a recording: entity names, tab names and groups, all from the chain.

    Attributes
    ----------
    name : str
        Chain name (``data/chains/<name>.toml``).
    bodies : tuple of str
        The rigid bodies, root to tip: one capsule entity each, each under its parent.
    segment_end : dict
        ``{body: chain point}``: each capsule runs from its body's origin to the next body's origin
        (the last body's to the racket head).
    keys : tuple of str
        Entity name of each joint (``q`` order): ``theta<j>`` on the paper's chain, the joint's
        label in lower case with ``_`` for spaces (``elbow_flexion``) on another.
    labels : tuple of str
        Anatomical name of each joint (tabs, series names).
    symbols : tuple of str
        Short name of each joint: ``θ<j>`` or ``q<j>`` (the chain's ``presentation.symbol``).
    point_joints : dict
        ``{chain point: the joints located there}`` (the joint points' labels).
    groups : tuple
        ``(name, joint numbers, active joint)`` of each group of joint tabs.
    paper : bool
        Whether this is the paper's layout (its chain shown with the paper's figures,
        ``presentation.figures``): the paper's names in the "how to read" panel.
    """

    name: str
    bodies: tuple
    segment_end: dict
    keys: tuple
    labels: tuple
    symbols: tuple
    point_joints: dict
    groups: tuple
    paper: bool = False

    @property
    def n_joints(self) -> int:
        return len(self.keys)


def _slug(label: str) -> str:
    return re.sub(r"[^0-9a-z]+", "_", label.lower()).strip("_")


def _joint_span(numbers, symbol: str) -> str:
    """``"q9-10"`` for consecutive joints, ``"q9, q11"`` otherwise."""
    n = sorted(numbers)
    if n == list(range(n[0], n[-1] + 1)):
        return f"{symbol}{n[0]}" if len(n) == 1 else f"{symbol}{n[0]}-{n[-1]}"
    return ", ".join(f"{symbol}{j}" for j in n)


def chain_layout(model: ChainModel | None = None) -> ChainLayout:
    """The :class:`ChainLayout` of ``model`` (``None``: the paper's chain, the names of
    :data:`SEGMENT_END`, :data:`JOINT_LABELS`, :data:`JOINT_POINTS`, :data:`ARM_JOINTS`).

    On another chain the joint tabs form two groups, the joints of the proximal half of the bodies
    and those of the distal half (each group named by its bodies)."""
    if model is None or (isinstance(model, ChainModel) and model.presentation.paper):
        others = tuple(j for j in range(1, N_JOINTS + 1) if j not in ARM_JOINTS)
        return ChainLayout(default_chain() if model is None else model.name, BODIES, dict(SEGMENT_END), tuple(f"theta{j}" for j in range(1, N_JOINTS + 1)),
                           JOINT_LABELS, tuple(f"θ{j}" for j in range(1, N_JOINTS + 1)), dict(JOINT_POINTS),
                           (("arm joints", ARM_JOINTS, 7), ("trunk, shoulder and grip joints", others, others[0])),
                           paper=True)
    if not isinstance(model, ChainModel):
        raise InputError(f"model must be a ChainModel, got {type(model).__name__}")
    labels = model.labels
    keys = tuple(_slug(lb) or f"q{j}" for j, lb in enumerate(labels, 1))
    if len(set(keys)) != len(keys):
        keys = tuple(f"q{j}_{k}" for j, k in enumerate(keys, 1))
    by_body = joints_by_body(model)
    points = dict(zip(model.bodies, model.points))
    ends = dict(zip(model.bodies, (*model.points[1:], "head")))
    half = (len(model.bodies) + 1) // 2
    groups = []
    for part in (model.bodies[:half], model.bodies[half:]):
        joints = tuple(sorted(j for b in part for j in by_body[b]))
        if joints:
            names = [b.replace("_", " ") for b in part]
            title = (names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]) + " joints"
            groups.append((title, joints, joints[0]))
    symbol = "θ" if model.presentation.symbol == "theta" else "q"
    return ChainLayout(model.name, tuple(model.bodies), ends, keys, labels,
                       tuple(f"{symbol}{j}" for j in range(1, len(labels) + 1)),
                       {points[b]: _joint_span(by_body[b], symbol) for b in model.bodies}, tuple(groups))


@dataclass(frozen=True)
class ServeRecordingData:
    """Everything one serve's recording shows (all arrays SI; angles in rad).

    Attributes
    ----------
    t : ndarray (N,)
        Sample times from the start of the swing, s, strictly increasing; ``t[-1] = T`` (impact).
    q : ndarray (N, n_joints)
        Joint angles, rad (Sec. 4 trajectories): theta_1..theta_12 on the paper's chain,
        ``model.n_joints`` of another chain.
    tau, tau_in, tau_g : ndarray (N, n_joints)
        Total, inertial and gravitational generalised torques (Sec. 5.2-5.3), N m.
    chain : ChainState
        :func:`servelib.kinematics.forward_kinematics` at ``q`` (body frame), batch shape ``(N,)``.
    racket_velocity : ndarray (N, 3)
        Racket-head velocity, m/s (body frame axes = court frame axes).
    ball_t : ndarray (M,)
        Ball-flight sample times after impact, s, increasing, ``ball_t[0] = 0`` (impact).
    ball_r : ndarray (M, 3)
        Ball centre in the court frame (not the body frame) up to its landing, m (``Flight.r``: the
        centre reaches z = 0 at the end, just after the bounce at z = R).
    server_position : ndarray (3,)
        The body-frame origin in the court frame, m (``ChainModel.server_position_C``).
    ball_v : ndarray (M, 3), optional
        Ball velocity, m/s (``Flight.v``): the ball-speed series.
    ball_radius : float, optional
        R, m (``Flight.ball_radius``): the ball is drawn at its size, and at contact one radius in
        front of the strings.
    bounce_time : float, optional
        First ground contact after impact, s (``Flight.bounce_time``), with ``bounce_point`` (3,)
        m, court frame (``Flight.bounce_point``): the bounce marker.
    ghost_t, ghost_q, ghost_chain, ghost_restarts, ghost_q_error : optional
        The forward-dynamics replay by multiple shooting (:class:`servelib.replay.ShootingPath`):
        times (K,) s in ``[0, T]``, angles (K, n_joints) rad, their forward kinematics (batch ``(K,)``,
        body frame), the restart times (S,) s and the largest end error, rad.
    model : ChainModel, optional
        The chain ``q`` is of: its bodies, points and joint labels name the capsules and series
        (:func:`chain_layout`); ``None``: the paper's 12-joint chain. The arrays' joint axis is
        ``model.n_joints`` long and ``chain`` has one origin per body.
    kind : str, optional
        The serve type (``flat``, ``slice``, ``kick``) when the recording names the serve otherwise
        (a design's own name): its colour; ``None``: the name is the type.
    moments : dict, optional
        Anatomical moments ``{name: (N,)}``, N m, the moment the proximal segment exerts on the
        distal one, positive as the name says (:class:`servelib.anatomy.AnatomicalMoments`:
        ``shoulder_internal_rotation``, ``elbow_varus``, ...): one series each.
    """

    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    tau_in: np.ndarray
    tau_g: np.ndarray
    chain: ChainState
    racket_velocity: np.ndarray
    ball_t: np.ndarray
    ball_r: np.ndarray
    server_position: np.ndarray
    ball_v: np.ndarray | None = None
    ball_radius: float | None = None
    bounce_time: float | None = None
    bounce_point: np.ndarray | None = None
    ghost_t: np.ndarray | None = None
    ghost_q: np.ndarray | None = None
    ghost_chain: ChainState | None = None
    ghost_restarts: np.ndarray | None = None
    ghost_q_error: float | None = None
    model: ChainModel | None = None
    kind: str | None = None
    moments: dict | None = None

    @property
    def layout(self) -> ChainLayout:
        """The chain's names in the recording (:func:`chain_layout`)."""
        return chain_layout(self.model)

    def __post_init__(self):
        lay = self.layout
        nj, nb = lay.n_joints, len(lay.bodies)
        if self.model is None and np.ndim(self.q) == 2 and np.shape(self.q)[1] not in (N_JOINTS,):
            raise InputError(f"q has {np.shape(self.q)[1]} joints: pass the chain's model= for a chain other than "
                             f"the paper's {N_JOINTS} joints")
        t = as_finite_array("t", self.t)
        if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0):
            raise InputError(f"t must be a strictly increasing 1-D array of >= 2 times (s), got shape {t.shape}")
        n = t.size
        fields = {"t": t}
        for name in ("q", "tau", "tau_in", "tau_g"):
            fields[name] = as_finite_array(name, getattr(self, name), (n, nj))
        fields["racket_velocity"] = as_finite_array("racket_velocity", self.racket_velocity, (n, 3))
        bt = as_finite_array("ball_t", self.ball_t)
        if bt.ndim != 1 or bt.size < 2 or bt[0] != 0 or np.any(np.diff(bt) <= 0):
            raise InputError("ball_t must be a strictly increasing 1-D array of >= 2 times after impact "
                             f"(s, ball_t[0] = 0), got shape {bt.shape}")
        fields["ball_t"] = bt
        fields["ball_r"] = as_finite_array("ball_r", self.ball_r, (bt.size, 3))
        fields["server_position"] = as_finite_array("server_position", self.server_position, (3,))
        if not isinstance(self.chain, ChainState) or self.chain.o_body.shape != (n, nb, 3):
            raise InputError(f"chain must be a ChainState of batch shape ({n},) (forward kinematics "
                             f"at the q samples) with the {nb} bodies of the chain {lay.name!r}")
        if self.model is not None and tuple(self.chain.point_names) != tuple(self.model.points):
            raise InputError(f"chain has the points {self.chain.point_names}, the model {self.model.name!r} "
                             f"{self.model.points}: pass the forward kinematics of that model")
        for k, v in fields.items():
            object.__setattr__(self, k, _ro(v))
        object.__setattr__(self, "ball_v", _opt("ball_v", self.ball_v, (bt.size, 3)))
        if self.ball_radius is not None:
            object.__setattr__(self, "ball_radius", check_range("ball_radius", self.ball_radius, 0.0, 0.5, "m",
                                                                lo_open=True))
        if (self.bounce_time is None) != (self.bounce_point is None):
            raise InputError("bounce_time and bounce_point must be given together")
        if self.bounce_time is not None:
            object.__setattr__(self, "bounce_time", check_range("bounce_time", self.bounce_time, 0.0,
                                                                float(bt[-1]), "s", lo_open=True))
            object.__setattr__(self, "bounce_point", _opt("bounce_point", self.bounce_point, (3,)))
        self._check_ghost(nj, nb)
        if self.kind is not None and self.kind not in SERVES:
            raise InputError(f"kind must be one of {SERVES}, got {self.kind!r}")
        if self.moments is not None:
            if not isinstance(self.moments, dict) or not all(isinstance(k, str) and _slug(k) == k for k in self.moments):
                raise InputError("moments must be a dict {name: (N,) N m} with names of lower-case words joined by _")
            object.__setattr__(self, "moments", {k: _ro(as_finite_array(f"moments[{k!r}]", v, (n,)))
                                                 for k, v in self.moments.items()})

    def _check_ghost(self, nj: int = N_JOINTS, nb: int = len(BODIES)):
        parts = (self.ghost_t, self.ghost_q, self.ghost_chain, self.ghost_restarts)
        if all(p is None for p in parts):
            return
        if any(p is None for p in parts):
            raise InputError("ghost_t, ghost_q, ghost_chain and ghost_restarts must be given together")
        gt = as_finite_array("ghost_t", self.ghost_t)
        if (gt.ndim != 1 or gt.size < 2 or np.any(np.diff(gt) <= 0) or gt[0] < self.t[0] - 1e-12
                or gt[-1] > self.T + 1e-12):
            raise InputError(f"ghost_t must be strictly increasing times in [0, T = {self.T:g}] s, got shape {gt.shape}")
        object.__setattr__(self, "ghost_t", _ro(gt))
        object.__setattr__(self, "ghost_q", _opt("ghost_q", self.ghost_q, (gt.size, nj)))
        object.__setattr__(self, "ghost_restarts", _opt("ghost_restarts", self.ghost_restarts))
        if not isinstance(self.ghost_chain, ChainState) or self.ghost_chain.o_body.shape != (gt.size, nb, 3):
            raise InputError(f"ghost_chain must be a ChainState of batch shape ({gt.size},) (forward kinematics at ghost_q)")

    @property
    def T(self) -> float:
        """Swing duration (impact time), s."""
        return float(self.t[-1])

    def points_C(self) -> dict:
        """Chain points (each body's origin, then the head; paper12: hip, sternum, shoulder, wrist,
        grip, head) in the court frame, (N, 3) m."""
        return {k: np.asarray(v) + self.server_position for k, v in self.chain.points().items()}

    def contact_C(self) -> np.ndarray:
        """Where the ball is drawn at contact, court frame, m: one radius in front of the strings
        (the head centre plus ``R`` along the face normal, on the side the ball leaves to); the head
        centre itself without a ``ball_radius``."""
        head = np.asarray(self.chain.r_head_W[-1]) + self.server_position
        if self.ball_radius is None:
            return head
        n = np.asarray(self.chain.n_rkt_W[-1])
        side = 1.0 if n @ (self.ball_r[1] - self.ball_r[0]) >= 0 else -1.0
        return head + side * self.ball_radius * n


def _durations(t) -> np.ndarray:
    """Seconds -> rerun durations in integer ns (float durations would be truncated)."""
    return np.round(np.asarray(t, dtype=float) * 1e9).astype("timedelta64[ns]")


def _index(times, T: float, samples=None) -> list:
    """The time columns of samples at ``times`` (s from the start of the swing): ``time``,
    ``time_to_impact`` (``t - T``) and, when given, ``sample``."""
    times = np.asarray(times, dtype=float)
    cols = [rr.TimeColumn("time", duration=_durations(times)),
            rr.TimeColumn("time_to_impact", duration=_durations(times - T))]
    if samples is not None:
        cols.append(rr.TimeColumn("sample", sequence=np.asarray(samples)))
    return cols


def _set_time(rec, t: float, T: float, sample: int | None = None) -> None:
    rec.reset_time()
    rec.set_time("time", duration=_durations(t)[()])
    rec.set_time("time_to_impact", duration=_durations(t - T)[()])
    if sample is not None:
        rec.set_time("sample", sequence=int(sample))


def court_strips(court) -> dict:
    """Court lines and net of ITF Rule 1 as line strips in the court frame (m).

    Parameters
    ----------
    court : servelib.court.CourtParams
        Geometry (baseline at ``y = 0``, net at ``net_y``; the far baseline at ``2 net_y``).

    Returns
    -------
    dict
        ``"lines"``: baselines, singles and doubles sidelines, service lines, centre service line;
        ``"net"``: the cord (linear sag, centre to sticks), the sticks and the centre strap.
        Each a list of ``(k, 3)`` arrays.
    """
    L = 2.0 * court.net_y
    s, dbl, ny = court.singles_half_width, court.doubles_half_width, court.net_y
    sy_far = court.service_line_y
    sy_near = 2.0 * ny - sy_far

    def seg(a, b):
        return np.array([a, b], dtype=float)

    lines = [seg((-dbl, 0, 0), (dbl, 0, 0)), seg((-dbl, L, 0), (dbl, L, 0))]
    lines += [seg((x, 0, 0), (x, L, 0)) for x in (-dbl, -s, s, dbl)]
    lines += [seg((-s, y, 0), (s, y, 0)) for y in (sy_near, sy_far)]
    lines += [seg((0, sy_near, 0), (0, sy_far, 0))]
    px, hp, hc = court.post_x, court.net_height_post, court.net_height_centre
    net = [np.array([(-px, ny, hp), (0, ny, hc), (px, ny, hp)], dtype=float),
           seg((-px, ny, 0), (-px, ny, hp)), seg((px, ny, 0), (px, ny, hp)),
           seg((0, ny, 0), (0, ny, hc)), seg((-px, ny, 0), (px, ny, 0))]
    return {"lines": lines, "net": net}


def body_path(base: str, body: str, bodies: tuple | None = None) -> str:
    """Entity path of ``body`` under ``base``: each body under its parent (``base/torso/clavicle/...``);
    ``bodies``: the chain's, root to tip (default the paper's, :data:`SEGMENT_END`)."""
    names = list(SEGMENT_END if bodies is None else bodies)
    if body not in names:
        raise InputError(f"body must be one of {names}, got {body!r}")
    return "/".join([base, *names[:names.index(body) + 1]])


def segment_transforms(chain: ChainState, bodies: tuple | None = None) -> dict:
    """Each body's pose relative to its parent: ``{body: (translation (N, 3) m, rotation (N, 3, 3))}``.

    The torso's is relative to the body frame (its origin at the hip, Sec. 2.1); every other body's
    is in its parent's frame: ``t_k = R_{k-1}^T (o_k - o_{k-1})``, ``R = R_{k-1}^T R_k`` (``R_body``,
    ``o_body`` of the forward kinematics), so that composing them down the tree gives the chain.
    ``bodies``: the chain's body names, root to tip (default the paper's)."""
    R, o = np.asarray(chain.R_body), np.asarray(chain.o_body)
    out = {}
    for k, b in enumerate(SEGMENT_END if bodies is None else bodies):
        if k == 0:
            out[b] = (o[:, 0], R[:, 0])
        else:
            Rp = R[:, k - 1]
            out[b] = (np.einsum("nji,nj->ni", Rp, o[:, k] - o[:, k - 1]),
                      np.einsum("nji,njk->nik", Rp, R[:, k]))
    return out


def segment_vectors(chain: ChainState, segment_end: dict | None = None) -> dict:
    """Each body's segment in its own frame (constant for a rigid body): ``{body: (3,) m}``, from
    its origin to the chain point ``segment_end`` names (default :data:`SEGMENT_END`; a
    :class:`ChainLayout`'s for another chain), taken at the first sample."""
    ends = SEGMENT_END if segment_end is None else segment_end
    p = chain.points()
    R, o = np.asarray(chain.R_body), np.asarray(chain.o_body)
    return {b: R[0, k].T @ (np.asarray(p[ends[b]])[0] - o[0, k]) for k, b in enumerate(ends)}


def _capsule(a, b, radius: float) -> dict:
    """Capsules3D fields of one capsule from point ``a`` to ``b`` (m) in its entity's frame."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d / length)
    s = float(np.linalg.norm(axis))
    angle = float(np.arctan2(s, z @ d / length))
    axis = axis / s if s > 1e-12 else np.array([1.0, 0.0, 0.0])
    return {"lengths": length, "radii": radius, "translations": a,
            "rotation_axis_angles": rr.RotationAxisAngle(axis=axis, radians=angle)}


def _capsules(caps: list[dict]) -> dict:
    return {"lengths": [c["lengths"] for c in caps], "radii": [c["radii"] for c in caps],
            "translations": [c["translations"] for c in caps],
            "rotation_axis_angles": [c["rotation_axis_angles"] for c in caps]}


def _face_local(chain: ChainState, face_half: RacketFace, n: int = FACE_POINTS):
    """The face outline (n, 3) and a triangle fan of the string bed in the racket frame (the last
    body's), m."""
    k = np.shape(chain.R_body)[-3] - 1
    R = np.asarray(chain.R_body[0, k])
    centre = R.T @ (np.asarray(chain.r_head_W[0]) - np.asarray(chain.o_body[0, k]))
    u = R.T @ np.asarray(chain.v_rkt_W[0])
    w = np.cross(R.T @ np.asarray(chain.n_rkt_W[0]), u)
    a = np.linspace(0.0, 2 * np.pi, n)
    ring = centre + face_half.half_length * np.cos(a)[:, None] * u + face_half.half_width * np.sin(a)[:, None] * w
    verts = np.vstack([centre, ring[:-1]])
    m = n - 1
    tris = np.array([(0, 1 + i, 1 + (i + 1) % m) for i in range(m)], dtype=np.uint32)
    return ring, centre, u, verts, tris


def _log_body(rec, base: str, chain: ChainState, idx: list, rgba, radius_scale: float,
              face_half: RacketFace, *, face: bool, hold=None, layout: ChainLayout | None = None) -> None:
    """The chain's bodies (``layout``, default the paper's five) as capsules on a Transform3D tree
    under ``base`` (static geometry in each body's frame, time-varying transforms). ``hold``: a
    ``time_to_impact`` (s) before this swing's start from which the first pose is shown (a shorter
    swing beside a longer one holds its initial posture until it starts, instead of its capsules
    falling back to the parent frame)."""
    s = dict(strict=True)
    lay = layout or chain_layout()
    vec = segment_vectors(chain, lay.segment_end)
    tfs = segment_transforms(chain, lay.bodies)
    racket = lay.bodies[-1]
    for b in lay.bodies:
        path = body_path(base, b, lay.bodies)
        end = vec[b]
        if b == racket:  # the shaft to the throat of the head
            ring, centre, u, verts, tris = _face_local(chain, face_half)
            end = centre - face_half.half_length * u
        cap = _capsule(np.zeros(3), end, SEGMENT_RADII.get(b, SEGMENT_RADIUS) * radius_scale)
        rec.log(path, rr.Capsules3D(**_capsules([cap]), colors=[rgba], labels=[b], show_labels=False, fill_mode="solid"),
                static=True, **s)
        tr, R = tfs[b]
        rec.send_columns(path, indexes=idx, columns=rr.Transform3D.columns(translation=tr, mat3x3=R), **s)
        if hold is not None:
            rec.send_columns(path, indexes=[rr.TimeColumn("time_to_impact", duration=_durations([hold]))],
                             columns=rr.Transform3D.columns(translation=tr[:1], mat3x3=R[:1]), **s)
    if face:
        _log_head(rec, body_path(base, lay.bodies[0], lay.bodies), vec[lay.bodies[0]], rgba)
        rp = body_path(base, racket, lay.bodies)
        rec.log(f"{rp}/face", rr.LineStrips3D([ring], colors=[rgba[:3]], radii=FACE_RADIUS), static=True, **s)
        rec.log(f"{rp}/strings", rr.Mesh3D(vertex_positions=verts, triangle_indices=tris,
                                           albedo_factor=[*rgba[:3], _STRINGS_ALPHA]), static=True, **s)


def head_geometry(torso_end) -> tuple:
    """The head's centre and the nose's tip in the torso's frame, m: the head one neck length and
    one radius beyond the torso's segment end (the sternal notch) along the segment, the nose from
    the head's centre toward the torso's anterior axis (+y, made normal to the segment)."""
    end = np.asarray(torso_end, float)
    up = end / np.linalg.norm(end)
    ant = np.array([0.0, 1.0, 0.0]) - up[1] * up
    ant /= np.linalg.norm(ant)
    centre = end + (HEAD["neck"] + HEAD["radius"]) * up
    return centre, centre + (HEAD["radius"] + HEAD["nose_length"]) * ant


def _log_head(rec, torso: str, torso_end, rgba) -> None:
    """The head and nose (static, in the torso's frame: they turn with it): ``<torso>/head``."""
    centre, tip = head_geometry(torso_end)
    r = HEAD["radius"]
    rec.log(f"{torso}/head", rr.Ellipsoids3D(centers=[centre], half_sizes=[[r, r, r]], colors=[rgba],
                                             fill_mode="solid", labels=["head"], show_labels=False),
            static=True, strict=True)
    rec.log(f"{torso}/head/nose", rr.Capsules3D(**_capsules([_capsule(centre, tip, HEAD["nose_radius"])]),
                                                colors=[rgba], labels=["facing"], show_labels=False,
                                                fill_mode="solid"), static=True, strict=True)


def _rgb(name: str, d: ServeRecordingData) -> tuple:
    """The colour of serve ``name`` (:data:`SERVE_RGB` of its kind)."""
    return SERVE_RGB[d.kind or name]


def _stand_in(d: ServeRecordingData) -> list[dict]:
    """Pelvis and legs from the hip down to the ground below it (body frame), as capsules."""
    return _stand_in_at(np.asarray(d.chain.o_body[0, 0]))


def _hip_moves(d: ServeRecordingData) -> bool:
    """Whether the hip rises or falls over the swing (a chain with a hip drive)."""
    z = np.asarray(d.chain.o_body[:, 0, 2])
    return bool(np.ptp(z) > 1e-9)


def _stand_in_at(hip) -> list[dict]:
    """:func:`_stand_in` for the hip at ``hip`` (body frame, m)."""
    ground = np.array([hip[0], hip[1], 0.0])
    w, f = STAND_IN["pelvis_half_width"], STAND_IN["foot_half_spread"]
    rl = STAND_IN["leg_radius"]
    ex = np.array([1.0, 0.0, 0.0])
    caps = [_capsule(hip - w * ex, hip + w * ex, STAND_IN["pelvis_radius"])]
    caps += [_capsule(ground + sg * f * ex + np.array([0.0, 0.0, rl]), hip + sg * w * ex, rl) for sg in (-1, 1)]
    return caps


def _log_serve(rec, name: str, d: ServeRecordingData, face_half: RacketFace, longest: float | None = None,
               slot: tuple = (0, 1)) -> None:
    """Log one serve; ``longest``: the longest swing duration in the file, s (the shorter swings
    hold their first pose from ``time_to_impact = -longest`` on); ``slot``: the serve's place
    ``(k, of)`` among the file's serves (its bars in the per-joint peaks)."""
    s = dict(strict=True)
    rgb = _rgb(name, d)
    n, T = d.t.size, d.T
    idx = _index(d.t, T, np.arange(n))
    ones = np.ones(n, dtype=int)
    p = d.points_C()
    base = f"world/{name}"
    rec.log(f"{base}/body", rr.Transform3D(translation=d.server_position), static=True, **s)
    if not _hip_moves(d):
        rec.log(f"{base}/body/stand_in", rr.Capsules3D(**_capsules(_stand_in(d)), colors=[_STAND_IN_RGBA],
                                                       labels=["pelvis and legs: not modelled"], show_labels=False,
                                                       fill_mode="solid"),
                static=True, **s)
    else:  # the legs drive the hip up: the stand-in follows it, sample by sample
        rec.log(f"{base}/body/stand_in", rr.Capsules3D.from_fields(
            colors=[_STAND_IN_RGBA], labels=["pelvis and legs: not modelled"], show_labels=False,
            fill_mode="solid"), static=True, **s)
        caps = [c for h in np.asarray(d.chain.o_body[:, 0]) for c in _stand_in_at(h)]
        per = len(caps) // n
        geom = _capsules(caps)
        rec.send_columns(f"{base}/body/stand_in", indexes=idx,
                         columns=rr.Capsules3D.columns(**geom).partition([per] * n), **s)
    hold = -longest if longest is not None and longest > d.T else None
    lay = d.layout
    _log_body(rec, f"{base}/body", d.chain, idx, (*rgb, 255), 1.0, face_half, face=True, hold=hold, layout=lay)
    names = list(lay.point_joints)
    rec.log(f"{base}/joints", rr.Points3D.from_fields(
        labels=[f"{k} ({lay.point_joints[k]})" for k in names], show_labels=False, radii=JOINT_RADIUS,
        colors=_mix(rgb, 0.5)), static=True, **s)
    pts = np.stack([p[k] for k in names], axis=1).reshape(-1, 3)
    rec.send_columns(f"{base}/joints", indexes=idx,
                     columns=rr.Points3D.columns(positions=pts).partition(np.full(n, len(names))), **s)
    rec.log(f"{base}/joint_axes", rr.Arrows3D.from_fields(
        labels=list(lay.keys), show_labels=False, radii=ARROW_RADIUS * 0.6,
        colors=_mix(rgb, 0.6)), static=True, **s)
    origins = (np.asarray(d.chain.o_joint) + d.server_position).reshape(-1, 3)
    rec.send_columns(f"{base}/joint_axes", indexes=idx, columns=rr.Arrows3D.columns(
        origins=origins, vectors=JOINT_AXIS_LENGTH * np.asarray(d.chain.axis_W).reshape(-1, 3)).partition(
        np.full(n, lay.n_joints)), **s)
    if d.ghost_t is not None:
        gidx = _index(d.ghost_t, T)
        _log_body(rec, f"{base}/ghost", d.ghost_chain, gidx, (*rgb, _GHOST_ALPHA), GHOST_RADIUS_SCALE,
                  face_half, face=False, hold=hold, layout=lay)
        rec.log(f"{base}/ghost", rr.Transform3D(translation=d.server_position), static=True, **s)
    head, nrm = p["head"], np.asarray(d.chain.n_rkt_W)
    rec.log(f"{base}/racket/path", rr.LineStrips3D([head], colors=[*rgb, 140], radii=HEAD_PATH_RADIUS), static=True, **s)
    for part, vec, label in (("normal", NORMAL_ARROW_LENGTH * nrm, "n"),
                             ("velocity", VELOCITY_ARROW_SCALE * d.racket_velocity, "v")):
        rec.log(f"{base}/racket/{part}", rr.Arrows3D.from_fields(colors=rgb, labels=label, radii=ARROW_RADIUS),
                static=True, **s)
        rec.send_columns(f"{base}/racket/{part}", indexes=idx,
                         columns=rr.Arrows3D.columns(vectors=vec, origins=head).partition(ones), **s)
    # The ball: at contact one radius in front of the strings, then along the flight.
    m = d.ball_t.size
    radius = -BALL_POINTS if d.ball_radius is None else d.ball_radius  # negative radii are screen points
    rec.log(f"{base}/ball", rr.Points3D.from_fields(colors=_BALL_RGB, radii=radius), static=True, **s)
    ball = np.array(d.ball_r)
    ball[0] = d.contact_C()
    rec.send_columns(f"{base}/ball", indexes=_index(T + d.ball_t, T, n - 1 + np.arange(m)),
                     columns=rr.Points3D.columns(positions=ball).partition(np.ones(m, int)), **s)
    _set_time(rec, T, T, n - 1)
    rec.log(f"{base}/ball/path", rr.LineStrips3D([d.ball_r], colors=_BALL_RGB, radii=BALL_PATH_RADIUS), **s)
    rec.log(f"{base}/events/impact", rr.Points3D([head[-1]], radii=-MARKER_POINTS, colors=[rgb],
                                                 labels=[f"{name}: impact, T = {T:.3f} s"], show_labels=True), **s)
    if d.bounce_time is not None:
        tb = T + d.bounce_time
        k = int(np.searchsorted(d.ball_t, d.bounce_time))
        _set_time(rec, tb, T, n - 1 + k)
        rec.log(f"{base}/events/bounce", rr.Points3D([d.bounce_point], radii=-MARKER_POINTS, colors=[rgb],
                                                     labels=[f"{name}: bounce, {d.bounce_time:.3f} s after impact"],
                                                     show_labels=True), **s)
    rec.reset_time()
    _log_series(rec, name, d, idx, rgb)
    _log_peaks(rec, name, d, rgb, *slot)


def _log_peaks(rec, name: str, d: ServeRecordingData, rgb, k: int = 0, of: int = 1) -> None:
    """The peak |total torque| of each joint over the swing, N m, as bars at the joint numbers
    1..n (static; serve ``k`` of ``of`` side by side within each joint's unit width)."""
    w = 0.8 / of
    x = np.arange(1, d.tau.shape[1] + 1) - 0.4 + w * (k + 0.5)
    rec.log(f"peaks/{name}", rr.BarChart(np.max(np.abs(d.tau), axis=0), color=rgb, abscissa=x, widths=w),
            static=True, strict=True)


def _log_series(rec, name: str, d: ServeRecordingData, idx: list, rgb) -> None:
    """The plots' series of one serve: speeds, angles, torques (total and inertial as lines, gravity
    as points), anatomical moments; every name says the joint's symbol and anatomical name."""
    s = dict(strict=True)
    n, T, m = d.t.size, d.T, d.ball_t.size
    lay = d.layout
    speed = np.linalg.norm(d.racket_velocity, axis=1)
    rec.log(f"speeds/racket_head/{name}", rr.SeriesLines(colors=rgb, widths=2.5,
                                                         names=f"{name} racket head (m/s)"), static=True, **s)
    rec.send_columns(f"speeds/racket_head/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=speed), **s)
    if d.ball_v is not None:
        rec.log(f"speeds/ball/{name}", rr.SeriesLines(colors=_mix(rgb, 0.45), widths=1.5,
                                                      names=f"{name} ball (m/s)"), static=True, **s)
        rec.send_columns(f"speeds/ball/{name}", indexes=_index(T + d.ball_t, T, n - 1 + np.arange(m)),
                         columns=rr.Scalars.columns(scalars=np.linalg.norm(d.ball_v, axis=1)), **s)
    deg = np.rad2deg(d.q)
    parts = {"total": d.tau, "inertial": d.tau_in, "gravity": d.tau_g}
    for j, key in enumerate(lay.keys, 1):
        path = f"angles/{key}/{name}"
        title = f"{lay.symbols[j - 1]} {lay.labels[j - 1]}"
        rec.log(path, rr.SeriesLines(colors=rgb, names=f"{name} {title} (deg)", widths=2.0), static=True, **s)
        rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=deg[:, j - 1]), **s)
        for part in TORQUE_PARTS:
            f, w = _PART_STYLE[part]
            path = f"torques/{key}/{name}/{part}"
            label = f"{name} {part} torque {title} (N m)"
            style = (rr.SeriesPoints(colors=_mix(rgb, f), markers="circle", marker_sizes=GRAVITY_MARKER, names=label)
                     if part == "gravity" else rr.SeriesLines(colors=_mix(rgb, f), widths=w, names=label))
            rec.log(path, style, static=True, **s)
            rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=parts[part][:, j - 1]), **s)
    for moment, v in (d.moments or {}).items():
        path = f"moments/{moment}/{name}"
        rec.log(path, rr.SeriesLines(colors=rgb, widths=2.0, names=f"{name} {moment.replace('_', ' ')} (N m)"),
                static=True, **s)
        rec.send_columns(path, indexes=idx, columns=rr.Scalars.columns(scalars=v), **s)


def _markdown_params(params: dict) -> str:
    rows = ["# Model parameters", "", "| key | value | unit | origin | source |", "|---|---|---|---|---|"]
    for k in sorted(params):
        v = params[k]
        if hasattr(v, "value") and hasattr(v, "unit"):
            rows.append(f"| `{k}` | {_fmt(v.value)} | {v.unit} | {getattr(v, 'origin', '')} | "
                        f"{str(getattr(v, 'source', '')).replace('|', '/')} |")
        else:
            rows.append(f"| `{k}` | {_fmt(v)} | | | |")
    return "\n".join(rows) + "\n"


def _fmt(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_fmt(x) for x in np.asarray(v).ravel().tolist()) + "]"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v).replace("|", "/")


def _any_values(params: dict) -> dict:
    """Numeric and string parameters as AnyValues fields (others only in the Markdown)."""
    out = {}
    for k in sorted(params):
        v = getattr(params[k], "value", params[k])
        if isinstance(v, (int, float, str)):  # bool is an int
            out[k] = [v]
        elif isinstance(v, (list, tuple, np.ndarray)):
            a = np.asarray(v)
            if a.dtype.kind in "if" and a.size:
                out[k] = a.astype(float).ravel()
    return out


def _markdown_provenance(provenance: dict, mode: str) -> str:
    data = provenance.get("data") or {}
    rows = ["# Provenance", "", f"- mode: `{mode}`",
            f"- inputs (code and data) sha256: `{provenance.get('inputs_sha256', 'unknown')}`",
            f"- code sha256: `{provenance.get('code_sha256', 'unknown')}`",
            f"- data: {data.get('source', 'unknown')} (committed: {data.get('committed', 'unknown')}), "
            f"sha256 `{data.get('sha256', 'unknown')}`",
            f"- command: `{provenance.get('command', '')}`"]
    if "python" in provenance:
        rows.append(f"- python: `{provenance['python']}`")
    rows += ["", "| package | version |", "|---|---|"]
    rows += [f"| {k} | {v} |" for k, v in sorted(dict(provenance.get("packages", {})).items())]
    return "\n".join(rows) + "\n"



def how_to_read(serves: list[str], data: dict) -> str:
    """The Markdown of the "how to read" panel (``info/how_to_read``)."""
    ghost = [s for s in serves if data[s].ghost_t is not None]
    err = max((data[s].ghost_q_error or 0.0) for s in ghost) if ghost else None
    seg = None
    if ghost:
        r = data[ghost[0]].ghost_restarts
        seg = float(np.median(np.diff(r))) if r.size > 1 else None
    lay = data[serves[0]].layout
    moments = list(dict.fromkeys(m for s in serves for m in (data[s].moments or {})))
    if lay.paper:
        bodies = ("- The body: five capsules (torso, clavicle, arm, hand, racket; the rigid bodies of Sec. 5), each an "
                  "entity under its parent with its own transform (expand `world/<serve>/body` in the blueprint panel).")
        axes = "- `joint_axes`: the twelve joint axes as arrows (hide them with the eye icon)."
    else:
        names = ", ".join(b.replace("_", " ") for b in lay.bodies)
        bodies = (f"- The body: {len(lay.bodies)} capsules ({names}; the rigid bodies of the chain {lay.name}), "
                  "each an entity under its parent with its own transform (expand `world/<serve>/body` in the "
                  "blueprint panel).")
        axes = f"- `joint_axes`: the {lay.n_joints} joint axes as arrows (hide them with the eye icon)."
    lines = [
        "# How to read this recording", "",
        f"Serves: {', '.join(f'{k} ({_COLOUR_NAMES[data[k].kind or k]})' for k in serves)}. Court frame of the paper (Sec. 2-3): "
        "x toward the server's dominant side, y toward the net, z up; metres.", "",
        "## Time",
        "- **time_to_impact** (the timeline shown): t - T, negative before impact, so the serves line up at "
        "0 = impact. **time**: from the start of each swing. **sample**: the swing's samples, then the ball's.",
        "- Drag the time cursor to 0 for the impact posture (a layout cannot place the cursor in Rerun 0.41; "
        "the time panel's highlighted selection runs from 5 ms before impact to the bounce).",
        "- **impact** and **bounce** markers (labelled points) appear at those times; the ball flies from "
        "impact to landing, its whole path shown from impact on.", "",
        "## 3-D views",
        bodies,
        ("- **Pelvis and legs (grey) are a stand-in, not modelled**: the chain starts at the hip, which the "
         "legs drive up from the trophy knee bend to the impact posture's height (a prescribed hip drive); they "
         "are drawn from the hip down to the ground below it." if any(_hip_moves(x) for x in data.values()) else
         "- **Pelvis and legs (grey) are a stand-in, not modelled**: the chain starts at the hip, which stays "
         "fixed; they are drawn from the hip down to the ground below it so the body stands on the court."),
        "- The head and its nose (a drawn cue, not modelled) turn with the torso: the nose points the way "
        "the chest faces.",
        "- The racket: shaft, face outline and translucent string bed; arrows: the face normal n (Eq. 9) and "
        "the head velocity v (Eq. 11). The thin line is the head's path.",
        "- The ball is drawn at its size; at contact one radius in front of the strings (the model puts the "
        "head centre at the impact point, Eq. 10, so the flight starts there).",
        axes,
    ]
    if ghost:
        lines.append(
            "- **Ghost** (translucent, thicker): the chain the torques of Sec. 5 produce when integrated "
            "forward (M(q) q'' = tau - h, classical RK4), restarted from the planned swing every "
            f"{seg * 1e3:.0f} ms (multiple shooting). It covers the body: the torques reproduce the swing "
            f"(largest angle error at the end of a segment, just before a restart: {err:.1e} rad). Replayed open loop over the whole swing it "
            "would diverge: near the straight elbow the equations amplify errors at a few hundred per second."
            if seg is not None else "- **Ghost**: the forward-dynamics replay of the swing.")
    lines += [
        "", "## Plots (right / below)",
        "- One tab per joint (anatomical name), angle (deg) above torque (N m). Torques: **total a thick "
        "line in the serve's colour; inertial a thin line, greyer; gravity dots, greyest** (Sec. 5.3), each "
        "named in the legend.",
        "- Speeds: racket head |v_head| over the swing, ball |v| after impact, m/s." + (
            " Beside them, one tab per anatomical moment (N m, the moment the proximal segment exerts on the "
            "distal one, positive as named: " + ", ".join(m.replace("_", " ") for m in moments) + ")."
            if moments else ""),
        "- Tabs: Table 1 (impact postures), the model parameters, provenance (inputs digest, versions).",
    ]
    return "\n".join(lines) + "\n"


def _log_static(rec, serves: list[str], mode, table1_md, params, provenance, court, data) -> None:
    s = dict(strict=True)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, **s)
    cs = court_strips(court)
    rec.log("world/court/lines", rr.LineStrips3D(cs["lines"], colors=_COURT_RGB, radii=COURT_LINE_RADIUS), static=True, **s)
    rec.log("world/court/net", rr.LineStrips3D(cs["net"], colors=_NET_RGB, radii=NET_RADIUS), static=True, **s)
    rec.log("info/how_to_read", rr.TextDocument(how_to_read(serves, data), media_type=rr.MediaType.MARKDOWN),
            static=True, **s)
    table = re.sub(r"<!--.*?-->\s*", "", table1_md, flags=re.S)  # the viewer shows HTML comments raw
    rec.log("info/table1", rr.TextDocument(table, media_type=rr.MediaType.MARKDOWN), static=True, **s)
    rec.log("info/parameters", rr.TextDocument(_markdown_params(params), media_type=rr.MediaType.MARKDOWN),
            static=True, **s)
    av = _any_values(params)
    if av:
        rec.log("info/parameters", rr.AnyValues(**av), static=True, **s)
    rec.log("info/provenance", rr.TextDocument(_markdown_provenance(provenance, mode),
                                               media_type=rr.MediaType.MARKDOWN), static=True, **s)
    rec.send_property("servelib", rr.AnyValues(
        mode=mode, serves=",".join(serves), inputs_sha256=str(provenance.get("inputs_sha256", "unknown")),
        command=str(provenance.get("command", ""))))


def _spatial_view(name: str, contents, center, overrides=None) -> rrb.Spatial3DView:
    target = np.asarray(center, dtype=float) + LOOK_OFFSET
    return rrb.Spatial3DView(
        origin="world", contents=contents, name=name, overrides=overrides,
        eye_controls=rrb.EyeControls3D(position=target + EYE_OFFSET, look_target=target,
                                       eye_up=(0.0, 0.0, 1.0)))


def swing_center(d: ServeRecordingData) -> np.ndarray:
    """Centre of the box around every chain point over the swing, court frame, m (camera target)."""
    pts = np.concatenate([v.reshape(-1, 3) for v in d.points_C().values()])
    return 0.5 * (pts.min(axis=0) + pts.max(axis=0))


def joint_tab_name(j: int, layout: ChainLayout | None = None) -> str:
    """Name of joint ``j``'s tab: ``"θ7 distal-arm flexion"`` (the paper's chain), ``"q9 elbow
    flexion"`` (another chain's ``layout``)."""
    lay = layout or chain_layout()
    return f"{lay.symbols[j - 1]} {lay.labels[j - 1]}"


def _joint_tab(j: int, legend: bool = True, layout: ChainLayout | None = None) -> rrb.Vertical:
    """Joint ``j``'s tab: the angle above the torque (the torque's legend of up to nine series
    hidden when ``legend`` is false: the names show on hover, the title says the styles)."""
    lay = layout or chain_layout()
    sym, key = lay.symbols[j - 1], lay.keys[j - 1]
    return rrb.Vertical(
        rrb.TimeSeriesView(origin=f"angles/{key}", name=f"{sym} angle (deg)"),
        rrb.TimeSeriesView(origin=f"torques/{key}", name=f"{sym} torque (N m): total thick, inertial thin, gravity dots",
                           plot_legend=rrb.PlotLegend(visible=legend)),
        row_shares=[2, 3], name=joint_tab_name(j, lay))


def _info_tabs() -> rrb.Tabs:
    return rrb.Tabs(rrb.TextDocumentView(origin="info/how_to_read", name="how to read"),
                    rrb.TextDocumentView(origin="info/table1", name="Table 1"),
                    rrb.TextDocumentView(origin="info/parameters", name="parameters"),
                    rrb.TextDocumentView(origin="info/provenance", name="provenance"),
                    active_tab=1, name="documents")


def _plots_tabs(moments=()) -> rrb.Tabs:
    """The speeds plot (its legend where the curves are not), one plot per anatomical moment and the
    per-joint peak torques (bars)."""
    speeds = rrb.TimeSeriesView(origin="speeds", name="speeds (m/s): racket head, ball",
                                plot_legend=rrb.PlotLegend(corner=getattr(rrb.Corner2D, SPEEDS_LEGEND)))
    views = [rrb.TimeSeriesView(origin=f"moments/{m}", name=f"{m.replace('_', ' ')} moment (N m)") for m in moments]
    peaks = rrb.BarChartView(origin="peaks", name="peak |torque| per joint (N m; joints 1..n)")
    return rrb.Tabs(speeds, *views, peaks, active_tab=0, name="speeds, anatomical moments and peaks")


def build_blueprint(serves: list[str], centers: dict, bounce=None, layout: ChainLayout | None = None,
                    moments=()) -> rrb.Blueprint:
    """The default layout saved in every recording (made to read at 1920x1080).

    One serve: its 3-D view on the left (court frame, the court in it); on the right the joint tabs
    (each an angle plot above a torque plot) of the arm joints theta_7..theta_10 (theta_7 open)
    beside those of the other joints, above the speeds and the documents (how to read, Table 1,
    parameters, provenance; Table 1 open). Several serves: one 3-D view per serve side by side on
    top, the same panels in a row below (the torque legends hidden: nine names, shown on hover;
    the joint axes hidden, one click shows them). The viewer's own side panels start collapsed; the
    time panel shows ``time_to_impact`` with a selection from 5 ms before impact to the last bounce
    (``bounce``, s after impact, or 50 ms): Rerun 0.41's blueprint has no time-cursor position.
    ``layout``: the chain's names and joint groups (:func:`chain_layout`; default the paper's, whose
    groups are the arm joints and the others; another chain's are its proximal and distal bodies'
    joints). ``moments``: the anatomical moments' names, one plot each in the speeds' tab group.
    """
    lay = layout or chain_layout()
    if len(serves) == 1:  # the same layout for every single-serve file (they share an application id)
        views = [_spatial_view("serve (court frame, m)", ["+ /world/**"], centers[serves[0]])]
    else:
        hide = {f"world/{s}/joint_axes": rrb.EntityBehavior(visible=False) for s in serves}
        views = [_spatial_view(f"{s} serve (court frame, m)", ["+ /world/court/**", f"+ /world/{s}/**"],
                               centers[s], hide) for s in serves]
    legend = len(serves) == 1
    (g1, j1, a1), (g2, j2, _) = lay.groups
    arm = rrb.Tabs(*[_joint_tab(j, legend, lay) for j in j1], active_tab=j1.index(a1), name=g1)
    others = rrb.Tabs(*[_joint_tab(j, legend, lay) for j in j2], name=g2)
    speeds = _plots_tabs(moments)
    if len(views) == 1:
        root = rrb.Horizontal(
            views[0],
            rrb.Vertical(rrb.Horizontal(arm, others, column_shares=[1, 1]),
                         rrb.Horizontal(speeds, _info_tabs(), column_shares=[2, 3]), row_shares=[1, 1]),
            column_shares=[9, 11])
    else:
        root = rrb.Vertical(rrb.Horizontal(*views),
                            rrb.Horizontal(arm, others, speeds, _info_tabs(), column_shares=[28, 20, 15, 37]),
                            row_shares=[11, 9])
    end = SELECTION[1] if bounce is None else float(bounce)
    selection = rr.encodings.AbsoluteTimeRange(min=int(_durations(-SELECTION[0]).astype(np.int64)),
                                               max=int(_durations(end).astype(np.int64)))
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="time_to_impact", play_state="paused", state="collapsed", time_selection=selection),
        collapse_panels=False, auto_layout=False, auto_views=False)


def application_id(serves) -> str:
    """The application id of a file of ``serves``: :data:`APP_IDS` ``"serve"`` for one serve,
    ``"compare"`` for several."""
    return APP_IDS["serve"] if len(tuple(serves)) == 1 else APP_IDS["compare"]


def recording_id(mode: str, name: str, provenance: dict | None = None, serves=()) -> str:
    """Recording id derived from the inputs: ``servelib-<mode>-<name>-<12 hex>``, the hex digits
    being SHA-256 of the provenance's ``inputs_sha256``, the mode, the name, the serves and the
    trajectory law when the provenance names one (``law``; the paper's cubic when absent): equal
    inputs, equal ids; files of different serves, modes, laws or inputs never share one, so they
    never merge in a viewer. Without an ``inputs_sha256``: ``servelib-<mode>-<name>``."""
    inputs = (provenance or {}).get("inputs_sha256")
    if not inputs:
        return f"servelib-{mode}-{name}"
    law = (provenance or {}).get("law")
    key = f"{inputs}|{mode}|{name}|{','.join(serves)}" + ("" if law is None else f"|{law}")
    h = hashlib.sha256(key.encode()).hexdigest()
    return f"servelib-{mode}-{name}-{h[:12]}"


@contextlib.contextmanager
def _strict():
    old = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(old)


def _layout_of(serves: dict) -> ChainLayout:
    """The chain layout all ``serves`` share (one file shows one chain), or :class:`InputError`."""
    chains = {k: v.layout.name for k, v in serves.items()}
    if len(set(chains.values())) != 1:
        raise InputError(f"the serves of one recording must share a chain, got {chains}")
    return next(iter(serves.values())).layout


def recording_bytes(name: str, serves: dict, mode: str, static_args: tuple, face_half, court) -> bytes:
    """The complete ``.rrd`` of ``serves`` as bytes, encoded in memory (``memory_recording``).

    Nothing here touches the disk, so a full or failing disk cannot stall Rerun's writer: the
    caller writes the bytes itself (errors raise at once)."""
    rec = rr.RecordingStream(application_id(serves),
                             recording_id=recording_id(mode, name, static_args[2], tuple(serves)))
    bounces = [d.bounce_time for d in serves.values() if d.bounce_time is not None]
    try:
        with _strict():
            mem = rec.memory_recording()
            moments = list(dict.fromkeys(m for d in serves.values() for m in (d.moments or {})))
            rec.send_blueprint(build_blueprint(list(serves), {k: swing_center(v) for k, v in serves.items()},
                                               max(bounces) if bounces else None, _layout_of(serves), moments),
                               make_active=True, make_default=True)
            rec.send_recording_name(f"servelib {name} ({mode} mode)")
            _log_static(rec, list(serves), mode, *static_args, court, serves)
            longest = max(d.T for d in serves.values())
            for k, (s, d) in enumerate(serves.items()):
                _log_serve(rec, s, d, face_half, longest, slot=(k, len(serves)))
            rec.flush()
            data = mem.drain_as_bytes()
    finally:
        rec.disconnect()
    return data


def serve_recording(serves: dict, *, mode: str, table1_md: str, params: dict, provenance: dict,
              court=None) -> bytes:
    """The ``.rrd`` bytes of ``serves`` (one serve: as ``serve_<name>.rrd``; several: as
    ``serve_all.rrd``), in memory, for showing in a notebook (``rerun_notebook``/``rr.notebook_show``)
    without writing a file. Arguments as :func:`write_recordings`."""
    ordered, court, face_half = _check_inputs(serves, mode, table1_md, params, provenance, court)
    name = next(iter(ordered)) if len(ordered) == 1 else "all"
    return recording_bytes(name, ordered, mode, (table1_md, params, provenance), face_half, court)


_RRD_MAGIC = b"RRF2"
_RRD_FOOTER = b"RRF2FOOT"


def verify_rrd(path, recording: str | None = None) -> None:
    """Check that ``path`` is a complete ``.rrd`` (what ``rerun rrd verify`` checks first: the
    stream header, the footer trailer and a readable stream with one recording; and that
    recording's id when ``recording`` is given). Raises :class:`InputError` naming the file."""
    from rerun.chunk import RrdReader

    path = Path(path)
    raw = path.read_bytes()
    if len(raw) < 32 or not raw.startswith(_RRD_MAGIC) or _RRD_FOOTER not in raw[-16:]:
        raise InputError(f"{path.name}: not a complete Rerun recording (header or footer missing, "
                         f"{len(raw)} bytes)")
    try:
        entries = RrdReader(path).recordings()
    except Exception as exc:  # the reader's own errors are not servelib's
        raise InputError(f"{path.name}: unreadable Rerun recording ({exc})") from exc
    if len(entries) != 1 or (recording is not None and entries[0].recording_id != recording):
        raise InputError(f"{path.name}: expected one recording {recording or ''}, found "
                         f"{[e.recording_id for e in entries]}")


def _write_one(path: Path, name: str, serves: dict, mode: str, static_args: tuple, face_half, court) -> None:
    atomic_write_bytes(path, recording_bytes(name, serves, mode, static_args, face_half, court))
    verify_rrd(path, recording_id(mode, name, static_args[2], tuple(serves)))


def _check_inputs(serves, mode, table1_md, params, provenance, court):
    """Inputs checked before anything is encoded; returns the serves in the paper's order, the
    court and the racket face."""
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if not serves or not isinstance(serves, dict):
        raise InputError(f"serves must be a non-empty dict {{name: ServeRecordingData}}, got {serves!r}")
    bad = [k for k, v in serves.items() if not isinstance(v, ServeRecordingData)]
    if bad:
        raise InputError(f"serves[{bad[0]!r}] must be a ServeRecordingData")
    for k, v in serves.items():
        if not (isinstance(k, str) and re.fullmatch(SERVE_NAME, k)) or (v.kind is None and k not in SERVES):
            raise InputError(f"serves: a name must be one of {SERVES} or, with the serve's kind= given, match "
                             f"{SERVE_NAME} (letters, digits, _ and -, at most 64), got {k!r}")
    _layout_of(serves)
    if not isinstance(table1_md, str) or not isinstance(params, dict) or not isinstance(provenance, dict):
        raise InputError("table1_md must be a str, params and provenance dicts; got "
                         f"{type(table1_md).__name__}, {type(params).__name__}, {type(provenance).__name__}")
    if court is None:
        from servelib.court import CourtParams

        court = CourtParams.from_data()
    face_half = RacketFace.from_data()
    ordered = {s: serves[s] for s in SERVES if s in serves}
    return {**ordered, **{k: v for k, v in serves.items() if k not in ordered}}, court, face_half


def write_recordings(serves: dict, out_dir, *, mode: str, table1_md: str, params: dict,
                     provenance: dict, court=None) -> list[Path]:
    """Write ``serve_<name>.rrd`` for each serve and ``serve_all.rrd`` (all side by side).

    Parameters
    ----------
    serves : dict[str, ServeRecordingData]
        Keys among ``flat, slice, kick`` (written in the paper's order).
    out_dir : path
        Output folder (created), normally ``recordings/``.
    mode : {"paper", "physics"}
        The pipeline mode (recorded in the provenance and the recording ids).
    table1_md : str
        Table 1 as Markdown.
    params : dict
        Model parameters ``{key: value}``; a value may be a number, array, string or a
        :class:`servelib.params.Entry` (then its unit, origin and source are shown too).
    provenance : dict
        From :func:`servelib.provenance.provenance`.
    court : servelib.court.CourtParams, optional
        Court geometry; ``CourtParams.from_data()`` by default.

    Returns
    -------
    list of Path
        The files written: per serve in ``flat, slice, kick`` order, then ``serve_all.rrd``.
        Each file is encoded in memory, written durably to a temporary name, renamed when
        complete and checked with :func:`verify_rrd`; inputs are checked before anything is
        written.
    """
    ordered, court, face_half = _check_inputs(serves, mode, table1_md, params, provenance, court)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    static_args = (table1_md, params, provenance)
    written = []
    for s, d in ordered.items():
        path = out / f"serve_{s}.rrd"
        _write_one(path, s, {s: d}, mode, static_args, face_half, court)
        written.append(path)
    path = out / "serve_all.rrd"
    _write_one(path, "all", ordered, mode, static_args, face_half, court)
    written.append(path)
    return written
