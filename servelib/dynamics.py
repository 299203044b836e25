"""Inverse dynamics of the 12-DOF chain (Section 5): Newton-Euler per body, virtual-power projection.

Two paths give the generalized joint torques of a trajectory ``q(t)``:

* :func:`inverse_dynamics_paper` follows the paper's recipe literally (Secs. 5.1-5.3): body
  centre-of-mass accelerations and angular velocities/accelerations by central differences of the
  forward kinematics in time (step ``h``, 2 ms in the paper), Jacobians ``J_v,k``, ``J_w,k`` by
  central differences of the forward kinematics in ``q``, then
  ``F_k = m_k (a_G,k - g)``, ``N_k = I_k alpha_k + omega_k x I_k omega_k`` with
  ``I_k = R_k I_k^body R_k^T`` (Sec. 5.1) and the projection
  ``tau = sum_k J_v,k^T F_k + J_w,k^T N_k`` (Eq. ``projection``, Sec. 5.2).
* :func:`inverse_dynamics` evaluates the same projection exactly: analytic Jacobians, and body
  velocities/accelerations by the forward recursion over the serial chain
  (``omega_j = omega_{j-1} + n_j qd_j``, ``alpha_j = alpha_{j-1} + n_j qdd_j + omega_{j-1} x n_j qd_j``,
  origin accelerations ``a_j = a_{j-1} + alpha_{j-1} x d_j + omega_{j-1} x (omega_{j-1} x d_j)``),
  vectorised over samples with a loop over the twelve joints only.

Both split the torque into an inertial and a gravitational part (Sec. 5.3),
``tau_in = sum_k J_v,k^T m_k a_G,k + J_w,k^T N_k`` and ``tau_g = -sum_k J_v,k^T m_k g``, and return
:class:`Torques` with ``tau = tau_in + tau_g`` exactly.
The exact path also takes a prescribed world acceleration of the root (the hip), ``a_root``: it
adds ``m_k a_root`` to every ``m_k a_G,k`` of ``tau_in`` (the gravity term with ``g`` replaced by
``-a_root``), ``tau_g`` staying pure gravity.

The chain is any :class:`~servelib.kinematics.ChainModel` (``paper12``, the paper's 12 joints and
five bodies; ``arm14``, 14 joints and six bodies with a separate upper arm and forearm);
:meth:`BodyParams.from_data` builds either chain's bodies from de Leva's (1996) segments.

Sign convention: ``tau_i`` (N m) is the generalized force that the actuator at joint ``i`` exerts
on the distal bodies about ``+n_i`` (the joint's unit axis, :func:`servelib.kinematics.forward_kinematics`
``axis_W``), i.e. the torque that produces the motion: ``tau . qd`` is the power delivered to the
chain. It equals Pinocchio's ``rnea`` on the model written by :mod:`servelib.urdf`.

Units: SI; angles in rad, ``qd`` in rad/s, ``qdd`` in rad/s^2, torques in N m. Joint vectors are in
the paper's order theta_1..theta_12; body-indexed arrays follow :data:`servelib.kinematics.BODIES`.

Internally arrays keep samples on the last (contiguous) axis and components first: vectors
``(3, ..., N)``, rotations by columns ``(..., 3 col, 3 row, N)``; samples are processed in blocks
(:data:`CHUNK`, :data:`PAPER_CHUNK`) and the sums over the chain are matrix products, so the only
Python loops are over the 12 joints and the blocks. The frames, axes and origins come from
:func:`servelib.kinematics.chain_frames`, the forward kinematics that also serves
:func:`servelib.kinematics.forward_kinematics` (column updates for coordinate axes, half-angle
sin/cos); the recipe's Jacobians reuse its per-joint step :func:`~servelib.kinematics.joint_rotation`.
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass

import numpy as np

from servelib.errors import DataFileError, InputError, as_finite_array, check_range
from servelib.kinematics import (BODIES, N_JOINTS, ChainModel, SerialChain, blocks, chain_frames,
                                 check_q, half_angle_sincos, joint_offset, joint_rotation,
                                 load_chain, serial_chain, skew, thread_work, work_array)
from servelib.params import DataFile, load

#: Central-difference step (rad) of the paper path's Jacobians. Not physical: truncation ~eps^2 and
#: round-off ~1e-16/eps both stay below 1e-9 of the torque here (tests/test_dynamics.py).
JACOBIAN_STEP = 1e-6
#: The time step of Sec. 5.1 may be at most this fraction of the trajectory's duration.
MAX_STEP_FRACTION = 0.1
#: Most samples per block of the exact path (blocks share their work arrays; larger blocks spend
#: less on numpy's per-call overhead, smaller ones stay in cache; not a per-sample loop).
CHUNK = 1536
#: Samples per block of the paper path (each needs 27 forward-kinematics evaluations).
PAPER_CHUNK = 256
#: Default time step ``h`` (s) of the paper path: Sec. 5.1's 2 ms (the pipeline passes
#: ``data/pipeline.toml`` ``recipe.time_step``, the same value with its source).
PAPER_TIME_STEP = 0.002

_N_BODIES = len(BODIES)
#: The bodies of an anatomical chain (``data/chains/arm14.toml``) that :meth:`BodyParams.from_data`
#: builds from de Leva's separate upper arm, forearm and hand.
ANATOMICAL_BODIES = ("torso", "clavicle", "upper_arm", "forearm", "hand", "racket")
#: The columns of de Leva's (1996) Table 4 (``data/body.toml``).
SEXES = ("male", "female")
#: de Leva's (1996) trunk segments a chain's torso may be (``data/body.toml`` ``de_leva.<name>``):
#: ``trunk`` = CERV-MIDH (C7 to mid-hip), mapped onto the hip-to-sternal-notch torso as the paper's
#: chain does; ``trunk_supr`` = SUPR-MIDH (suprasternale to mid-hip), whose ends are the torso's.
TRUNKS = ("trunk", "trunk_supr")
#: The trunk of a chain whose file names none (``chain.trunk``): the paper's lumping (``paper12``).
PAPER_TRUNK = "trunk"


def trunk_segment(model: ChainModel) -> str:
    """The de Leva trunk (:data:`TRUNKS`) ``model``'s torso is: its chain file's ``chain.trunk``,
    else :data:`PAPER_TRUNK`."""
    spec = load_chain(model.name)
    return spec.string("chain.trunk", TRUNKS) if "chain.trunk" in spec else PAPER_TRUNK


#: de Leva's (1996) segments a chain's pelvis may be (``data/body.toml`` ``de_leva.<name>``):
#: ``lower_trunk`` = OMPH-MIDH (omphalion to mid-hip).
PELVES = ("lower_trunk",)


def pelvis_segment(model: ChainModel) -> str | None:
    """The de Leva segment (:data:`PELVES`) of ``model``'s first body when its chain file states
    ``chain.pelvis`` (that body is then a pelvis of length ``lengths.pelvis`` below the torso, and
    the torso is the trunk less it), else ``None``."""
    spec = load_chain(model.name)
    return spec.string("chain.pelvis", PELVES) if "chain.pelvis" in spec else None


# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BodyParams:
    """Mass properties of the five bodies of Sec. 5.1, in servelib.kinematics' body frames.

    Attributes
    ----------
    masses : ndarray (5,)
        ``m_k``, kg, in :data:`~servelib.kinematics.BODIES` order.
    com_local : ndarray (5, 3)
        Centre of mass of each body in its own frame, m.
    inertia_local : ndarray (5, 3, 3)
        ``I_k^body``: inertia tensor about the centre of mass, in the body frame, kg m^2.
    g : ndarray (3,)
        Gravitational acceleration in the body (world) frame, m/s^2 (z up: ``(0, 0, -9.81)``).
    subject : str
        The subject the segment data are scaled to.
    """

    masses: np.ndarray
    com_local: np.ndarray
    inertia_local: np.ndarray
    g: np.ndarray
    subject: str = ""

    def __post_init__(self):
        m = as_finite_array("masses", self.masses)
        if m.ndim != 1 or m.size < 1:
            raise InputError(f"masses must have shape (n_bodies,), got {m.shape}")
        nb = m.size
        c = as_finite_array("com_local", self.com_local, (nb, 3))
        inertia = as_finite_array("inertia_local", self.inertia_local, (nb, 3, 3))
        g = as_finite_array("g", self.g, (3,))
        if np.any(m <= 0):
            raise InputError(f"masses must be > 0 kg, got {m}")
        for k, Ik in enumerate(inertia):
            ev = np.linalg.eigvalsh(0.5 * (Ik + Ik.T))
            if not np.allclose(Ik, Ik.T, atol=1e-15) or ev[0] < 0 or ev[0] + ev[1] < ev[2] * (1 - 1e-12):
                raise InputError(f"inertia_local[{k}] must be a symmetric, positive "
                                 f"semi-definite inertia obeying the triangle inequality, eigenvalues {ev}")
        for name, a in (("masses", m), ("com_local", c), ("inertia_local", inertia), ("g", g)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def total_mass(self) -> float:
        """Sum of the five masses, kg."""
        return float(self.masses.sum())

    @classmethod
    def from_data(cls, model: ChainModel, data: DataFile | None = None, *, sex: str = "male",
                  stature: float | None = None, mass: float | None = None) -> "BodyParams":
        """Lump de Leva's (1996) segments and a real racket into the model's bodies.

        ``sex`` (``"male"`` or ``"female"``) picks de Leva's Table 4 column (``de_leva`` or
        ``de_leva_female`` in ``data/body.toml``); ``stature`` (m) and ``mass`` (kg) default to the
        stated subject (``subject.stature``, ``subject.mass``). Segment masses are the table's
        fractions of ``mass``; the shoulder girdle's mass scales with ``mass`` and its radius of
        gyration with ``stature`` (relative to the stated subject). Pass a ``model`` whose lengths
        belong to the same player (:func:`servelib.body.player_model`).

        The bodies are the chain's (``model.bodies``): the paper's five (``paper12``: torso,
        clavicle, arm, hand, racket) or the anatomical six (``arm14``: torso, clavicle,
        upper_arm, forearm, hand, racket). Segment lengths are the model's (``model.lengths``):

        * torso = trunk (:func:`trunk_segment`: ``paper12`` de Leva's CERV-MIDH, its length
          mapped onto the model's hip-to-sternal-notch ``L_torso``; ``arm14`` SUPR-MIDH, whose ends
          are the hip and the sternal notch, on ``L_torso``; CM ``(1 - f) L_torso`` above the hip,
          ``f`` de Leva's fraction from the cranial end) + head/neck (stature-scaled, above ``L_torso``) + the opposite arm (straight,
          hanging from the mirrored shoulder; upper arm + forearm of length ``L_distal`` on
          ``paper12``, ``L_upper_arm + L_forearm`` on ``arm14``, split in de Leva's proportions,
          and the stature-scaled hand) - the shoulder girdle (which is the clavicle body);
        * clavicle = shoulder girdle, a uniform rod of length ``L_clav``;
        * ``paper12``: distal arm = upper arm + forearm straight, ``L_distal`` split in de Leva's
          proportions, combined by the parallel-axis theorem; hand = de Leva's hand
          (stature-scaled WJC-MET3 length);
        * ``arm14``: upper_arm, forearm, hand = de Leva's segments, each along ``-z`` of its frame
          from its proximal joint centre (SJC, EJC, WJC), with the model's ``L_upper_arm``,
          ``L_forearm`` and the stature-scaled hand length: centre of mass at
          ``-f L e_z`` (``f`` de Leva's CM fraction from the proximal end);
        * racket = mass, balance and swingweight of a real frame, moved to its centre of mass.

        Body axes: torso (x transverse, y sagittal, z longitudinal); ``paper12`` arm and hand (x
        longitudinal, y transverse = elbow hinge / thumb line, z sagittal); ``arm14`` upper_arm,
        forearm and hand (z longitudinal, x medio-lateral, y antero-posterior: de Leva's transverse
        radius about x, sagittal radius about y, longitudinal about z); racket (heading =
        ``model.thumb`` longitudinal, face normal = ``model.palm``).
        """
        d = data if data is not None else load("body")
        L = model.lengths
        pelvis = pelvis_segment(model)
        anatomical = tuple(model.bodies) == ANATOMICAL_BODIES or (
            pelvis is not None and tuple(model.bodies) == ("pelvis",) + ANATOMICAL_BODIES)
        if tuple(model.bodies) != BODIES and not anatomical:
            raise InputError(f"model.bodies must be {BODIES} (the paper's), {ANATOMICAL_BODIES} (anatomical) or "
                             f"the anatomical ones after a 'pelvis' (chain.pelvis), got {tuple(model.bodies)}")
        if sex not in SEXES:
            raise InputError(f"sex must be one of {SEXES}, got {sex!r}")
        table = "de_leva" if sex == "male" else "de_leva_female"
        subject_stature = d.number("subject.stature", "m", 1.0, 2.5)
        subject_mass = d.number("subject.mass", "kg", 30.0, 200.0)
        stature = subject_stature if stature is None else check_range("stature", stature, 1.0, 2.5, "m")
        M = subject_mass if mass is None else check_range("mass", mass, 30.0, 200.0, "kg")
        scale = stature / d.number(f"{table}.reference_stature", "m", 1.0, 2.5)

        def seg(name):
            p = f"{table}.{name}."
            radii = d.array(p + "radii", "1", (3,), 0.0, 1.0)
            k2 = np.sort(radii**2)  # principal moments m (k L)^2 of a rigid body: k_a^2 + k_b^2 >= k_c^2
            if k2[0] <= 0 or k2[0] + k2[1] < k2[2] * (1 - 1e-12):
                raise DataFileError(f"{d.path.name}: key '{p}radii' = {radii.tolist()} gives principal moments "
                                    "that are not those of a rigid body (each radius of gyration > 0 and "
                                    "k_a^2 + k_b^2 >= k_c^2 for every pair)")
            return (d.number(p + "mass_fraction", "1", 0.0, 1.0, lo_open=True) * M,
                    d.number(p + "length", "m", 0.0, 1.0, lo_open=True),
                    d.number(p + "com_fraction", "1", 0.0, 1.0), radii)

        def diag(m, length, radii_sag_trans_long, axes):
            # axes: body-frame index of the (sagittal, transverse, longitudinal) axis
            Id = np.zeros(3)
            Id[list(axes)] = m * (np.asarray(radii_sag_trans_long) * length) ** 2
            return np.diag(Id)

        # -- clavicle: shoulder girdle, uniform rod along x ---------------------------------------
        m_sg = d.number("lumping.shoulder_girdle_mass", "kg", 0.0, 5.0, lo_open=True)
        r_sg = d.number("lumping.shoulder_girdle_radius", "m", 0.0, 0.2, lo_open=True)
        if mass is not None:
            m_sg = m_sg * (M / subject_mass)
        if stature is not None:
            r_sg = r_sg * (stature / subject_stature)
        Lc = L["clavicle"]
        c_sg = np.array([0.5 * Lc, 0.0, 0.0])
        I_sg = np.diag([m_sg * r_sg**2, m_sg * Lc**2 / 12, m_sg * Lc**2 / 12])

        # -- torso: trunk + head + opposite arm - shoulder girdle (- the pelvis) --------------------
        # built about the hip; with a pelvis the torso frame is L_pelvis above it and the trunk
        # spans L_pelvis + L_torso
        Lp = L["pelvis"] if pelvis is not None else 0.0
        Lt = L["torso"] + Lp
        parts = []  # (mass, com in torso frame, inertia about own com in torso frame)
        m_tr, _, f_tr, r_tr = seg(trunk_segment(model))  # de Leva's trunk length is replaced by L_torso
        # cranial end (CERV or SUPR) at the sternal-notch height Lt, MIDH at the hip: CM at (1 - f) Lt
        # above the hip
        parts.append((m_tr, np.array([0.0, 0.0, (1.0 - f_tr) * Lt]), diag(m_tr, Lt, r_tr, (1, 0, 2))))
        if d.number("lumping.include_head", "1", 0.0, 1.0) >= 0.5:
            m_h, l_h, f_h, r_h = seg("head")
            lh = l_h * scale
            parts.append((m_h, np.array([0.0, 0.0, Lt + (1.0 - f_h) * lh]), diag(m_h, lh, r_h, (1, 0, 2))))
        u_opp = d.array("lumping.opposite_arm_direction", "1", (3,), -1.0, 1.0)
        if not np.isclose(np.linalg.norm(u_opp), 1.0, atol=1e-12):
            raise DataFileError("body.toml: lumping.opposite_arm_direction must be a unit vector "
                                f"(| |u| - 1 | <= 1e-12), has norm {np.linalg.norm(u_opp):g}")
        arm_length = L["upper_arm"] + L["forearm"] if anatomical else L["distal_arm"]
        m_oa, c_oa, I_oa_axial = _straight_arm(seg, scale_arm=arm_length, hand_scale=scale)
        shoulder_opp = np.array([-Lc, 0.0, Lt])
        R_oa = _arm_frame(u_opp)
        parts.append((m_oa, shoulder_opp + R_oa @ c_oa, R_oa @ I_oa_axial @ R_oa.T))
        # the shoulder girdle (racket side) is inside de Leva's trunk: remove it (negative part:
        # its mass and its central inertia are both taken out)
        parts.append((-m_sg, np.array([0.0, 0.0, Lt]) + c_sg, -I_sg))
        lead = []
        if pelvis is not None:  # de Leva's lower trunk, cranial end at the lumbar joint: out of the trunk
            m_p, _, f_p, r_p = seg(pelvis)
            pelvis_part = (m_p, np.array([0.0, 0.0, (1.0 - f_p) * Lp]), diag(m_p, Lp, r_p, (1, 0, 2)))
            parts.append((-m_p, pelvis_part[1], -pelvis_part[2]))
            lead = [pelvis_part]
        m_torso, c_torso, I_torso = _combine(parts)
        c_torso = c_torso - np.array([0.0, 0.0, Lp])

        if anatomical:
            segments = _anatomical_segments(seg, diag, L, scale)
        else:
            # -- distal arm: upper arm + forearm, straight along x ----------------------------------
            m_ua, l_ua, f_ua, r_ua = seg("upper_arm")
            m_fa, l_fa, f_fa, r_fa = seg("forearm")
            Ld = L["distal_arm"]
            lu, lf = Ld * l_ua / (l_ua + l_fa), Ld * l_fa / (l_ua + l_fa)
            m_arm, c_arm, I_arm = _combine([
                (m_ua, np.array([f_ua * lu, 0.0, 0.0]), diag(m_ua, lu, r_ua, (2, 1, 0))),
                (m_fa, np.array([lu + f_fa * lf, 0.0, 0.0]), diag(m_fa, lf, r_fa, (2, 1, 0)))])

            # -- hand -------------------------------------------------------------------------------
            m_hd, l_hd, f_hd, r_hd = seg("hand")
            lhd = l_hd * scale
            if f_hd * lhd >= L["hand"]:
                raise DataFileError(f"body.toml: the hand's centre of mass ({f_hd * lhd:.3f} m) must lie "
                                    f"between the wrist and the grip (L_hand = {L['hand']} m)")
            c_hand = np.array([f_hd * lhd, 0.0, 0.0])
            I_hand = diag(m_hd, lhd, r_hd, (2, 1, 0))
            segments = [(m_arm, c_arm, I_arm), (m_hd, c_hand, I_hand)]

        # -- racket ----------------------------------------------------------------------------------
        m_r = d.number("racket.mass", "kg", 0.2, 0.5)
        bal = d.number("racket.balance", "m", 0.2, 0.5)
        sw = d.number("racket.swingweight", "kg m^2", 0.01, 0.06)
        x_sw = d.number("racket.swingweight_axis", "m", 0.0, 0.2)
        tw = d.number("racket.twistweight", "kg m^2", 0.0, 0.01, lo_open=True)
        length = d.number("racket.overall_length", "m", 0.5, 0.737)
        grip = d.number("racket.grip_from_butt", "m", 0.0, 0.3)
        if not grip < bal < length or grip + L["racket"] > length:
            raise DataFileError(f"body.toml/kinematics.toml: need grip_from_butt ({grip}) < balance ({bal}) "
                                f"< overall_length ({length}) and grip + lengths.racket ({grip + L['racket']:.3f}) "
                                f"<= overall_length")
        I_swing = sw - m_r * (bal - x_sw) ** 2  # parallel-axis theorem to the centre of mass
        if I_swing <= tw:
            raise DataFileError(f"body.toml: racket swingweight {sw} kg m^2 gives a centroidal {I_swing:.4g} "
                                f"kg m^2, not above the twistweight {tw}")
        t_ax, n_ax = np.asarray(model.thumb, float), np.asarray(model.palm, float)
        w_ax = np.cross(t_ax, n_ax)
        c_rkt = (bal - grip) * t_ax
        I_rkt = tw * np.outer(t_ax, t_ax) + I_swing * np.outer(w_ax, w_ax) + (I_swing + tw) * np.outer(n_ax, n_ax)

        g = d.array("gravity.g", "m/s^2", (3,), -20.0, 20.0)
        masses = np.array([p[0] for p in lead] + [m_torso, m_sg] + [p[0] for p in segments] + [m_r])
        inertia = np.array([p[2] for p in lead] + [I_torso, I_sg] + [p[2] for p in segments] + [I_rkt])
        for k, (m_k, I_k) in enumerate(zip(masses, inertia)):  # the lumped bodies must be rigid bodies
            ev = np.linalg.eigvalsh(0.5 * (I_k + I_k.T))
            if not m_k > 0 or ev[0] <= 0 or ev[0] + ev[1] < ev[2] * (1 - 1e-9):
                raise DataFileError(f"{d.path.name}: the lumped {model.bodies[k]} (mass {m_k:.4g} kg, principal moments "
                                    f"{np.round(ev, 6).tolist()} kg m^2) is not a rigid body: need mass > 0, "
                                    "moments > 0 and each moment <= the sum of the other two")
        return cls(masses=masses, com_local=np.array([p[1] for p in lead] + [c_torso, c_sg] + [p[1] for p in segments]
                                                     + [c_rkt]),
                   inertia_local=inertia, g=g, subject=f"{sex}, {stature:.2f} m, {M:.0f} kg (de Leva 1996)")


def _anatomical_segments(seg, diag, L, scale):
    """``[(mass, com, inertia)]`` of de Leva's upper arm, forearm and hand as separate bodies
    (``arm14``): each along ``-z`` of its own frame from its proximal joint centre, lengths
    ``L_upper_arm``, ``L_forearm`` (the model's) and the stature-scaled hand; radii (sagittal,
    transverse, longitudinal) about the frame's (y, x, z)."""
    out = []
    for name, length in (("upper_arm", L["upper_arm"]), ("forearm", L["forearm"]), ("hand", None)):
        m, l_ref, f, r = seg(name)
        ll = l_ref * scale if length is None else length
        if length is None and f * ll >= L["hand"]:
            raise DataFileError(f"body.toml: the hand's centre of mass ({f * ll:.3f} m) must lie "
                                f"between the wrist and the grip (L_hand = {L['hand']} m)")
        out.append((m, np.array([0.0, 0.0, -f * ll]), diag(m, ll, r, (1, 0, 2))))
    return out


def _straight_arm(seg, scale_arm, hand_scale):
    """Opposite arm (upper arm + forearm + hand) straight along x from the shoulder."""
    m_ua, l_ua, f_ua, r_ua = seg("upper_arm")
    m_fa, l_fa, f_fa, r_fa = seg("forearm")
    m_hd, l_hd, f_hd, r_hd = seg("hand")
    lu, lf = scale_arm * l_ua / (l_ua + l_fa), scale_arm * l_fa / (l_ua + l_fa)
    lh = l_hd * hand_scale
    parts = []
    for m, x0, ll, f, r in ((m_ua, 0.0, lu, f_ua, r_ua), (m_fa, lu, lf, f_fa, r_fa),
                            (m_hd, lu + lf, lh, f_hd, r_hd)):
        parts.append((m, np.array([x0 + f * ll, 0.0, 0.0]),
                      np.diag(m * (np.array([r[2], r[1], r[0]]) * ll) ** 2)))
    return _combine(parts)


def _arm_frame(u):
    """Rotation torso <- hanging arm: columns the arm's longitudinal axis ``u`` (unit, torso frame),
    its transverse (medio-lateral) axis, the torso's x made normal to ``u`` (the torso's y when ``u``
    is along x), and its sagittal (antero-posterior) axis ``u x e_trans``, so that de Leva's
    transverse and sagittal radii act about the torso's medio-lateral and antero-posterior axes."""
    u = np.asarray(u, dtype=float)
    ref = np.eye(3)[0] if abs(u[0]) < 0.9 else np.eye(3)[1]
    e = ref - (ref @ u) * u
    e /= np.linalg.norm(e)
    return np.column_stack([u, e, np.cross(u, e)])


def _combine(parts):
    """Mass, centre of mass and central inertia of rigid parts (parallel-axis theorem)."""
    m = sum(p[0] for p in parts)
    c = sum(p[0] * p[1] for p in parts) / m
    inertia = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        r = ci - c
        inertia += Ii + mi * (r @ r * np.eye(3) - np.outer(r, r))
    return m, c, 0.5 * (inertia + inertia.T)


# --------------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Torques:
    """Generalized joint torques of Sec. 5 (N m), shape ``(N, 12)`` in the paper's joint order.

    Attributes
    ----------
    tau : total torque; ``tau == tau_in + tau_g`` exactly.
    tau_in : inertial part (Sec. 5.3): from ``m_k a_G,k`` and ``I_k alpha_k + omega_k x I_k omega_k``.
    tau_g : gravitational part (Sec. 5.3): ``-sum_k J_v,k^T m_k g``.
    method : ``"exact"`` (:func:`inverse_dynamics`) or ``"paper"`` (:func:`inverse_dynamics_paper`).
    h : time step of the paper's central differences, s (``None`` for the exact path).

    Sign: ``tau_i`` is the generalized force the actuator at joint ``i`` exerts along ``+axis_i``.
    """

    tau: np.ndarray
    tau_in: np.ndarray
    tau_g: np.ndarray
    method: str
    h: float | None = None

    def __post_init__(self):
        for name in ("tau", "tau_in", "tau_g"):
            getattr(self, name).setflags(write=False)


# --------------------------------------------------------------------------------------------------
# Chain constants (cached per model object)
# --------------------------------------------------------------------------------------------------
_CACHE: dict = {}


@dataclass(frozen=True)
class _Chain(SerialChain):
    """servelib.kinematics' :class:`~servelib.kinematics.SerialChain` tables (the forward kinematics)
    plus the sums over the chain of the projection (chain order)."""

    sel_prev: np.ndarray = None     # (n_off + 5, 12): sums giving omega of the frame before each offset / of each body
    tril: np.ndarray = None         # (12, 12) lower-triangular ones (cumulative sum over the chain)
    tril_strict: np.ndarray = None  # (12, 12) strictly lower (sum over the joints before j)
    pivot: np.ndarray = None        # (n_g,): first joint of each group of joints sharing origin and subtree
    grp: np.ndarray = None          # (12,): group of each chain joint
    sub: np.ndarray = None          # (n_g, 5): body k lies in the subtree moved by group g
    prev_sel: np.ndarray = None     # (12 + n_off + 5, 12): [tril_strict; sel_prev]


def _chain(model: ChainModel) -> _Chain:
    key = id(model)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is model:
        return hit[1]
    fk = serial_chain(model)
    jj = np.arange(fk.n)
    tril = (jj[:, None] >= jj[None, :]).astype(float)
    tril_strict = (jj[:, None] > jj[None, :]).astype(float)
    # a new group starts at the root, at a joint with an offset, and after a body frame
    starts = [j for j in jj if j == 0 or np.any(fk.p0[j] != 0.0) or (j - 1) in fk.fb]
    pivot = np.array(starts, int)
    c = _Chain(**{f.name: getattr(fk, f.name) for f in dataclasses.fields(SerialChain)},
               sel_prev=np.concatenate([tril_strict[fk.off], tril[fk.fb]]), tril=tril, tril_strict=tril_strict,
               pivot=pivot, grp=np.searchsorted(pivot, jj, side="right") - 1,
               sub=(pivot[:, None] <= fk.fb[None, :]).astype(float),
               prev_sel=np.concatenate([tril_strict, tril_strict[fk.off], tril[fk.fb]]))
    _CACHE[key] = (weakref.ref(model), c)
    return c


def _cross(a, b, out=None, tmp=None):
    """Cross product over axis 0 (vectors stored component-first, ``(3, ...)``), into ``out``
    (and scratch ``tmp`` shaped like ``a[0]``) if given."""
    a0, a1, a2 = a[0], a[1], a[2]
    b0, b1, b2 = b[0], b[1], b[2]
    shape = np.broadcast(a0, b0).shape
    out = np.empty((3,) + shape) if out is None else out
    tmp = np.empty(shape) if tmp is None else tmp
    np.multiply(a1, b2, out=out[0])
    out[0] -= np.multiply(a2, b1, out=tmp)
    np.multiply(a2, b0, out=out[1])
    out[1] -= np.multiply(a0, b2, out=tmp)
    np.multiply(a0, b1, out=out[2])
    out[2] -= np.multiply(a1, b0, out=tmp)
    return out


def _cross5(a, b, out, tmp):
    """Cross product of vectors stored with 5 rows ``(x, y, z, x, y)`` on axis 0:
    ``a x b = a[1:4] b[2:5] - a[2:5] b[1:4]`` (three numpy calls instead of nine). ``out``, ``tmp``:
    (3, ...)."""
    np.multiply(a[1:4], b[2:5], out=out)
    out -= np.multiply(a[2:5], b[1:4], out=tmp)
    return out


def _vee(S):
    """``vee`` of the skew part of ``S`` stored as ``(3, 3, ...)`` -> ``(3, ...)``."""
    return 0.5 * np.stack([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]])


def _fk_jacobian(ch: _Chain, s0, c0, eps):
    """Central differences of the body frames in ``q``, reusing the unperturbed chain prefix.

    ``s0``, ``c0`` (12, N): sin, cos of the joint angles, chain order. Perturbing chain joint ``p``
    by ``+-eps`` changes only the frames from ``p`` on, so frame ``j`` is evaluated only for the
    variants ``p <= j`` (variant ``2p`` is ``+eps``, ``2p + 1`` is ``-eps``). Returns the central
    frames ``Rall`` (12, 3, 3, N), body origins ``ob`` (3, 5, N) and, per body ``k``, the perturbed
    rotations (3, 3, 2 (fb_k + 1), N) and origins (3, 2 (fb_k + 1), N).
    """
    n = s0.shape[-1]
    Rall, ob, _, _, o = chain_frames(ch, sc=(s0, c0), joints=True, store_all=True)
    nv = 2 * ch.n
    se, ce = np.sin(eps), np.cos(eps)
    sg = ch.sign  # (12, 1)
    buf = np.empty((2, 3, 3, nv, n))
    ov = np.empty((3, nv, n))
    sj = np.empty((nv, n))
    cj = np.empty((nv, n))
    tmp = np.empty((2, 3, nv, n))
    dv = np.empty((3, nv, n))
    body_at = {int(j): k for k, j in enumerate(ch.fb)}
    off = {int(j) for j in ch.off}
    eye = np.eye(3)[:, :, None]
    Rv, Ov = [None] * ch.nb, [None] * ch.nb
    for j in range(ch.n):
        a = 2 * j + 2  # active variants 0..a-1
        prev, cur = buf[(j + 1) % 2], buf[j % 2]
        prev[:, :, 2 * j:a] = (Rall[j - 1] if j else eye)[:, :, None]   # new variants start from the centre
        ov[:, 2 * j:a] = o[:, j][:, None]                                # o_j does not depend on q_j
        if j in off and j > 0:  # variants p < j move o_j through R_{j-1}
            joint_offset(ch.p0[j], prev[:, :, :2 * j], dv[:, :2 * j])
            ov[:, :2 * j] += dv[:, :2 * j]
        sj[:2 * j], cj[:2 * j] = s0[j] * sg[j], c0[j]
        sj[2 * j], cj[2 * j] = (s0[j] * ce + c0[j] * se) * sg[j], c0[j] * ce - s0[j] * se
        sj[2 * j + 1], cj[2 * j + 1] = (s0[j] * ce - c0[j] * se) * sg[j], c0[j] * ce + s0[j] * se
        joint_rotation(ch, j, prev[:, :, :a], cj[:a], sj[:a], cur[:, :, :a], tmp[:, :, :a])
        if j in body_at:
            Rv[body_at[j]], Ov[body_at[j]] = cur[:, :, :a].copy(), ov[:, :a].copy()
    return Rall, ob, Rv, Ov


def _body_consts(body: BodyParams):
    return (body.masses[None, :, None], body.com_local, body.inertia_local, body.g[:, None, None])


def _exact_block(ch, body_c, qc, qdc, qddc, work=None, a_root=None):
    """(2, 12, N) chain-ordered [tau_in, tau_g] for one block of samples (exact path).

    ``work``: dict of work arrays kept by the caller across blocks of one call
    (:func:`servelib.kinematics.work_array`): every block writes into the same, already-mapped
    memory instead of allocating (and page-faulting) fresh temporaries; the result lives there too.
    ``a_root``: (3, N) world acceleration of the root (m/s^2) or ``None``; it adds
    ``n_j . (sum_k m_k (G_k - o_j)) x a_root`` to ``tau_in``: the gravity term with ``-g``
    replaced by ``a_root`` (every body's centre of mass accelerates by ``a_root`` more).
    """
    m, c_loc, I_loc, g = body_c
    Rb, ob, d, axis, o = chain_frames(ch, qc, work=work)  # Rb (5, 3col, 3row, N)
    n = qc.shape[-1]
    J, nb, n_off, ng = ch.n, ch.nb, len(ch.off), len(ch.pivot)
    nd = n_off + nb
    m_sub = (ch.sub @ m[0, :, 0])[:, None]                 # (n_g, 1) mass moved by each group

    def buf(name, *shape):
        return work_array(work, "ex." + name, shape + (n,))

    # Vectors that enter cross products are stored with 5 rows (x, y, z, x, y): see _cross5.
    # X = A x B: omega_{j-1} x n_j qd_j and omega x D
    A, B = buf("A", 5, J + nd), buf("B", 5, J + nd)
    np.multiply(axis, qdc, out=B[:3, :J])                  # u_j = n_j qd_j
    B[:3, J:J + n_off] = d                                 # D = [joint offsets, COM offsets]
    cW = np.einsum("klrn,kl->rkn", Rb, c_loc, out=B[:3, J + n_off:])  # COM offsets in the world
    B[3:] = B[:2]
    np.matmul(ch.prev_sel, B[:, :J], out=A)                # omega_{j-1}; omega before each offset, of each body
    X = _cross5(A, B, out=buf("X", 3, J + nd), tmp=buf("tmp", 3, J + nd))
    Wsel, D, wD = A[:3, J:], B[:3, J:], X[:, J:]
    ad = np.multiply(axis, qddc, out=buf("ad", 3, J))
    ad += X[:, :J]                                         # alpha_j - alpha_{j-1}
    # Y = A2 x B2: alpha x D, omega x (omega x D), omega_b x I omega_b
    A2, B2 = buf("A2", 5, 2 * nd + nb), buf("B2", 5, 2 * nd + nb)
    Asel = np.matmul(ch.sel_prev, ad, out=A2[:3, :nd])     # alpha before each offset, of each body
    A2[:3, nd:2 * nd] = Wsel
    # Newton-Euler moment in body axes: N_b = I alpha_b + omega_b x I omega_b, then N = R N_b
    WA = buf("WA", 3, 2, nb)
    WA[:, 0], WA[:, 1] = Wsel[:, n_off:], Asel[:, n_off:]
    Xb = np.einsum("klrn,rxkn->lxkn", Rb, WA, out=buf("Xb", 3, 2, nb))
    IXb = np.einsum("klm,mxkn->lxkn", I_loc, Xb, out=buf("IXb", 3, 2, nb))
    A2[:3, 2 * nd:] = Xb[:, 0]
    B2[:3, :nd], B2[:3, nd:2 * nd], B2[:3, 2 * nd:] = D, wD, IXb[:, 0]
    A2[3:], B2[3:] = A2[:2], B2[:2]
    Y = _cross5(A2, B2, out=buf("Y", 3, 2 * nd + nb), tmp=buf("tmp2", 3, 2 * nd + nb))
    acc = np.add(Y[:, :nd], Y[:, nd:2 * nd], out=buf("acc", 3, nd))
    aG = np.matmul(ch.body_off, acc[:, :n_off], out=buf("aG", 3, nb))
    aG += acc[:, n_off:]
    Nb = np.add(IXb[:, 1], Y[:, 2 * nd:], out=buf("Nb", 3, nb))
    # per body, rows of Wb: moment about the world origin G x F + N (3), force F = m a_G (5 rows),
    # m G (3, for gravity)
    G = buf("G", 5, nb)
    np.add(ob, cW, out=G[:3])
    G[3:] = G[:2]
    Wb = buf("Wb", 11, nb)
    np.multiply(m, aG, out=Wb[3:6])
    Wb[6:8] = Wb[3:5]
    _cross5(G, Wb[3:8], out=Wb[:3], tmp=buf("tmp3", 3, nb))
    Wb[:3] += np.einsum("klrn,lkn->rkn", Rb, Nb, out=buf("RN", 3, nb))
    np.multiply(m, G[:3], out=Wb[8:])
    Wg = np.matmul(ch.sub, Wb, out=buf("Wg", 11, ng))      # summed over the subtree of each group
    # moments about each group's origin o_g (its joints' common origin):
    #   inertial  M - o_g x F;  gravity  sum m_k (G_k - o_g) x (-g) = (sum m G - m_sub o_g) x (-g)
    P, Q = buf("P", 5, 2 * ng), buf("Q", 5, 2 * ng)
    P[:3, :ng] = o[:, ch.pivot]
    np.multiply(m_sub, P[:3, :ng], out=P[:3, ng:])
    np.subtract(Wg[8:], P[:3, ng:], out=P[:3, ng:])
    P[3:] = P[:2]
    Q[:, :ng], Q[:, ng:] = Wg[3:8], -g[[0, 1, 2, 0, 1]]
    PQ = _cross5(P, Q, out=buf("PQ", 3, 2 * ng), tmp=buf("tmp4", 3, 2 * ng))
    Mo = buf("Mo", 3, 2, ng)
    np.subtract(Wg[:3], PQ[:, :ng], out=Mo[:, 0])
    Mo[:, 1] = PQ[:, ng:]
    # tau_j = n_j . (moment of the distal bodies' wrench about o_j)   (Eq. projection)
    tau = np.einsum("cjn,cxjn->xjn", axis, Mo[:, :, ch.grp], out=buf("tau", 2, J))
    if a_root is not None:  # the root's acceleration: sum m_k (G_k - o_g) x a_root, as gravity
        Qr = buf("Qr", 5, 1)
        Qr[:3, 0] = a_root
        Qr[3:] = Qr[:2]
        PQr = _cross5(P[:, ng:], Qr, out=buf("PQr", 3, ng), tmp=buf("tmp5", 3, ng))
        tau[0] += np.einsum("cjn,cjn->jn", axis, PQr[:, ch.grp])
    return tau


def _check_joint_array(name, x, nj=N_JOINTS):
    x = as_finite_array(name, x)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[-1] != nj:
        raise InputError(f"{name} must have shape (N, {nj}) or ({nj},), got {x.shape}")
    return x


def _check_body(body, model=None):
    if not isinstance(body, BodyParams):
        raise InputError(f"body must be a BodyParams, got {type(body).__name__}")
    if model is not None and len(body.masses) != len(model.bodies):
        raise InputError(f"body has {len(body.masses)} bodies but the chain {model.name!r} has "
                         f"{len(model.bodies)} ({', '.join(model.bodies)})")


def _result(tx, method, h=None):
    """(2, 12, N) paper-ordered [tau_in, tau_g] -> Torques with (N, 12)."""
    out = tx.transpose(0, 2, 1)
    tau_in, tau_g = np.ascontiguousarray(out[0]), np.ascontiguousarray(out[1])
    return Torques(tau=tau_in + tau_g, tau_in=tau_in, tau_g=tau_g, method=method, h=h)


def inverse_dynamics(model: ChainModel, body: BodyParams, q, qd, qdd, a_root=None) -> Torques:
    """Joint torques of Sec. 5 with exact kinematics (virtual-power projection, Eq. projection).

    Parameters
    ----------
    model : ChainModel
        The chain (Sec. 2; ``paper12`` has 12 joints and five bodies).
    body : BodyParams
        Masses, centres of mass and inertias of the chain's bodies (Sec. 5.1) and ``g``.
    q, qd, qdd : array_like (N, n_joints) or (n_joints,)
        Joint angles (rad), velocities (rad/s) and accelerations (rad/s^2), joint-number order
        (the paper's on ``paper12``).
    a_root : array_like (N, 3) or (3,), optional
        World (body-frame) acceleration of the chain's root, the hip, m/s^2: a prescribed
        translation of the hip (e.g. a vertical hip drive), which does not rotate the chain. Every
        centre of mass accelerates by ``a_root`` more, so ``tau_in`` gains
        ``n_i . sum_k (G_k - o_i) x m_k a_root``: the gravity term with ``g`` replaced by
        ``-a_root`` (``tau_g`` stays pure gravity). ``None`` (default): the hip stands still.

    Returns
    -------
    Torques
        ``tau``, ``tau_in``, ``tau_g`` (N, 12) in N m, paper order; ``tau_i`` is the generalized
        force the actuator at joint ``i`` exerts along ``+axis_i`` (``tau . qd`` = power into the
        chain). ``method = "exact"``.

    Notes
    -----
    Body angular velocities and accelerations come from the forward recursion over the serial chain
    (``axis_i``-dot = ``omega_parent x axis_i``), centre-of-mass accelerations from
    ``a_G = a_o + alpha x r + omega x (omega x r)``; the projection onto the joints uses the analytic
    Jacobian columns ``n_i`` and ``n_i x (G_k - o_i)`` (Eqs. 11, 12), summed over the distal bodies
    first: ``tau_i = n_i . sum_k [(G_k - o_i) x F_k + N_k]``, the moment about ``o_i`` of the wrench
    on the subtree, computed once per group of joints sharing origin and subtree (the five
    bodies' groups here). Vectorised over samples (processed in blocks of at most :data:`CHUNK`,
    which share their work arrays with later calls in the same thread); the only Python loop is
    over the 12 joints.
    """
    _check_body(body, model)
    q, qd, qdd = (_check_joint_array(nm, x, model.n_joints) for nm, x in (("q", q), ("qd", qd), ("qdd", qdd)))
    if not q.shape == qd.shape == qdd.shape:
        raise InputError(f"q, qd and qdd must have the same shape, got {q.shape}, {qd.shape}, {qdd.shape}")
    ch = _chain(model)
    bc = _body_consts(body)
    n = q.shape[0]
    if a_root is not None:
        a_root = as_finite_array("a_root", a_root)
        if a_root.shape not in ((3,), (n, 3)):
            raise InputError(f"a_root must have shape ({n}, 3) or (3,) (root acceleration, m/s^2), got {a_root.shape}")
        a_root = np.ascontiguousarray(np.broadcast_to(a_root, (n, 3)).T)
    tau_in, tau_g = np.empty((n, ch.n)), np.empty((n, ch.n))
    work, starts = thread_work("inverse_dynamics"), blocks(n, CHUNK)  # work arrays shared by the blocks
    for a in starts:  # chain-ordered, samples last, one block at a time
        b = min(n, a + starts.step)
        qc, qdc, qddc = (x[a:b].T[ch.to_chain] for x in (q, qd, qdd))
        tx = _exact_block(ch, bc, qc, qdc, qddc, work, None if a_root is None else a_root[:, a:b])
        tau_in[a:b] = tx[0, ch.to_paper].T
        tau_g[a:b] = tx[1, ch.to_paper].T
    return Torques(tau=tau_in + tau_g, tau_in=tau_in, tau_g=tau_g, method="exact")


def inverse_dynamics_paper(model: ChainModel, body: BodyParams, q_of_t, t, h: float = PAPER_TIME_STEP,
                           eps: float = JACOBIAN_STEP, a_root=None) -> Torques:
    """Joint torques by the paper's recipe (Secs. 5.1-5.3): finite differences in time and in ``q``.

    Parameters
    ----------
    model, body : ChainModel, BodyParams
    q_of_t : callable
        ``t -> q``: maps times (s, shape (M,)) to joint angles (rad, (M, 12), paper order); it is
        evaluated at ``t`` and at ``t +- h``, also beyond the trajectory's ends (e.g.
        ``servelib.trajectory.evaluate`` or a polynomial).
    t : array_like (N,)
        Sample times, s; at least two, spanning ``T = max(t) - min(t) > 0``.
    h : float
        Central-difference step in time, s; ``0 < h <= T / 10`` (Sec. 5.1 uses 2 ms).
    eps : float
        Central-difference step of the Jacobians in ``q``, rad, in ``(0, 1e-2]``.
    a_root : array_like (N, 3) or (3,), optional
        Prescribed world acceleration of the root (hip) at ``t``, m/s^2, as in
        :func:`inverse_dynamics`: added to every centre-of-mass acceleration of ``tau_in``.

    Returns
    -------
    Torques
        As :func:`inverse_dynamics`, ``method = "paper"``, with ``h``.

    Notes
    -----
    ``a_G,k = (G(t+h) - 2 G(t) + G(t-h)) / h^2``, ``omega_k = vee((R+ - R-) R^T) / (2h)``,
    ``alpha_k = vee((R+ - 2R + R-) R^T) / h^2`` (skew part; Sec. 5.1);
    ``J_v,k`` columns ``(G(q + eps e_i) - G(q - eps e_i)) / (2 eps)`` and ``J_w,k`` columns
    ``vee((R(q + eps e_i) - R(q - eps e_i)) R^T) / (2 eps)`` (Sec. 5.2). The error is O(h^2).
    """
    _check_body(body, model)
    NJ = model.n_joints
    if not callable(q_of_t):
        raise InputError(f"q_of_t must be a callable t -> q, got {type(q_of_t).__name__}")
    t = as_finite_array("t", t)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"t must be a 1-D array of at least 2 sample times (s), got shape {t.shape}")
    T = float(t.max() - t.min())
    if T <= 0:
        raise InputError("t must span a positive duration T = max(t) - min(t)")
    h = check_range("h", h, 0.0, MAX_STEP_FRACTION * T, "s", lo_open=True)
    eps = check_range("eps", eps, 0.0, 1e-2, "rad", lo_open=True)
    n = t.size
    tt = np.concatenate([t - h, t, t + h])
    try:
        q3 = np.asarray(q_of_t(tt), dtype=float)
    except InputError:
        raise
    except Exception as exc:  # any failure of the caller's q_of_t: report which input failed
        raise InputError(f"q_of_t failed on times t +- h: {exc}") from exc
    if q3.shape != (3 * n, NJ):
        raise InputError(f"q_of_t(t) must return shape (len(t), {NJ}) (rad), got {q3.shape} for {3 * n} times")
    if not np.all(np.isfinite(q3)):
        raise InputError("q_of_t returned non-finite joint angles")
    ch = _chain(model)
    bc = _body_consts(body)
    q3 = q3.reshape(3, n, NJ)
    tx = np.empty((2, NJ, n))
    if a_root is not None:
        a_root = as_finite_array("a_root", a_root)
        if a_root.shape not in ((3,), (n, 3)):
            raise InputError(f"a_root must have shape ({n}, 3) or (3,) (root acceleration, m/s^2), got {a_root.shape}")
        a_root = np.ascontiguousarray(np.broadcast_to(a_root, (n, 3)).T)
    blk = PAPER_CHUNK
    for a in range(0, n, blk):
        b = min(n, a + blk)
        tx[:, :, a:b] = _paper_block(ch, bc, q3[:, a:b], h, eps, None if a_root is None else a_root[:, a:b])
    return _result(tx, "paper", h)


def _paper_block(ch, body_c, q3, h, eps, a_root=None):
    """(2, 12, N) PAPER-ordered [tau_in, tau_g] by the recipe of Secs. 5.1-5.2, one block.

    ``q3`` (3, N, 12): q(t - h), q(t), q(t + h), paper order.
    """
    m, c_loc, I_loc, g = body_c
    n = q3.shape[1]
    S, C = half_angle_sincos(q3.transpose(2, 0, 1)[ch.to_chain])      # (12, 3, N), chain order
    # forward kinematics at t - h and t + h (time differences, Sec. 5.1)
    Rpm, opm, _, _, _ = chain_frames(ch, sc=(S[:, 0::2].reshape(ch.n, -1), C[:, 0::2].reshape(ch.n, -1)),
                                     joints=False)
    Rpm = Rpm.reshape(ch.nb, 3, 3, 2, n)
    Gpm = (opm + np.einsum("klrn,kl->rkn", Rpm.reshape(ch.nb, 3, 3, -1), c_loc)).reshape(3, ch.nb, 2, n)
    # at t, and +-eps in each joint (Jacobians by central differences, Sec. 5.2)
    Rall, ob, Rv, Ov = _fk_jacobian(ch, np.ascontiguousarray(S[:, 1]), np.ascontiguousarray(C[:, 1]), eps)
    R = Rall[ch.fb]                                                      # (5, 3col, 3row, N)
    G = ob + np.einsum("klrn,kl->rkn", R, c_loc)
    Rm, Rp = Rpm[..., 0, :], Rpm[..., 1, :]
    aG = (Gpm[:, :, 1] - 2.0 * G + Gpm[:, :, 0]) / h**2                 # Sec. 5.1
    if a_root is not None:                                              # the hip's own acceleration
        aG = aG + a_root[:, None, :]
    # X R^T with X, R in columns: (X R^T)_ij = sum_l X[l, i] R[l, j]
    om = _vee(np.einsum("klin,kljn->ijkn", Rp - Rm, R)) / (2.0 * h)
    al = _vee(np.einsum("klin,kljn->ijkn", Rp - 2.0 * R + Rm, R)) / h**2
    Jv = np.zeros((3, ch.nb, ch.n, n))                           # chain-ordered columns
    Jw = np.zeros((3, ch.nb, ch.n, n))
    for k, j in enumerate(ch.fb):
        Gv = Ov[k] + np.einsum("lrvn,l->rvn", Rv[k], c_loc[k])
        Jv[:, k, :j + 1] = (Gv[:, 0::2] - Gv[:, 1::2]) / (2.0 * eps)
        dR = Rv[k][:, :, 0::2] - Rv[k][:, :, 1::2]
        Jw[:, k, :j + 1] = _vee(np.einsum("livn,ljn->ijvn", dR, R[k])) / (2.0 * eps)
    Jv, Jw = Jv[:, :, ch.to_paper], Jw[:, :, ch.to_paper]
    Iw = np.einsum("klin,klm,kmjn->ijkn", R, I_loc, R, optimize=["einsum_path", (0, 1), (0, 1)])
    N_in = np.einsum("ijkn,jkn->ikn", Iw, al) + _cross(om, np.einsum("ijkn,jkn->ikn", Iw, om))
    F_in = m * aG                                                       # Sec. 5.1, without -m g
    F_g = -m * g                                                        # (3, 5, 1)
    tau_in = np.einsum("ckin,ckn->in", Jv, F_in) + np.einsum("ckin,ckn->in", Jw, N_in)
    tau_g = np.einsum("ckin,ckn->in", Jv, np.broadcast_to(F_g, F_in.shape))
    return np.stack([tau_in, tau_g])


# --------------------------------------------------------------------------------------------------
# Energy, power balance, mass matrix and the per-body split of the torques
# --------------------------------------------------------------------------------------------------
#: Weights of the 6th-order central difference of the first derivative (offsets -3..3, step dt).
_D1_STENCIL = {-3: -1.0 / 60, -2: 9.0 / 60, -1: -45.0 / 60, 1: 45.0 / 60, 2: -9.0 / 60, 3: 1.0 / 60}


def _energy_terms(model: ChainModel, body: BodyParams, q, qd=None):
    """Per-body centre-of-mass positions, velocities and world angular velocities (batched)."""
    from servelib import kinematics as kin  # the module's own public FK and Jacobians (Eqs. 10-12)

    st = kin.forward_kinematics(model, q)
    G = np.stack([kin.body_point_W(st, name, body.com_local[k], model.bodies) for k, name in enumerate(model.bodies)], axis=-2)
    if qd is None:
        return st, G, None, None
    v = np.stack([np.einsum("...ij,...j->...i", kin.point_jacobian(model, st, name, G[..., k, :]), qd)
                  for k, name in enumerate(model.bodies)], axis=-2)
    w = np.stack([np.einsum("...ij,...j->...i", kin.rotational_jacobian(model, st, name), qd)
                  for name in model.bodies], axis=-2)
    return st, G, v, w


def kinetic_energy(model: ChainModel, body: BodyParams, q, qd) -> np.ndarray:
    """Kinetic energy of the five bodies, ``sum_k (m_k |v_G,k|^2 + omega_k . I_k omega_k) / 2``, J.

    Parameters
    ----------
    model, body : ChainModel, BodyParams
    q, qd : array_like (N, 12) or (12,)
        Joint angles (rad) and rates (rad/s), paper order.

    Returns
    -------
    ndarray (N,)
        ``T`` in J. ``v_G,k = J_v,k qd`` and ``omega_k = J_w,k qd`` from the analytic Jacobians of
        :mod:`servelib.kinematics` (Eqs. 11, 12); ``I_k = R_k I_k^body R_k^T`` in the world frame
        (Eq. 28, Sec. 5.1). Equals ``qd . M(q) qd / 2`` (:func:`mass_matrix`).
    """
    _check_body(body, model)
    q, qd = (_check_joint_array(nm, x, model.n_joints) for nm, x in (("q", q), ("qd", qd)))
    if q.shape != qd.shape:
        raise InputError(f"q and qd must have the same shape, got {q.shape}, {qd.shape}")
    st, _, v, w = _energy_terms(model, body, q, qd)
    wb = np.einsum("nkji,nkj->nki", st.R_body, w)          # omega in body axes: R^T omega
    rot = np.einsum("nki,kij,nkj->n", wb, body.inertia_local, wb)
    return 0.5 * (np.einsum("k,nki,nki->n", body.masses, v, v) + rot)


def potential_energy(model: ChainModel, body: BodyParams, q) -> np.ndarray:
    """Gravitational potential energy ``V = -sum_k m_k g . G_k`` (J), zero at the body-frame origin.

    ``G_k`` is the centre of mass of body ``k`` in the body (world) frame (m) and ``g`` is
    ``body.g`` (m/s^2, z up), so ``V = sum_k m_k |g| z_k`` for ``g = (0, 0, -|g|)``. Returns ``(N,)``.
    """
    _check_body(body, model)
    q = _check_joint_array("q", q, model.n_joints)
    _, G, _, _ = _energy_terms(model, body, q)
    return -np.einsum("k,nki,i->n", body.masses, G, body.g)


def mechanical_energy(model: ChainModel, body: BodyParams, q, qd) -> np.ndarray:
    """``E = T + V`` (:func:`kinetic_energy` + :func:`potential_energy`), J, shape (N,)."""
    return kinetic_energy(model, body, q, qd) + potential_energy(model, body, q)


@dataclass(frozen=True)
class PowerBalance:
    """Power balance of a swing: ``tau . qd`` against ``dE/dt`` (Sec. 5.2's virtual power, in time).

    Attributes
    ----------
    power : ndarray (N,)
        ``tau . qd``, W: the power the joint torques deliver to the chain.
    dE_dt : ndarray (N,)
        Rate of the mechanical energy ``E = T + V``, W, by the 6th-order central difference of
        ``E(t)`` with step ``dt``.
    dt : float
        Time step of the difference, s.
    relative_error : float
        ``max |power - dE_dt| / max |power|`` (1).
    """

    power: np.ndarray
    dE_dt: np.ndarray
    dt: float
    relative_error: float


def power_balance(model: ChainModel, body: BodyParams, trajectory, t, tau, dt: float = 5e-4) -> PowerBalance:
    """Check joint torques against the energy they must supply: ``tau . qd = dE/dt``.

    For a chain with ideal joints and gravity the only external power source, the torques that
    produce the motion satisfy ``tau . qd = d(T + V)/dt`` at every instant (power form of the
    virtual-power projection, Eq. 29). The energy is evaluated independently of the torque code
    (:func:`mechanical_energy`, from the kinematic Jacobians) at ``t + k dt``, ``k = -3..3``, and
    differentiated by a 6th-order central difference (error ~dt^6).

    Parameters
    ----------
    model, body : ChainModel, BodyParams
    trajectory : callable
        ``t -> (q, qd)`` (rad, rad/s; each (M, 12)), evaluated at ``t`` and ``t +- k dt``, e.g.
        ``lambda tt: servelib.trajectory.evaluate(traj, tt)[:2]``.
    t : array_like (N,)
        Sample times, s.
    tau : array_like (N, 12)
        Joint torques at ``t`` (N m), e.g. :func:`inverse_dynamics` ``.tau``.
    dt : float
        Difference step, s, in ``(0, 0.01]``.
    """
    _check_body(body, model)
    if not callable(trajectory):
        raise InputError(f"trajectory must be a callable t -> (q, qd), got {type(trajectory).__name__}")
    t = as_finite_array("t", t)
    if t.ndim != 1 or t.size < 1:
        raise InputError(f"t must be a non-empty 1-D array of times (s), got shape {t.shape}")
    tau = _check_joint_array("tau", tau, model.n_joints)
    if tau.shape != (t.size, model.n_joints):
        raise InputError(f"tau must have shape ({t.size}, {model.n_joints}) (one row per time), got {tau.shape}")
    dt = check_range("dt", dt, 0.0, 0.01, "s", lo_open=True)
    q, qd = (np.asarray(x, float) for x in trajectory(t))
    dE = np.zeros(t.size)
    for k, wk in _D1_STENCIL.items():
        dE += wk * mechanical_energy(model, body, *trajectory(t + k * dt))
    dE /= dt
    power = np.einsum("ni,ni->n", tau, _check_joint_array("qd", qd, model.n_joints))
    err = float(np.abs(power - dE).max() / max(np.abs(power).max(), np.finfo(float).tiny))
    return PowerBalance(power, dE, float(dt), err)


def _frames(model: ChainModel, q):
    """World axes ``n`` (N, 12, 3), joint points ``o`` (N, 12, 3) (chain order), body rotations
    (N, 5, 3, 3) and origins (N, 5, 3) of joint angles ``q`` (N, 12), paper order."""
    ch = serial_chain(model)
    Rb, ob, _, axis, o = chain_frames(ch, np.ascontiguousarray(q.T[ch.to_chain]), joints=True)
    return ch, axis.transpose(2, 1, 0), o.transpose(2, 1, 0), Rb.transpose(3, 0, 2, 1), ob.transpose(2, 1, 0)


def _spatial_inertias(body: BodyParams, R, ob):
    """Spatial inertias about the world origin (N, 5, 6, 6) and world centres of mass (N, 5, 3)."""
    m = body.masses
    c = ob + np.einsum("nkrl,kl->nkr", R, body.com_local)
    Ic = np.einsum("nkil,klm,nkjm->nkij", R, body.inertia_local, R)
    C = skew(c)
    out = np.empty(c.shape[:2] + (6, 6))
    out[..., :3, :3] = Ic - m[:, None, None] * (C @ C)
    out[..., :3, 3:] = m[:, None, None] * C
    out[..., 3:, :3] = -m[:, None, None] * C
    out[..., 3:, 3:] = m[:, None, None] * np.eye(3)
    return out, c


def mass_matrix(model: ChainModel, body: BodyParams, q) -> np.ndarray:
    """Joint-space inertia matrix ``M(q)`` (..., 12, 12), kg m^2, paper order, by the
    composite-rigid-body algorithm (Featherstone 2008, *Rigid Body Dynamics Algorithms*, Sec. 6.2,
    Table 6.2) in ground coordinates.

    Spatial vectors ``[angular; linear]`` about the world origin: joint ``j``'s motion subspace
    ``s_j = [n_j; o_j x n_j]`` (``n_j`` its unit axis, ``o_j`` a point on it); body ``k``'s
    spatial inertia ``I_O = [[I_c + m [c]x [c]x^T, m [c]x], [m [c]x^T, m 1]]`` (``c`` its centre
    of mass, ``I_c`` its inertia about ``c``, both in the world frame); the composite inertia of
    joint ``j`` sums the bodies it moves; ``M_ij = s_i^T I^c_j s_j`` for ``i`` at or before ``j``.

    ``q``: joint angles (..., 12), rad. ``M`` is symmetric positive definite away from the
    chain's singular postures; ``qd^T M qd / 2`` is the kinetic energy (J) at rates ``qd``.
    """
    _check_body(body, model)
    NJ = model.n_joints
    q = check_q(q, n=NJ)
    batch = q.shape[:-1]
    Q = q.reshape(-1, NJ)
    ch, n, o, R, ob = _frames(model, Q)
    S = np.concatenate([n, np.cross(o, n)], -1)                     # (N, 12, 6): s_j = [n_j; o_j x n_j]
    IO, _ = _spatial_inertias(body, R, ob)
    moved = (np.arange(NJ)[:, None] <= ch.fb[None, :]).astype(float)  # (n_joints, n_bodies): j moves k
    Icomp = np.einsum("jk,nkab->njab", moved, IO)                   # composite inertia of joint j
    F = np.einsum("njab,njb->nja", Icomp, S)                        # F_j = I^c_j s_j
    Mc = np.einsum("nia,nja->nij", S, F)                            # s_i^T I^c_j s_j, valid for i <= j
    Mc = np.triu(Mc) + np.swapaxes(np.triu(Mc, 1), -1, -2)
    P = ch.to_paper
    return Mc[:, P[:, None], P[None, :]].reshape(batch + (NJ, NJ))


def body_torque_split(model: ChainModel, body: BodyParams, q, qd, qdd, a_root=None) -> dict:
    """The joint torques split by the body whose motion and weight they carry (Eq. 29's sum over k).

    The projection ``tau = sum_k [J_v,k^T F_k + J_w,k^T N_k]`` (Eq. 29) is a sum of one term per
    body, and body ``k``'s term is proportional to its mass and inertia scaled together
    (``F_k = m_k (a_G,k - g)``, ``N_k`` linear in ``I_k``; Eqs. 26-27). Scaling every body but ``k``
    by ``eps`` gives ``tau(eps) = C_k + eps (tau - C_k)``, hence ``C_k = (tau(eps) - eps tau) / (1 - eps)``
    exactly (to rounding), from two :func:`inverse_dynamics` calls per body.

    Parameters
    ----------
    model, body : ChainModel, BodyParams
    q, qd, qdd : array_like (N, n_joints) or (n_joints,)
        Joint angles (rad), rates (rad/s) and accelerations (rad/s^2), joint-number order.
    a_root : array_like (N, 3) or (3,), optional
        The hip's prescribed world acceleration, m/s^2 (:func:`inverse_dynamics`).

    Returns
    -------
    dict
        ``body name -> Torques`` (N m, (N, n_joints)), in ``model.bodies`` order; the
        ``tau`` (and ``tau_in``, ``tau_g``) sum to :func:`inverse_dynamics`' to rounding. Body
        ``k`` contributes only to the joints that move it (zero on the joints distal to it).
    """
    _check_body(body, model)
    eps = 1e-3
    total = inverse_dynamics(model, body, q, qd, qdd, a_root)
    out = {}
    for k, name in enumerate(model.bodies):
        sc = np.full(len(model.bodies), eps)
        sc[k] = 1.0
        bk = dataclasses.replace(body, masses=body.masses * sc, inertia_local=body.inertia_local * sc[:, None, None])
        part = inverse_dynamics(model, bk, q, qd, qdd, a_root)
        tau_in, tau_g = ((getattr(part, a) - eps * getattr(total, a)) / (1.0 - eps) for a in ("tau_in", "tau_g"))
        out[name] = Torques(tau=tau_in + tau_g, tau_in=tau_in, tau_g=tau_g, method=total.method)
    return out
