"""Inter-segmental moments of a chain (the 12-DOF chain of Sec. 2, or ``arm14``) resolved in
anatomical axes.

The paper's torques ``tau_j`` (Sec. 5, Eq. 29) are generalized forces about its own joint axes. At
each interface between a proximal and a distal body the proximal one exerts a force ``F`` and a
moment ``M`` (about the interface's centre, world frame) on the distal subtree; Newton-Euler
(Eqs. 26-27) over the subtree gives::

    F = sum_k m_k (a_G,k - g),   M = sum_k [(G_k - o) x m_k (a_G,k - g) + I_k alpha_k + omega_k x I_k omega_k]

and the joints at that interface carry ``tau_j = n_j . M`` (virtual power). Body velocities and
accelerations come from the forward recursion of the serial chain written here on its own
(world frame, from the forward kinematics' frames): ``omega_j = omega_p + n_j qd_j``,
``alpha_j = alpha_p + n_j qdd_j + omega_p x n_j qd_j``, origins
``a_j = a_p + alpha_p x d + omega_p x (omega_p x d)``.

Interfaces (:func:`interfaces`): one per body, named by the body's origin (``model.points``),
between the previous body (the ground for the first) and that body, carrying the joints in
between. On ``paper12`` (proximal -> distal, centre, paper joints): ``hip`` (ground -> torso, hip,
3 2 1), ``sternum`` (torso -> clavicle, sternal notch, 5 4), ``shoulder`` (clavicle -> arm,
glenohumeral centre, 6 7 8), ``wrist`` (arm -> hand, 10 9), ``grip`` (hand -> racket, 11 12). On
``arm14``: ``hip`` (1 2 3), ``sternum`` (4 5), ``shoulder`` (clavicle -> upper_arm, 6 7 8),
``elbow`` (upper_arm -> forearm, elbow centre, 9 10), ``wrist`` (forearm -> hand, 11 12), ``grip``
(hand -> racket, 13 14).

The anatomical moments of ``paper12`` follow (:func:`anatomical_moments`); those of a chain with an
``[anatomy]`` table in its file (``arm14``: shoulder internal rotation and horizontal adduction,
elbow varus, elbow flexion, forearm pronation, wrist flexion, radial deviation and axial moment)
are read from that table (:func:`net_joint_moments`): each names an interface, a frame and a
signed axis, stated there with its source.

Anatomical axes (ISB, Wu et al. 2005, J Biomech 38:981-992, where the chain allows):

* thorax = the torso body: ISB X_t anterior = torso +y (toward the net), Y_t superior = +z,
  Z_t to the right = +x (the dominant side of a right-handed server);
* humerus: the chain's upper-arm line is the theta6 axis (frame after theta6, +x from the shoulder
  outward along the clavicle/upper-arm line, Sec. 2.3); its long axis points distally, ISB Y_h
  points proximally (Y_h = -x). External rotation is +theta6 (data/ik.toml: ER = theta6 - 90), so
  the internal-rotation moment is ``-x_h . M_shoulder = -tau6``;
* horizontal adduction at the shoulder: about the thorax's superior axis, + moving the arm
  anteriorly (+theta5 direction): ``Y_t . M_shoulder``;
* forearm = the arm body distal of the shoulder (Sec. 2: upper arm and forearm are one rigid
  segment): x longitudinal (distal), y the elbow-hinge/thumb line, z sagittal. Wrist flexion
  (+ toward the palm, theta9) about +y, radial deviation (+ toward the thumb, theta10) about +z,
  axial (pronation/supination sense of the arm's twist) about +x: ``M_wrist`` resolved in these
  proximal axes (ISB forearm: Y_f long axis, Z_f medio-lateral, X_f anterior).

What ``paper12`` cannot show: the elbow. The paper's theta7 (the 'elbow' angle of Eq. 6) is a
hinge at the shoulder centre, followed by one rigid shoulder-to-wrist segment; there is no joint
between a humerus and a forearm, so neither an elbow varus moment (Elliott et al. 2003 measure
67.6 N m) nor an elbow flexion moment exists in the model. The ``shoulder`` moment carries the
whole arm; its component on the theta7 axis is the lumped joint in the elbow's place. Without a
forearm that turns about the humerus there is no maximal external rotation either (the event of
Elliott et al.'s moments and of Fleisig et al.'s 172 deg, :func:`trunk_external_rotation`), so
``paper12`` is never compared at MER (:func:`has_elbow`). ``arm14``
has an elbow; its varus moment is the ``elbow`` moment on the axis normal to the flexion axis and
the forearm's long axis, in the frame after flexion (positive = varus, resisting valgus; the
chain file's ``anatomy.elbow_varus``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servelib.dynamics import BodyParams
from servelib.errors import DataFileError, InputError, as_finite_array
from servelib.kinematics import _COORD_AXES, ChainModel, forward_kinematics, load_chain

#: paper12's interfaces (:func:`interfaces`): name -> (proximal body or None for the ground, distal
#: body, paper joints there)
INTERFACES = {
    "hip": (None, "torso", (3, 2, 1)),
    "sternum": ("torso", "clavicle", (5, 4)),
    "shoulder": ("clavicle", "arm", (6, 7, 8)),
    "wrist": ("arm", "hand", (10, 9)),
    "grip": ("hand", "racket", (11, 12)),
}


@dataclass(frozen=True)
class InterfaceWrenches:
    """Forces and moments (world frame) the proximal body exerts on the distal subtree.

    Attributes
    ----------
    force : dict name -> (N, 3), N.
    moment : dict name -> (N, 3), N m, about the interface centre.
    centre : dict name -> (N, 3), m.
    R_proximal : dict name -> (N, 3, 3) rotation proximal body -> world (identity for the hip).
    R_humerus : (N, 3, 3) the humerus frame, world: on ``paper12`` the frame after theta6
        (upper-arm line), on a chain with an ``upper_arm`` body that body's frame.
    R_joint : (N, n_joints, 3, 3) the frame after each joint (joint-number order), world.
    R_body : (N, n_bodies, 3, 3) the body frames, world.
    """

    force: dict
    moment: dict
    centre: dict
    R_proximal: dict
    R_humerus: np.ndarray
    R_joint: np.ndarray = None
    R_body: np.ndarray = None

    def in_proximal(self, name: str) -> np.ndarray:
        """``moment[name]`` in the proximal body's axes (N, 3), N m."""
        return np.einsum("nji,nj->ni", self.R_proximal[name], self.moment[name])


def _cross(a, b):
    return np.cross(a, b)


def interfaces(model: ChainModel) -> dict:
    """The chain's interfaces: ``{name: (proximal body or None, distal body, joint numbers)}``, one
    per body (root to tip), named by the body's origin (``model.points``); the joints are those
    from the proximal body's frame joint (exclusive) to the distal one's (inclusive), chain order.
    On ``paper12`` this is :data:`INTERFACES`."""
    out, start = {}, 0
    order = list(model.chain_order)
    for k, (name, b) in enumerate(zip(model.points, model.bodies)):
        end = order.index(model.body_frame_joint[b]) + 1
        out[name] = (model.bodies[k - 1] if k else None, b, tuple(order[start:end]))
        start = end
    return out


def interface_wrenches(model: ChainModel, body: BodyParams, q, qd, qdd, a_root=None) -> InterfaceWrenches:
    """Newton-Euler wrenches at the chain's interfaces (:func:`interfaces`, module docstring).

    Parameters
    ----------
    model, body : ChainModel, BodyParams
    q, qd, qdd : array_like (N, n_joints) or (n_joints,)
        Joint angles (rad), rates (rad/s), accelerations (rad/s^2), joint-number order.
    a_root : array_like (N, 3) or (3,), optional
        Prescribed world acceleration of the root (hip), m/s^2 (:mod:`servelib.hipdrive`);
        ``None``: the hip stands still.

    Returns
    -------
    InterfaceWrenches
        Per interface the force (N) and the moment (N m, about the interface centre, world axes)
        the proximal body exerts on the distal subtree (gravity ``body.g`` included).
    """
    nj = model.n_joints
    if not isinstance(body, BodyParams) or len(body.masses) != len(model.bodies):
        raise InputError(f"body must be a BodyParams with one entry per body of the chain {model.name!r} "
                         f"({len(model.bodies)})")
    q, qd, qdd = (np.atleast_2d(as_finite_array(nm, x)) for nm, x in (("q", q), ("qd", qd), ("qdd", qdd)))
    if not (q.shape == qd.shape == qdd.shape) or q.shape[-1] != nj:
        raise InputError(f"q, qd, qdd must share a shape (N, {nj}), got {q.shape}, {qd.shape}, {qdd.shape}")
    st = forward_kinematics(model, q)
    n = q.shape[0]
    a0 = np.zeros((n, 3)) if a_root is None else np.broadcast_to(as_finite_array("a_root", a_root), (n, 3))
    # forward recursion in chain order (world frame)
    w_after, al_after, a_org = {}, {}, {}
    for jt in model.joints:
        i = jt.number - 1
        if jt.parent < 0:
            wp, alp, ap, op = np.zeros((n, 3)), np.zeros((n, 3)), a0, np.broadcast_to(model.r_hip_B, (n, 3))
        else:
            pn = model.joints[jt.parent].number
            wp, alp, ap, op = w_after[pn], al_after[pn], a_org[pn], st.o_joint[:, pn - 1]
        nj = st.axis_W[:, i]
        d = st.o_joint[:, i] - op
        a_org[jt.number] = ap + _cross(alp, d) + _cross(wp, _cross(wp, d))
        w_after[jt.number] = wp + nj * qd[:, i:i + 1]
        al_after[jt.number] = alp + nj * qdd[:, i:i + 1] + _cross(wp, nj * qd[:, i:i + 1])
    # per body: force and moment about the world origin of m (a_G - g) and the Euler term
    F_b, M0_b = {}, {}
    bodies = tuple(model.bodies)
    for k, name in enumerate(bodies):
        j = model.body_frame_joint[name]
        R = st.R_body[:, k]
        o = st.o_body[:, k]
        r = np.einsum("nij,j->ni", R, body.com_local[k])
        w, al = w_after[j], al_after[j]
        aG = a_org[j] + _cross(al, r) + _cross(w, _cross(w, r))
        Iw = np.einsum("nij,jk,nlk->nil", R, body.inertia_local[k], R)
        F = body.masses[k] * (aG - body.g)
        N = np.einsum("nij,nj->ni", Iw, al) + _cross(w, np.einsum("nij,nj->ni", Iw, w))
        F_b[name], M0_b[name] = F, _cross(o + r, F) + N
    force, moment, centre, Rp = {}, {}, {}, {}
    for name, (prox, dist, joints) in interfaces(model).items():
        sub = bodies[bodies.index(dist):]                  # the chain is serial: distal = the rest
        F = sum(F_b[b] for b in sub)
        M0 = sum(M0_b[b] for b in sub)
        c = st.o_body[:, bodies.index(dist)]
        force[name], centre[name] = F, c
        moment[name] = M0 - _cross(c, F)
        Rp[name] = (np.broadcast_to(np.eye(3), (n, 3, 3)) if prox is None
                    else st.R_body[:, bodies.index(prox)])
    if paper_axes(model):
        R_hum = st.R_joint[:, 5]
    else:
        R_hum = st.R_body[:, bodies.index("upper_arm")] if "upper_arm" in bodies else None
    return InterfaceWrenches(force, moment, centre, Rp, R_hum, st.R_joint, st.R_body)


@dataclass(frozen=True)
class AnatomicalMoments:
    """Shoulder, elbow and wrist moments in anatomical axes (module docstring), each (N,), N m:
    the moment the proximal segment exerts on the distal one.

    ``shoulder_internal_rotation`` (about the humeral long axis, + internal),
    ``shoulder_horizontal_adduction`` (about the thorax superior axis, + adduction),
    ``shoulder_thorax`` (N, 3): the shoulder moment in ISB thorax axes (X_t anterior, Y_t superior,
    Z_t right); ``wrist_flexion`` (+ flexion), ``wrist_radial_deviation`` (+ radial),
    ``wrist_axial`` (+ about the forearm's distal long axis); ``lumped_elbow`` the shoulder moment on
    the theta7 axis (the joint in the elbow's place, = tau7; ``paper12`` only, else ``None``).
    On a chain with an elbow (``arm14``; ``None`` on ``paper12``): ``elbow_varus`` (+ varus,
    resisting valgus), ``elbow_flexion`` (+ flexion), ``forearm_pronation`` (+ pronation), with the
    axes of the chain file's ``[anatomy]`` table (:func:`net_joint_moments`).
    """

    shoulder_internal_rotation: np.ndarray
    shoulder_horizontal_adduction: np.ndarray
    shoulder_thorax: np.ndarray
    wrist_flexion: np.ndarray
    wrist_radial_deviation: np.ndarray
    wrist_axial: np.ndarray
    lumped_elbow: np.ndarray | None
    elbow_varus: np.ndarray | None = None
    elbow_flexion: np.ndarray | None = None
    forearm_pronation: np.ndarray | None = None


def anatomy_table(model: ChainModel) -> dict:
    """The chain file's ``[anatomy]`` table: ``{moment name: (interface, frame, unit axis (3,))}``.

    ``frame`` is a body of ``model.bodies`` or ``"joint_<n>"`` (the frame after joint ``n``); the
    axis is a signed coordinate axis of that frame (``"+x"``, ``"-y"``, ...). Empty if the chain
    has no such table (``paper12``: :func:`anatomical_moments` states its axes in code)."""
    spec = load_chain(model.name)
    names = interfaces(model)
    frames = set(model.bodies) | {f"joint_{n}" for n in range(1, model.n_joints + 1)}
    out = {}
    for key in spec.keys("anatomy."):
        v = spec.entries[key].value
        if not (isinstance(v, list) and len(v) == 3 and v[0] in names and v[1] in frames and v[2] in _COORD_AXES):
            raise DataFileError(f"{spec.path.name}: {key} must be [interface, frame, axis] with an interface of "
                                f"{sorted(names)}, a frame of {sorted(frames)} and an axis of {sorted(_COORD_AXES)}, "
                                f"got {v!r}")
        out[key.split(".", 1)[1]] = (v[0], v[1], _COORD_AXES[v[2]].copy())
    return out


def net_joint_moments(model: ChainModel, body: BodyParams, q, qd, qdd, wrenches: InterfaceWrenches | None = None) -> dict:
    """The net joint moments of the chain file's ``[anatomy]`` table (:func:`anatomy_table`).

    Each moment is ``(R_frame a) . M_interface``: the moment (N m) the proximal body exerts on the
    distal subtree about the interface centre (:func:`interface_wrenches`, gravity included),
    resolved on the signed axis ``a`` of the frame (a body frame or the frame after a joint).
    The table states each axis, its positive sense and its source (``arm14``: ISB axes, Wu et al.
    2005; the elbow varus moment of Fleisig et al. 1995 and Elliott et al. 2003).

    Returns ``{name: (N,)}`` in the table's order, N m.
    """
    W = wrenches if wrenches is not None else interface_wrenches(model, body, q, qd, qdd)
    out = {}
    for name, (iface, frame, a) in anatomy_table(model).items():
        R = (W.R_joint[:, int(frame.split("_")[1]) - 1] if frame.startswith("joint_")
             else W.R_body[:, model.bodies.index(frame)])
        out[name] = np.einsum("ni,ni->n", R @ a, W.moment[iface])
    return out


def anatomical_moments(model: ChainModel, body: BodyParams, q, qd, qdd, a_root=None) -> AnatomicalMoments:
    """Resolve :func:`interface_wrenches` at the shoulder, elbow (if the chain has one) and wrist in
    anatomical axes: ``paper12`` as the module docstring states, another chain by its file's
    ``[anatomy]`` table (:func:`net_joint_moments`). ``a_root``: the hip's prescribed acceleration
    (m/s^2, :func:`interface_wrenches`)."""
    W = interface_wrenches(model, body, q, qd, qdd, a_root)
    if not paper_axes(model):
        return _table_moments(model, body, W)
    st = forward_kinematics(model, np.atleast_2d(q))
    Msh = W.moment["shoulder"]
    Rt = st.R_body[:, model.bodies.index("torso")]
    thorax = np.stack([np.einsum("ni,ni->n", Rt[:, :, 1], Msh), np.einsum("ni,ni->n", Rt[:, :, 2], Msh),
                       np.einsum("ni,ni->n", Rt[:, :, 0], Msh)], axis=-1)
    ir = -np.einsum("ni,ni->n", W.R_humerus[:, :, 0], Msh)
    Mw = W.in_proximal("wrist")
    elbow = np.einsum("ni,ni->n", st.axis_W[:, 6], Msh)
    return AnatomicalMoments(ir, thorax[:, 1], thorax, Mw[:, 1], Mw[:, 2], Mw[:, 0], elbow)




def paper_axes(model: ChainModel) -> bool:
    """Whether ``model``'s anatomical axes are the paper's, as the module docstring states them: a
    chain with the paper's joints (``chain.inputs = "paper"``) and no ``[anatomy]`` table of its own."""
    return model.inputs == "paper" and not model.anatomy


def _table_moments(model: ChainModel, body: BodyParams, W: InterfaceWrenches) -> AnatomicalMoments:
    """:class:`AnatomicalMoments` of a chain with an ``[anatomy]`` table; the shoulder moment in
    ISB thorax axes from the torso frame as on ``paper12``."""
    m = net_joint_moments(model, body, None, None, None, wrenches=W)
    need = ("shoulder_internal_rotation", "shoulder_horizontal_adduction", "wrist_flexion",
            "wrist_radial_deviation", "wrist_axial")
    missing = [k for k in need if k not in m]
    if missing:
        raise DataFileError(f"chains/{model.name}.toml: [anatomy] must define {', '.join(missing)}")
    Msh = W.moment["shoulder"]
    Rt = W.R_body[:, model.bodies.index("torso")]
    thorax = np.stack([np.einsum("ni,ni->n", Rt[:, :, c], Msh) for c in (1, 2, 0)], axis=-1)
    return AnatomicalMoments(m["shoulder_internal_rotation"], m["shoulder_horizontal_adduction"], thorax,
                             m["wrist_flexion"], m["wrist_radial_deviation"], m["wrist_axial"], None,
                             m.get("elbow_varus"), m.get("elbow_flexion"), m.get("forearm_pronation"))


# --------------------------------------------------------------------------------------------------
# Events of the swing: maximal external rotation (MER), measured as Fleisig et al. measure it
# --------------------------------------------------------------------------------------------------
def has_elbow(model: ChainModel) -> bool:
    """Whether ``model`` has an elbow: an ``upper_arm`` and a ``forearm`` body (``arm14``). A chain
    whose arm is one rigid shoulder-to-wrist segment (``paper12``, Sec. 2) has neither a forearm
    direction about the humerus nor, therefore, a maximal external rotation."""
    return "upper_arm" in model.bodies and "forearm" in model.bodies


def arm_axes(model: ChainModel, q, state=None) -> tuple:
    """``(h, f, anterior)`` (N, 3) world unit vectors: the humerus's long axis (shoulder to elbow),
    the forearm's (elbow to wrist) and the trunk's anterior axis (ISB thorax X = torso +y), from the
    joint centres (``points``: shoulder, elbow, wrist). :class:`InputError` on a chain without an
    elbow (:func:`has_elbow`)."""
    if not has_elbow(model):
        raise InputError(f"chain {model.name!r} has no elbow (no upper_arm and forearm bodies): the forearm's "
                         "rotation about the humerus, and with it maximal external rotation, is undefined")
    st = forward_kinematics(model, np.atleast_2d(q)) if state is None else state
    b = list(model.bodies)
    anterior = st.R_body[:, b.index("torso"), :, 1]
    sh, el, wr = (st.o_body[:, b.index(n)] for n in ("upper_arm", "forearm", "hand"))
    h, f = el - sh, wr - el
    return (h / np.linalg.norm(h, axis=-1, keepdims=True), f / np.linalg.norm(f, axis=-1, keepdims=True), anterior)


def trunk_external_rotation(model: ChainModel, q, state=None, branch_low: float = -np.pi / 2) -> tuple:
    """Shoulder external rotation referenced to the trunk, as Fleisig et al. measure it: the angle
    of the forearm about the humeral long axis from the trunk's anterior axis, both projected on
    the plane normal to the humerus; 0 = forearm forward (arm abducted, elbow flexed), +90 =
    forearm up, 180 = forearm back (positive external). Independent of the joint angles' frames
    (the shoulder girdle's in particular).

    Returns ``(er, sin_elbow)``: ``er`` (N,) rad, continuous over the samples (unwrapped, the first
    sample in ``[branch_low, branch_low + 2 pi)``), and ``sin_elbow`` (N,) the sine of the angle
    between forearm and humerus (the length of the projected forearm): the angle is undefined
    where the elbow is straight."""
    er, s = external_rotation_angle(model, q, state)
    er = np.unwrap(er)
    er += 2 * np.pi * np.floor((branch_low + 2 * np.pi - er[0]) / (2 * np.pi))
    return er, s


def external_rotation_angle(model: ChainModel, q, state=None) -> tuple:
    """The angle of :func:`trunk_external_rotation` sample by sample, in ``(-pi, pi]`` (not
    unwrapped: each row of ``q`` on its own, as a linearisation's perturbed postures need), and
    ``sin_elbow``. ``(er, sin_elbow)``, (N,) rad and (N,)."""
    h, f, a = arm_axes(model, q, state)
    fp = f - np.einsum("ni,ni->n", f, h)[:, None] * h
    r0 = a - np.einsum("ni,ni->n", a, h)[:, None] * h
    r0 /= np.linalg.norm(r0, axis=-1, keepdims=True)
    r90 = np.cross(h, r0)
    return np.arctan2(np.einsum("ni,ni->n", fp, r90), np.einsum("ni,ni->n", fp, r0)), np.linalg.norm(fp, axis=-1)


def mer_sample(model: ChainModel, q, min_elbow_flexion: float, state=None, branch_low: float = -np.pi / 2) -> int:
    """The sample of maximal external rotation (MER): the largest :func:`trunk_external_rotation`
    among the samples whose elbow is flexed at least ``min_elbow_flexion`` (rad; the angle is
    undefined at a straight elbow). :class:`InputError` if no sample qualifies."""
    er, s = trunk_external_rotation(model, q, state, branch_low)
    ok = s >= np.sin(min_elbow_flexion)
    if not ok.any():
        raise InputError(f"no sample of the swing has the elbow flexed by at least "
                         f"{np.rad2deg(min_elbow_flexion):g} deg: maximal external rotation is undefined")
    return int(np.flatnonzero(ok)[np.argmax(er[ok])])
