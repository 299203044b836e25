"""Serial chains described in ``data/chains/``: frames, forward kinematics and geometric Jacobians.

A chain is data (``data/chains/<name>.toml``): its joints in chain order, each with an axis, the
offset of its origin and, where its frame is a body's frame, that body. The default chain
``paper12`` is the 12-DOF upper-body chain of Section 2, described below; ``arm14`` is an
anatomical chain with a separate upper arm and forearm.

The paper composes the chain as rotation products (Sec. 2.3); each factor is a rotation about an
axis fixed in the frame it acts in, so the chain is a serial tree of twelve revolute joints. Written
in that form (joint ``j``: parent frame, fixed offset ``p0`` and pre-rotation ``R0`` in the parent
frame, local axis ``a``) the paper's equations read:

=====  =========================================  ===========================================
joint  paper                                      serial form (child = parent R0 Rot(a, theta))
=====  =========================================  ===========================================
3,2,1  R_torso = Rz(t3) Rx(t2) Ry(t1)             hip: z, then x, then y            (Eqs. 1, 3)
5,4    R_sh = R_torso Rz(t5) Ry(-t4)              sternal notch (0,0,H_torso): z, then -y  (Eq. 4)
6      R_upper = Rod(u_clav, t6) R_sh             = R_sh Rx(t6), at the shoulder (L_clav on x) (Eq. 5)
7      R_elbow(t7)                                hinge ``elbow_hinge``, zero at ``elbow_straight``
8      R_fore = Rod(u_arm, t8) R_upper R_elbow    = R_upper R_elbow Rx(t8)                  (Eq. 6)
10,9   R_hand = R_fore Rz(t10) Ry(t9)             wrist (L_upper on x): z, then y           (Eq. 7)
11,12  v_rkt = Rod(n_palm, a) d_thumb,            grip (L_hand on x): R_rkt = R_hand Rot(palm, a)
       n_rkt = Rod(v_rkt, b) n_palm               Rot(thumb, b); v_rkt = R_rkt thumb, n_rkt =
                                                  R_rkt palm                             (Eqs. 8, 9)
=====  =========================================  ===========================================

(``Rod(R a, t) R = R Rot(a, t)`` turns every rotation about a world axis into a body-axis one.)
The racket head is ``r_head = r_hip + R_torso (0,0,H) + L_clav u_clav + L_upper u_arm + L_hand
u_hand + L_rkt v_rkt`` (Eq. 10), with ``u_arm`` the distal-arm axis: read literally, ``u_arm = R_upper e_arm`` would ignore
theta_7 in the position sum and make theta_6 and theta_8 redundant, so the distal axis is used.

The five rigid bodies of Sec. 5 are the frames after joints 1 (torso), 4 (clavicle), 8 (distal arm),
9 (hand) and 12 (racket); the intermediate frames are massless. The torso's distributed twist
(Eq. 2) reaches its full value theta_3 at the shoulder level, which is all the rigid-body chain
sees; the torso is rigid in the dynamics.

Angles: radians in every function here; degrees only in ``data/``.
Arrays: ``q`` has shape ``(..., n_joints)`` in joint-number order (on ``paper12`` the paper's
theta_1..theta_12); joint-indexed outputs are in the same order; body-indexed outputs follow the
chain's :attr:`ChainModel.bodies`.

One forward kinematics serves the package: :func:`chain_frames` evaluates the recursion in an
internal layout (chain order, samples on the last axis, rotations by columns) with one numpy pass
per joint: a coordinate axis ``+-e_k`` turns two columns (no Rodrigues matrix, no 3x3 product),
sin/cos come once per joint from ``tan(q/2)``. :func:`forward_kinematics` writes its result in the
public layout above; :mod:`servelib.dynamics` uses :func:`chain_frames` directly.
"""

from __future__ import annotations

import dataclasses
import threading
import weakref
from dataclasses import dataclass

import numpy as np

from servelib.errors import DataFileError, InputError, as_finite_array
from servelib.params import DataFile, data_dir, load

#: The paper's chain ``paper12`` (``data/chains/paper12.toml``): its joint count, bodies, chain
#: order (paper numbers, root to tip: the order of the paper's products) and the joint (paper number)
#: whose frame is each body's frame. A :class:`ChainModel` carries its own; these describe the
#: default chain.
N_JOINTS = 12
BODIES = ("torso", "clavicle", "arm", "hand", "racket")
CHAIN_ORDER = (3, 2, 1, 5, 4, 6, 7, 8, 10, 9, 11, 12)
BODY_FRAME_JOINT = {"torso": 1, "clavicle": 4, "arm": 8, "hand": 9, "racket": 12}
POINTS = ("hip", "sternum", "shoulder", "wrist", "grip")
#: The values of the ``[presentation]`` keys of a chain file (:class:`Presentation`).
SYMBOLS = ("theta", "q")
EXPORT_NAMES = ("paper", "chain")
FIGURE_SETS = ("paper", "chain")
INPUTS = ("paper", "chain")


def default_chain() -> str:
    """The chain ``servelib reproduce`` runs and every chain argument defaults to
    (``data/kinematics.toml`` ``default.chain``, one of :func:`chain_names`)."""
    return load("kinematics").string("default.chain", chain_names())


@dataclass(frozen=True)
class Presentation:
    """How the artifacts show a chain (its file's ``[presentation]`` table).

    Attributes
    ----------
    symbol : str
        Joint symbol in figure text and recordings: ``"theta"`` (``theta_i``, ``θi``) or ``"q"``
        (``q_i``).
    export : str
        Names in the exported files (URDF, MJCF, OpenSim) and their joint mappings: ``"paper"``
        (joints ``theta_<n>``, mapping entries by the paper's index ``paper_joint``, the header of
        the paper's chain) or ``"chain"`` (joints ``joint_<n>``, entries by joint number and label).
    figures : str
        The figure set: ``"paper"`` (Figure 1 at the caption's angles, Angle7To10, torque7..10,
        Table 1, the paper's joint names in reports and the paper's recording tabs) or ``"chain"``
        (jointAngles, jointTorques and tabs grouped by the chain's bodies).
    """

    symbol: str = "q"
    export: str = "chain"
    figures: str = "chain"

    @property
    def paper(self) -> bool:
        """Whether the chain is shown with the paper's figures, tables and names."""
        return self.figures == "paper"

_EX, _EY, _EZ = np.eye(3)


def skew(v: np.ndarray) -> np.ndarray:
    """The matrix ``[v]x`` with ``[v]x w = v x w`` (batched over leading axes of ``v``)."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def vee(S: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` for the skew part of ``S``: ``vee([v]x) = v``."""
    S = np.asarray(S, dtype=float)
    return 0.5 * np.stack([S[..., 2, 1] - S[..., 1, 2], S[..., 0, 2] - S[..., 2, 0],
                           S[..., 1, 0] - S[..., 0, 1]], -1)


def rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Active right-handed rotation by ``angle`` (rad) about unit ``axis``: Sec. 2.3.2,
    ``R = I + sin(angle) K + (1 - cos(angle)) K^2`` with ``K = [axis]x``.

    ``axis`` has shape ``(..., 3)`` and ``angle`` the matching leading shape (broadcast);
    returns ``(..., 3, 3)``.
    """
    angle = np.asarray(angle, dtype=float)
    K = skew(np.asarray(axis, dtype=float))
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


@dataclass(frozen=True)
class Joint:
    """One revolute joint of the serial form: ``R_child = R_parent R0 Rot(axis, theta)``,
    ``o_child = o_parent + R_parent p0``.

    Attributes
    ----------
    number : int
        Joint number, 1-based (``q[..., number - 1]`` is its angle, rad); the paper's theta index
        on ``paper12``.
    parent : int
        Chain position of the parent joint, ``-1`` for the root (world-aligned, at ``r_hip``).
    p0 : ndarray (3,)
        Offset of this joint's origin in the parent frame, m.
    R0 : ndarray (3, 3)
        Fixed pre-rotation in the parent frame.
    axis : ndarray (3,)
        Unit rotation axis in the frame ``R_parent R0`` (equal in the child frame).
    label : str
        Human-readable name (figures, recordings, exports).
    """

    number: int
    parent: int
    p0: np.ndarray
    R0: np.ndarray
    axis: np.ndarray
    label: str = ""


@dataclass(frozen=True)
class ChainModel:
    """Fixed parameters of a serial chain (no state). Build with :meth:`from_data`.

    Attributes
    ----------
    joints : tuple of Joint
        In chain order (root to tip).
    r_hip_B : ndarray (3,)
        Root (hip) position in the body frame (origin on the ground below the hip), m.
    server_position_C : ndarray (3,)
        Body-frame origin in the court frame, m.
    lengths : dict
        Segment lengths by name, m (``data/chains/<name>.toml`` says which file holds them).
    palm, thumb : ndarray (3,)
        Racket-face normal and racket heading in the racket's (tip body's) frame at zero grip
        angles: the palm normal and thumb direction of the hand.
    convention : str
        Name of the convention set in ``data/kinematics.toml`` (``paper12``) or ``"chain"``.
    name : str
        Chain name (``data/chains/<name>.toml``).
    bodies : tuple of str
        The rigid bodies, root to tip; the last carries the racket head.
    points : tuple of str
        The name of each body's frame origin (drawing, recordings).
    chain_order : tuple of int
        Joint numbers in chain order.
    body_frame_joint : dict
        Body name -> number of the joint whose frame is the body's frame.
    head_length : str
        The length (of ``lengths``) from the tip body's origin to the racket-head centre, along
        ``thumb``.
    standing_hip : float or None
        The standing hip height of the chain's player, m (``r_hip_B`` may be a posture's hip, e.g.
        :func:`servelib.ik.model_at_hip`); ``None`` means ``r_hip_B[2]``.
    inputs : str
        Where the per-joint inputs live (``chain.inputs``): ``"paper"`` (``data/ik.toml``,
        ``data/trajectory.toml``, ``data/laws.toml``, in the paper's theta order, with the paper's
        joint groups and kinematic sequence) or ``"chain"`` (the chain's own file).
    presentation : Presentation
        How the artifacts show the chain (``[presentation]``).
    anatomy : bool
        Whether the chain's file has an ``[anatomy]`` table (the anatomical axes of its
        inter-segmental moments, :mod:`servelib.anatomy`).
    """

    joints: tuple
    r_hip_B: np.ndarray
    server_position_C: np.ndarray
    lengths: dict
    palm: np.ndarray
    thumb: np.ndarray
    convention: str
    name: str = ""
    bodies: tuple = BODIES
    points: tuple = POINTS
    chain_order: tuple = CHAIN_ORDER
    body_frame_joint: dict = dataclasses.field(default_factory=lambda: dict(BODY_FRAME_JOINT))
    head_length: str = "racket"
    standing_hip: float | None = None
    inputs: str = "paper"
    presentation: Presentation = Presentation()
    anatomy: bool = False

    @property
    def n_joints(self) -> int:
        """Number of joints (the length of ``q``'s last axis)."""
        return len(self.joints)

    @property
    def labels(self) -> tuple:
        """Joint labels in ``q`` order (joint number 1, 2, ...)."""
        by_number = {jt.number: jt.label for jt in self.joints}
        return tuple(by_number[n] for n in range(1, self.n_joints + 1))

    @property
    def head_local(self) -> np.ndarray:
        """Racket-head centre in the racket frame, m: ``L_rkt`` along the heading (Eq. 10)."""
        return self.lengths[self.head_length] * self.thumb

    def chain_index(self, number: int) -> int:
        """Chain position of the joint with ``number``."""
        return self.chain_order.index(number)

    def support(self, body: str) -> np.ndarray:
        """Boolean mask (n_joints,), ``q`` order: the joints that move ``body`` (its ancestors)."""
        if body not in self.body_frame_joint:
            raise InputError(f"body must be one of {self.bodies}, got {body!r}")
        mask = np.zeros(self.n_joints, dtype=bool)
        j = self.chain_index(self.body_frame_joint[body])
        while j >= 0:
            mask[self.joints[j].number - 1] = True
            j = self.joints[j].parent
        return mask

    @classmethod
    def from_data(cls, convention: str | None = None, data: DataFile | None = None,
                  chain: str | None = None) -> "ChainModel":
        """Build the chain ``chain`` (``data/chains/<chain>.toml``, default :func:`default_chain`).

        ``paper12`` takes its lengths, hip height and frames from ``data/kinematics.toml`` (or
        ``data``) and its axis symbols from the named convention set; a chain whose
        ``chain.lengths`` is ``"own"`` holds its lengths, hip height and axes itself.
        """
        chain = chain or default_chain()
        spec = load_chain(chain)
        d = data if data is not None else load("kinematics")
        fr = _ro(d.array("frames.server_position", "m", (3,), -20.0, 20.0))
        if spec.string("chain.lengths", ("kinematics", "own")) == "kinematics":
            names = sorted({k.split(".")[1] for k in d.keys("convention.")})
            convention = convention or d.string("default.convention", tuple(names))
            if convention not in names:
                raise InputError(f"convention must be one of {names}, got {convention!r}")
            c = f"convention.{convention}."
            src, lengths_table, hip_key = d, "lengths.", "lengths.hip_height"
            symbols = {k: _unit(d.array(c + k, "1", (3,), -1, 1), d.path.name, c + k)
                       for k in ("elbow_hinge", "palm", "thumb")}
            angles = {"elbow_straight": np.deg2rad(d.number(c + "elbow_straight", "deg", -360.0, 360.0))}
        else:
            if convention not in (None, "chain"):
                raise InputError(f"chain {chain!r} has its own axes; convention must be None, got {convention!r}")
            convention, src, lengths_table, hip_key = "chain", spec, "lengths.", "lengths.hip_height"
            symbols = {k.split(".", 1)[1]: _unit(spec.array(k, "1", (3,), -1, 1), spec.path.name, k)
                       for k in spec.keys("axes.")}
            angles = {}
        L = {k.split(".", 1)[1]: src.number(k, "m", 0.0, 2.0, lo_open=True)
             for k in src.keys(lengths_table) if k != hip_key}
        palm, thumb = (_axis_symbol(spec.string(f"chain.{k}"), symbols, spec, f"chain.{k}")
                       for k in ("face_normal", "heading"))
        if abs(palm @ thumb) > 1e-12:
            raise DataFileError(f"{spec.path.name}: chain.face_normal and chain.heading must be orthogonal "
                                f"(|n . v| <= 1e-12), got {palm @ thumb:g}")
        head_length = spec.string("chain.head_length")
        if head_length not in L:
            raise DataFileError(f"{spec.path.name}: chain.head_length = {head_length!r} is not one of the "
                                f"lengths {sorted(L)}")
        joints, bodies = _chain_joints(spec, L, symbols, angles)
        body_names = tuple(spec.entries["chain.bodies"].value)
        frame_of = {b: n for n, b in bodies.items()}
        if sorted(frame_of) != sorted(body_names) or len(frame_of) != len(bodies):
            raise DataFileError(f"{spec.path.name}: each of chain.bodies {body_names} must be the body of "
                                f"exactly one joint, got {bodies}")
        order = tuple(jt.number for jt in joints)
        if [frame_of[b] for b in body_names] != sorted(frame_of.values(), key=order.index):
            raise DataFileError(f"{spec.path.name}: chain.bodies must be listed root to tip")
        if joints[-1].number != frame_of[body_names[-1]]:
            raise DataFileError(f"{spec.path.name}: the last joint must carry the last body (the racket)")
        points = tuple(spec.entries["chain.points"].value)
        if len(points) != len(body_names):
            raise DataFileError(f"{spec.path.name}: chain.points must name one point per body")
        hip = src.number(hip_key, "m", 0.0, 2.5, lo_open=True)
        return cls(tuple(joints), _ro(hip * _EZ), fr, L, _ro(palm), _ro(thumb), convention,
                   name=chain, bodies=body_names, points=points, chain_order=order,
                   body_frame_joint=frame_of, head_length=head_length, standing_hip=hip,
                   inputs=spec.string("chain.inputs", INPUTS), presentation=presentation_of(spec),
                   anatomy=bool(spec.keys("anatomy.")))


def presentation_of(spec: DataFile) -> Presentation:
    """The :class:`Presentation` a chain file states (``presentation.symbol``, ``.export``,
    ``.figures``; each required)."""
    return Presentation(symbol=spec.string("presentation.symbol", SYMBOLS),
                        export=spec.string("presentation.export", EXPORT_NAMES),
                        figures=spec.string("presentation.figures", FIGURE_SETS))


def load_chain(name: str) -> DataFile:
    """The chain file ``data/chains/<name>.toml``, or :class:`InputError` naming the chains there."""
    names = chain_names()
    if name not in names:
        raise InputError(f"chain must be one of {names}, got {name!r}")
    return load(f"chains/{name}")


def chain_names() -> tuple:
    """The chains described in ``data/chains/`` (file stems, sorted)."""
    return tuple(sorted(p.stem for p in (data_dir() / "chains").glob("*.toml")))


_COORD_AXES = {f"{s}{a}": (1.0 if s == "+" else -1.0) * e
               for s in "+-" for a, e in zip("xyz", np.eye(3))}


def _axis_symbol(name: str, symbols: dict, spec: DataFile, key: str) -> np.ndarray:
    if name in _COORD_AXES:
        return _COORD_AXES[name].copy()
    if name in symbols:
        return np.array(symbols[name], float)
    raise DataFileError(f"{spec.path.name}: {key} = {name!r} is not an axis; expected one of "
                        f"{sorted(_COORD_AXES)} or {sorted(symbols)}")


def _chain_joints(spec: DataFile, L: dict, symbols: dict, angles: dict):
    """The serial joints of a chain file in file (chain) order, and ``{joint number: body}``."""
    numbers = list(dict.fromkeys(int(k.split(".")[1]) for k in spec.keys("joint.")))
    if sorted(numbers) != list(range(1, len(numbers) + 1)):
        raise DataFileError(f"{spec.path.name}: joints must be numbered 1..{len(numbers)}, got {numbers}")
    joints, bodies = [], {}
    for j, n in enumerate(numbers):
        k = f"joint.{n}."
        axis = _axis_symbol(spec.string(k + "axis"), symbols, spec, k + "axis")
        p0 = np.zeros(3)
        if k + "offset" in spec:
            off = spec.entries[k + "offset"].value
            if not (isinstance(off, list) and len(off) == 2 and off[0] in L):
                raise DataFileError(f"{spec.path.name}: {k}offset must be [length name, axis] with a length "
                                    f"of {sorted(L)}, got {off!r}")
            p0 = L[off[0]] * _axis_symbol(off[1], {}, spec, k + "offset")
        R0 = np.eye(3)
        if k + "pre_rotation" in spec:
            pr = spec.entries[k + "pre_rotation"].value
            if not (isinstance(pr, list) and len(pr) == 3 and pr[1] in angles):
                raise DataFileError(f"{spec.path.name}: {k}pre_rotation must be [axis, angle name, factor] "
                                    f"with an angle of {sorted(angles)}, got {pr!r}")
            R0 = rodrigues(_axis_symbol(pr[0], symbols, spec, k + "pre_rotation"), float(pr[2]) * angles[pr[1]])
        if k + "body" in spec:
            bodies[n] = spec.string(k + "body")
        joints.append(Joint(n, j - 1, _ro(p0), _ro(R0), _ro(axis), spec.string(k + "label")))
    return joints, bodies


def _unit(v, fname, key):
    n = np.linalg.norm(v)
    if not np.isclose(n, 1.0, atol=1e-12):
        raise DataFileError(f"{fname}: {key} must be a unit vector (| |v| - 1 | <= 1e-12), has norm {n:g}")
    return v / n


def perp_basis(n) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``(e1, e2)`` completing the unit vector ``n`` (3,) (or each of (N, 3)) to a
    right-handed orthonormal basis ``(n, e1, e2)``: ``e1 = n x a / |n x a|`` with ``a`` the
    coordinate axis least aligned with ``n``, ``e2 = n x e1``."""
    n = np.asarray(n, dtype=float)
    a = np.eye(3)[np.argmin(np.abs(n), axis=-1)]
    e1 = np.cross(n, a)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(n, e1)


def _ro(a):
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ChainState:
    """Forward-kinematics result for joint angles ``q`` (body frame unless named ``_C``).

    Attributes (``...`` = the batch shape of ``q``)
    ----------------------------------------------
    q : (..., 12) joint angles, rad.
    R_joint : (..., 12, 3, 3) frame after each joint, paper order.
    o_joint : (..., 12, 3) origin of each joint (a point on its axis), m.
    axis_W : (..., 12, 3) each joint's unit axis in the world (body) frame; ``n_i`` of Eq. 12.
    R_body : (..., n_bodies, 3, 3) rotation body -> world of the chain's bodies.
    o_body : (..., 5, 3) body-frame origins: hip, sternal notch, shoulder, wrist, grip, m.
    r_head_W : (..., 3) racket-head centre, m (Eq. 10).
    v_rkt_W : (..., 3) racket heading (unit, Eq. 8).
    n_rkt_W : (..., 3) racket-face normal (unit, Eq. 9).
    """

    q: np.ndarray
    R_joint: np.ndarray
    o_joint: np.ndarray
    axis_W: np.ndarray
    R_body: np.ndarray
    o_body: np.ndarray
    r_head_W: np.ndarray
    v_rkt_W: np.ndarray
    n_rkt_W: np.ndarray
    point_names: tuple = POINTS

    def points(self) -> dict:
        """Named chain points for drawing, root to tip: each body's origin (``paper12``: hip,
        sternum, shoulder, wrist, grip) and the racket head, each (..., 3), m."""
        o = self.o_body
        out = {name: o[..., k, :] for k, name in enumerate(self.point_names)}
        out["head"] = self.r_head_W
        return out


def check_q(q, name: str = "q", n: int = N_JOINTS) -> np.ndarray:
    """``q`` as a finite float array of shape ``(..., n)`` (rad), or :class:`InputError`."""
    q = as_finite_array(name, q)
    if q.ndim == 0 or q.shape[-1] != n:
        raise InputError(f"{name} must have shape (..., {n}) (joint angles in rad), got {q.shape}")
    return q


#: Samples per block of :func:`forward_kinematics` (keeps the working set in cache).
BLOCK = 1536
#: Up to this many samples :func:`chain_frames` multiplies batched 3x3 local rotations (fewer numpy
#: calls); above it it updates two columns per joint (less memory traffic). Same frames to round-off.
SMALL_N = 256


@dataclass(frozen=True)
class SerialChain:
    """Constant tables of a :class:`ChainModel` for :func:`chain_frames` (chain order, 0..n-1).

    Attributes
    ----------
    n, nb : int
        Number of joints and of bodies.
    R0 : tuple
        Per joint: the (3, 3) pre-rotation ``R0``, or ``None`` for the identity.
    coord : tuple
        Per joint: ``(k, l, m, sign)`` if the axis is the coordinate axis ``sign e_k`` (``(k, l, m)``
        cyclic), else ``None``.
    K : tuple
        Per joint: ``(K, K^2)`` with ``K = [axis]x`` for a general axis (Rodrigues), else ``None``.
    axis : ndarray (12, 3)
        Local unit axes.
    sign : ndarray (12, 1)
        Sign of each coordinate axis (1 for a general axis): ``Rot(-e_k, q) = Rot(e_k, -q)``.
    p0 : ndarray (12, 3)
        Offsets in the parent frame, m.
    o_root : ndarray (3, 1, 1)
        Origin of the first joint (hip + its ``p0``), m.
    to_chain, to_paper : ndarray (12,)
        Paper index of each chain position; chain position of each paper index.
    off : ndarray
        Chain positions ``j >= 1`` with a nonzero offset ``p0``.
    off_cum : ndarray (12, n_off)
        ``1`` where joint ``j`` lies at or after offset joint ``off[o]``.
    fb : ndarray (5,)
        Chain position of each body's frame joint (:data:`BODIES` order).
    body_off : ndarray (5, n_off)
        ``1`` where offset joint ``off[o]`` precedes body ``k``'s frame.
    coord_idx : tuple
        ``(joints, k, l, m)`` index arrays of the coordinate-axis joints.
    pair : tuple
        Per joint: the strided slice of the two columns a coordinate axis turns (``None`` else).
    pair_sign : ndarray (12, 2)
        Factors of ``sin q_j`` for those two columns (the axis sign folded in; 0 for a general axis).
    flat_R, body_R : ndarray (108,), (45,)
        Row of ``R.reshape(108, N)`` (column layout, chain order) holding each entry of the public
        ``R_joint[:, i, r, c]`` (paper order) and ``R_body[:, k, r, c]``.
    """

    R0: tuple
    coord: tuple
    K: tuple
    axis: np.ndarray
    sign: np.ndarray
    p0: np.ndarray
    o_root: np.ndarray
    to_chain: np.ndarray
    to_paper: np.ndarray
    off: np.ndarray
    off_cum: np.ndarray
    fb: np.ndarray
    body_off: np.ndarray
    coord_idx: tuple
    pair: tuple
    pair_sign: np.ndarray
    flat_R: np.ndarray
    body_R: np.ndarray
    n: int = N_JOINTS
    nb: int = len(BODIES)


_SERIAL: dict = {}
_PAIR_SIGN = {True: np.array([1.0, -1.0]), False: np.array([-1.0, 1.0])}


def serial_chain(model: ChainModel) -> SerialChain:
    """The :class:`SerialChain` tables of ``model`` (built once per model object, then cached)."""
    key = id(model)
    hit = _SERIAL.get(key)
    if hit is not None and hit[0]() is model:
        return hit[1]
    joints = model.joints
    N = len(joints)
    if any(jt.parent != j - 1 for j, jt in enumerate(joints)):
        raise InputError("model.joints must form a serial chain (parent = previous joint)")
    axis = np.array([jt.axis for jt in joints], float)
    R0s, coords, Ks, signs = [], [], [], []
    for jt, a in zip(joints, axis):
        R0 = np.asarray(jt.R0, float)
        R0s.append(None if np.array_equal(R0, np.eye(3)) else R0)
        k = int(np.argmax(np.abs(a)))
        if abs(abs(a[k]) - 1.0) < 1e-15 and np.count_nonzero(a) == 1:  # signed unit axis +-e_k
            coords.append((k, (k + 1) % 3, (k + 2) % 3, float(np.sign(a[k]))))
            Ks.append(None)
            signs.append(float(np.sign(a[k])))
        else:
            K = skew(a)
            coords.append(None)
            Ks.append((K, K @ K))
            signs.append(1.0)
    p0 = np.array([jt.p0 for jt in joints], float)
    off = np.array([j for j in range(1, N) if np.any(p0[j] != 0.0)], int)
    order = list(model.chain_order)
    fb = np.array([order.index(model.body_frame_joint[b]) for b in model.bodies])
    jj = np.arange(N)
    cj = [j for j in range(N) if coords[j] is not None]
    to_paper = np.array([order.index(n) for n in range(1, N + 1)])
    i, r, c = np.meshgrid(np.arange(N), np.arange(3), np.arange(3), indexing="ij")
    pair = tuple(None if co is None else slice(min(co[1:3]), max(co[1:3]) + 1, abs(co[2] - co[1]))
                 for co in coords)
    pair_sign = np.array([[0.0, 0.0] if co is None else co[3] * _PAIR_SIGN[co[1] < co[2]] for co in coords])
    ch = SerialChain(
        R0=tuple(R0s), coord=tuple(coords), K=tuple(Ks), axis=axis, sign=np.array(signs)[:, None], p0=p0,
        o_root=(np.asarray(model.r_hip_B, float) + p0[0])[:, None, None],
        to_chain=np.array([jt.number - 1 for jt in joints]),
        to_paper=to_paper,
        off=off, off_cum=(jj[:, None] >= off[None, :]).astype(float), fb=fb,
        body_off=(off[None, :] <= fb[:, None]).astype(float),
        coord_idx=(np.array(cj, int),) + tuple(np.array([coords[j][i] for j in cj], int) for i in range(3)),
        pair=pair, pair_sign=pair_sign, flat_R=(to_paper[i] * 9 + c * 3 + r).ravel(),
        body_R=(fb[:, None, None] * 9 + c[0] * 3 + r[0]).ravel(), n=N, nb=len(fb))
    _SERIAL[key] = (weakref.ref(model), ch)
    return ch


def half_angle_sincos(q):
    """``sin q, cos q`` (``q`` in rad) from ``t = tan(q/2)``: ``sin = 2t/(1+t^2)``,
    ``cos = (1-t^2)/(1+t^2)``. One vectorised ``tan`` instead of numpy's (here scalar-looped)
    float64 ``sin`` and ``cos``; exact to a few ulp, also at ``q = pi`` (``t`` ~ 1e16)."""
    t = np.tan(0.5 * q)
    t2 = t * t
    r = 1.0 / (1.0 + t2)
    return 2.0 * t * r, (1.0 - t2) * r


def joint_rotation(ch: SerialChain, j: int, Rp, c, s, out, tmp, axis_out=None, s2=None):
    """One factor of the Sec. 2.3 products: ``out = Rp R0_j Rot(a_j, q_j)``, rotations stored by
    columns (``Rp``, ``out``: (3 col, 3 row, ...)).

    ``c``, ``s``: ``cos q_j`` and ``sign_j sin q_j`` (broadcast against ``Rp[0, 0]``). A coordinate
    axis ``+-e_k`` keeps column ``k`` and turns columns ``l``, ``m`` by ``q_j`` (the elementary
    ``Rx``, ``Ry``, ``Rz`` of Eqs. 1, 3-7): ``l' = c l + s m``, ``m' = c m - s l``, both columns
    in one pass over the pair ``Rp[l], Rp[m]`` (a strided view). A general axis uses Rodrigues'
    formula (Sec. 2.3.2) ``Rot = I + s K + (1 - c) K^2``. Writes the world axis
    ``n_j = Rp R0_j a_j`` (Eq. 12) into ``axis_out`` if given. ``tmp``: scratch shaped like
    ``Rp[:2]``. ``s2``: ``ch.pair_sign[j] sin q_j`` shaped ``(2, 1, ...)`` if precomputed
    (``s`` is then not used for a coordinate axis).
    """
    R0 = ch.R0[j]
    if R0 is not None:  # Rpre = Rp R0: column m = sum_l R0[l, m] Rp[:, l]
        Rp = np.einsum("lr...,lm->mr...", Rp, R0)
    co = ch.coord[j]
    if co is not None:
        k, sg = co[0], co[3]
        if s2 is None:  # [s, -s] if l < m (the pair is (l, m)), else [-s, s] (the pair is (m, l))
            s = np.asarray(s)
            s2 = (ch.pair_sign[j] * sg).reshape((2, 1) + (1,) * s.ndim) * s
        P, out_P = Rp[ch.pair[j]], out[ch.pair[j]]
        np.multiply(P, c, out=out_P)
        np.multiply(P[::-1], s2, out=tmp)
        out_P += tmp
        out[k] = Rp[k]
        if axis_out is not None:
            np.multiply(Rp[k], sg, out=axis_out)
    else:
        K, K2 = ch.K[j]
        RK = np.einsum("lr...,lm->mr...", Rp, K)
        RK2 = np.einsum("lr...,lm->mr...", Rp, K2)
        np.add(Rp, RK * s, out=out)
        out += RK2 * (1.0 - c)
        if axis_out is not None:
            axis_out[...] = np.einsum("lr...,l->r...", Rp, ch.axis[j])


def joint_offset(p0, Rp, out):
    """``out = Rp p0``: the world offset of a joint from its parent's origin (Eq. 10's terms),
    ``Rp`` by columns; only the nonzero components of ``p0`` (m) are used."""
    out[...] = 0.0
    for l_, pl in enumerate(p0):
        if pl != 0.0:
            out += Rp[l_] * pl


def blocks(n: int, size: int) -> range:
    """Starts of the fewest blocks of at most ``size`` samples covering ``range(n)``, all of one
    length but the last (shorter by less than the number of blocks), so they share work arrays."""
    k = max(1, -(-n // size))
    return range(0, n, -(-n // k))


_THREAD = threading.local()
_MAX_WORK = 256  # entries of one work dict (arrays and their views for shorter blocks)


def thread_work(name: str) -> dict:
    """A work-array dict (:func:`work_array`) kept per thread and per ``name`` between calls, so
    repeated calls write into memory that is already mapped (the largest block seen stays
    allocated: a few MB at :data:`BLOCK`-sized blocks)."""
    d = getattr(_THREAD, "work", None)
    if d is None:
        d = _THREAD.work = {}
    return d.setdefault(name, {})


def work_array(work, name: str, shape: tuple) -> np.ndarray:
    """An uninitialised float array of ``shape``: ``work[name]`` (or its first ``shape[-1]`` samples)
    if ``work`` already holds one at least that long, else a new one stored there. ``work``: a
    dict kept by the caller across the blocks of one call, so each block writes into the same,
    already-mapped memory; ``None``: a new array."""
    if work is None:
        return np.empty(shape)
    key = (name, shape)
    a = work.get(key)
    if a is None:
        if len(work) > _MAX_WORK:  # many different block lengths: start afresh
            work.clear()
        base = work.get(name)
        if base is None or base.shape[:-1] != shape[:-1] or base.shape[-1] < shape[-1]:
            base = work[name] = np.empty(shape)
        a = work[key] = base[..., :shape[-1]]
    return a


def chain_frames(ch: SerialChain, qc=None, sc=None, joints=True, store_all=False, work=None):
    """Batched forward kinematics in the internal layout: chain order, samples LAST.

    The recursion of Sec. 2.3 in serial form, ``R_j = R_{j-1} R0_j Rot(a_j, q_j)`` (Eqs. 1, 3-9)
    and ``o_j = o_{j-1} + R_{j-1} p0_j`` (the sum of Eq. 10), one numpy pass per joint over all
    samples.

    Parameters
    ----------
    ch : SerialChain
        From :func:`serial_chain`.
    qc : ndarray (12, N), optional
        Joint angles in CHAIN order, rad.
    sc : (ndarray, ndarray), optional
        ``(sin q, cos q)`` of them instead, each (12, N) (``qc`` is then ignored).
    joints : bool
        Also return the world axes and joint origins.
    store_all : bool
        Return all twelve frames instead of the five body frames.
    work : dict, optional
        Work arrays (:func:`work_array`) for the large-batch variant; the returned arrays then live
        in ``work`` and are overwritten by the next call with the same ``work``.

    Returns
    -------
    Rb : ndarray (5, 3, 3, N) or (12, 3, 3, N)
        Body (or, with ``store_all``, all chain) rotations body -> world, ``Rb[k, l]`` the ``l``-th
        COLUMN of ``R_k``.
    ob : ndarray (3, 5, N)
        Body-frame origins, m.
    d : ndarray (3, n_off, N)
        World offsets ``R_{j-1} p0_j`` of the joints ``ch.off``, m.
    axis, o : ndarray (3, 12, N) or None
        With ``joints``: world unit axes ``n_j`` (Eq. 12) and joint origins ``o_j`` (m), chain order.
    """
    s, c = half_angle_sincos(qc) if sc is None else sc
    n = s.shape[-1]
    if n <= SMALL_N:
        return _chain_frames_small(ch, s * ch.sign, c, joints, store_all)
    # sin q_j times the factors of the two turned columns (axis signs included; a general axis has
    # sign 1 and uses s itself)
    s2 = np.multiply(ch.pair_sign[:, :, None, None], s[:, None, None, :],
                     out=work_array(work, "fk.s2", (ch.n, 2, 1, n)))
    Rall = work_array(work, "fk.Rall", (ch.n, 3, 3, n)) if store_all else None
    Rb = work_array(work, "fk.Rb", (ch.nb, 3, 3, n))
    roll = work_array(work, "fk.roll", (2, 3, 3, n))
    axis = work_array(work, "fk.axis", (3, ch.n, n)) if joints else None
    d = work_array(work, "fk.d", (3, len(ch.off), n))
    tmp = work_array(work, "fk.tmp", (2, 3, n))
    body_at = {int(j): k for k, j in enumerate(ch.fb)}
    off_at = {int(j): i for i, j in enumerate(ch.off)}
    Rp = np.broadcast_to(np.eye(3)[:, :, None], (3, 3, n))
    for j in range(ch.n):
        if j in off_at:
            joint_offset(ch.p0[j], Rp, d[:, off_at[j]])
        if store_all:
            out = Rall[j]
        else:  # only the body frames are kept; massless intermediate frames roll over two buffers
            out = Rb[body_at[j]] if j in body_at else roll[j % 2]
        joint_rotation(ch, j, Rp, c[j], s[j], out, tmp, axis[:, j] if joints else None, s2[j])
        Rp = out
    if store_all:
        Rb = Rall
    ob = np.matmul(ch.body_off, d, out=work_array(work, "fk.ob", (3, ch.nb, n)))
    ob += ch.o_root
    o = None
    if joints:
        o = np.matmul(ch.off_cum, d, out=work_array(work, "fk.o", (3, ch.n, n)))
        o += ch.o_root
    return Rb, ob, d, axis, o


def _chain_frames_small(ch: SerialChain, s, c, joints, store_all):
    """:func:`chain_frames` for few samples: all local rotations ``R0_j Rot(a_j, q_j)`` at once,
    then one batched 3x3 product per joint."""
    n = s.shape[-1]
    L = np.zeros((ch.n, 3, 3, n))
    jc, kc, lc, mc = ch.coord_idx
    if jc.size:  # Rot(e_k, q): e_l -> c e_l + s e_m, e_m -> -s e_l + c e_m
        L[jc, kc, kc] = 1.0
        L[jc, lc, lc] = c[jc]
        L[jc, mc, mc] = c[jc]
        L[jc, mc, lc] = s[jc]
        L[jc, lc, mc] = -s[jc]
    for j in range(ch.n):
        if ch.coord[j] is None:
            K, K2 = ch.K[j]
            L[j] = np.eye(3)[..., None] + K[..., None] * s[j] + K2[..., None] * (1.0 - c[j])
        if ch.R0[j] is not None:
            L[j] = np.einsum("ij,jkn->ikn", ch.R0[j], L[j])
    R = np.empty((ch.n, 3, 3, n))
    R[0] = L[0].transpose(1, 0, 2)
    for j in range(1, ch.n):  # by columns: Rc_j = L_j^T Rc_{j-1}
        np.einsum("mln,mrn->lrn", L[j], R[j - 1], out=R[j])
    d = np.einsum("jlrn,jl->rjn", R[ch.off - 1], ch.p0[ch.off])
    ob = ch.o_root + np.matmul(ch.body_off, d)
    axis = o = None
    if joints:
        if jc.size == ch.n:  # coordinate axes: n_j = sign_j (column k_j of R_j), a gather
            axis = np.multiply(R[jc, kc].transpose(1, 0, 2), ch.sign, out=np.empty((3, ch.n, n)))
        else:
            axis = np.einsum("jlrn,jl->rjn", R, ch.axis)
        o = ch.o_root + np.matmul(ch.off_cum, d)
    return (R if store_all else R[ch.fb]), ob, d, axis, o


def forward_kinematics(model: ChainModel, q) -> ChainState:
    """Frames, joint axes and racket state for joint angles ``q`` (rad, ``(..., n_joints)``).

    Evaluates the compositions of Sec. 2.3 (Eqs. 1-9) in their serial form and the position sum
    (Eq. 10) with :func:`chain_frames`, batched over the leading axes of ``q`` (in blocks of
    :data:`BLOCK` samples; Python loops over the blocks and the twelve joints only). The racket
    head, heading and face normal are ``r_head = o_grip + R_rkt (L_rkt d_thumb)``,
    ``v_rkt = R_rkt d_thumb`` and ``n_rkt = R_rkt n_palm`` (Eqs. 8-10).
    """
    NJ = model.n_joints
    q = check_q(q, n=NJ)
    batch = q.shape[:-1]
    Q = q.reshape(-1, NJ)
    n = Q.shape[0]
    ch = serial_chain(model)
    nb = len(model.bodies)
    R_joint, o_joint, axis_W = np.empty((n, NJ, 3, 3)), np.empty((n, NJ, 3)), np.empty((n, NJ, 3))
    R_body, o_body = np.empty((n, nb, 3, 3)), np.empty((n, nb, 3))
    R_joint_2, R_body_2 = R_joint.reshape(n, -1), R_body.reshape(n, -1)
    work, starts = thread_work("forward_kinematics"), blocks(n, BLOCK)
    for a in starts:
        b = min(n, a + starts.step)
        Rc, ob, _, axis, o = chain_frames(ch, Q[a:b].T[ch.to_chain], store_all=True, work=work)
        Rc2 = Rc.reshape(NJ * 9, b - a)
        R_joint_2[a:b] = Rc2[ch.flat_R].T             # columns, chain order -> (row, col), paper order
        R_body_2[a:b] = Rc2[ch.body_R].T
        o_joint[a:b] = o[:, ch.to_paper].T
        axis_W[a:b] = axis[:, ch.to_paper].T
        o_body[a:b] = ob.T
    # R_rkt (L_rkt d_thumb, d_thumb, n_palm): one (3N, 3) x (3, 3) product
    local = np.stack([model.head_local, model.thumb, model.palm], -1)
    rkt = (R_body[:, -1].reshape(-1, 3) @ local).reshape(n, 3, 3)
    r_head = o_body[:, -1] + rkt[..., 0]
    return ChainState(q=q, R_joint=R_joint.reshape(batch + (NJ, 3, 3)),
                      o_joint=o_joint.reshape(batch + (NJ, 3)),
                      axis_W=axis_W.reshape(batch + (NJ, 3)),
                      R_body=R_body.reshape(batch + (nb, 3, 3)), o_body=o_body.reshape(batch + (nb, 3)),
                      r_head_W=r_head.reshape(batch + (3,)),
                      v_rkt_W=np.ascontiguousarray(rkt[..., 1]).reshape(batch + (3,)),
                      n_rkt_W=np.ascontiguousarray(rkt[..., 2]).reshape(batch + (3,)),
                      point_names=model.points)


def body_point_W(state: ChainState, body: str, p_local, bodies: tuple = BODIES) -> np.ndarray:
    """World position (m) of the point ``p_local`` (m, body frame) fixed in ``body`` (one of
    ``bodies``, the chain's :attr:`ChainModel.bodies`)."""
    k = bodies.index(body) if body in bodies else None
    if k is None:
        raise InputError(f"body must be one of {bodies}, got {body!r}")
    return state.o_body[..., k, :] + state.R_body[..., k, :, :] @ np.asarray(p_local, dtype=float)


def point_jacobian(model: ChainModel, state: ChainState, body: str, p_W) -> np.ndarray:
    """Translational geometric Jacobian of a point fixed in ``body`` (Eq. 11).

    Column ``i`` is ``n_i x (p - o_i)`` for the joints that move ``body`` and zero otherwise, so
    ``v_p = J dq/dt`` with ``dq/dt`` in rad/s and ``v_p`` in m/s. ``p_W`` (m) has shape ``(..., 3)``
    matching the state's batch. Returns ``(..., 3, 12)``.
    """
    p_W = np.asarray(p_W, dtype=float)
    cols = np.cross(state.axis_W, p_W[..., None, :] - state.o_joint) * model.support(body)[:, None]
    return np.swapaxes(cols, -1, -2)


def rotational_jacobian(model: ChainModel, state: ChainState, body: str) -> np.ndarray:
    """Rotational geometric Jacobian of ``body``: ``omega = J dq/dt`` (Eq. 12), ``(..., 3, 12)``."""
    return np.swapaxes(state.axis_W * model.support(body)[:, None], -1, -2)


def head_jacobian(model: ChainModel, state: ChainState) -> np.ndarray:
    """Translational Jacobian of the racket-head centre, ``J_v`` of Eqs. 11 and 16, ``(..., 3, 12)``."""
    return point_jacobian(model, state, "racket", state.r_head_W)


def to_court(model: ChainModel, p_B) -> np.ndarray:
    """Body-frame points (m) -> court frame of Sec. 3 (a translation by ``server_position_C``)."""
    return np.asarray(p_B, dtype=float) + model.server_position_C


def to_body(model: ChainModel, p_C) -> np.ndarray:
    """Court-frame points (m) -> body frame of Sec. 2."""
    return np.asarray(p_C, dtype=float) - model.server_position_C
