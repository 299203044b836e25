"""A player other than the stated subject: de Leva (1996) scaling, handedness, contact point
(floor 3, beside :mod:`servelib.dynamics`).

* :class:`Player`: stature (m), body mass (kg), sex (de Leva's Table 4 column) and hand;
* :func:`length_factors` / :func:`player_model`: the 12-DOF chain's lengths for the player: the
  stated subject's lengths (``data/kinematics.toml``, a 1.85 m male) times ``H / H_subject`` and,
  for a woman, the ratio of de Leva's female to male segment length per unit stature (the chain's
  trunk for the torso, CERV-MIDH on ``paper12`` and SUPR-MIDH on ``arm14``; upper arm + forearm
  for the lumped distal arm; hand); the clavicle and the hip height
  scale with stature only; the racket is equipment and keeps its length;
* :func:`player_body`: the five bodies' masses, centres of mass and inertias (masses proportional to
  body mass through de Leva's fractions, inertias ``m (k L)^2``;
  :meth:`servelib.dynamics.BodyParams.from_data`);
* :func:`scale_chain` / :func:`scale_body`: plain dimensional scaling of every length by ``k`` and
  every mass by ``m`` (inertias by ``m k^2``), the reference for the dimensional-analysis check;
* :func:`contact_point`: the contact (impact) point a player of stature ``H`` reaches, from the
  one relation in ``data/aero.toml`` (``physics.contact_height_per_stature``);
* handedness (:data:`MIRROR`, :func:`mirror_chain`, :func:`mirror_body`, :data:`MIRROR_SIGNS`).

Handedness. The paper's frame has ``x`` toward the server's DOMINANT side (Sec. 2.1), and servelib
keeps that meaning for every player: the chain is the same right-handed-looking chain for a
left-hander, and it is the COURT that is mirrored (``x -> -x``: a left-hander's deuce court is a
right-hander's ad court). A left-hander's posture, angles and torques are therefore those of the
chain in this frame; seen in the fixed court frame (``x`` to the right of a server facing the net)
the left-hander is the mirror image ``S = diag(-1, 1, 1)`` of it. Written with the right-hander's
local joint axes in that fixed frame (:func:`mirror_chain`), the mirrored chain has the same
angles on the joints about a local ``x`` axis (theta_2, theta_6, theta_8, which commute with
``S``) and opposite angles on all the others (theta_1, theta_3, theta_4, theta_5, theta_7, theta_9,
theta_10, theta_11, theta_12, about local ``y`` or ``z`` axes), and so do its torques
(:data:`MIRROR_SIGNS`; tests/test_serve.py checks positions and torques to 1e-12).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from servelib.dynamics import SEXES, BodyParams, pelvis_segment, trunk_segment
from servelib.errors import InputError, check_range
from servelib.kinematics import CHAIN_ORDER, ChainModel, Joint, load_chain
from servelib.params import load

HANDS = ("right", "left")
#: The mirror ``x -> -x`` of the body and court frames (a left-hander in the fixed court frame).
MIRROR = np.diag([-1.0, 1.0, 1.0])
#: Which joint (paper order) carries each length of ``ChainModel.lengths`` as its offset ``p0``.
LENGTH_JOINT = {5: "torso", 6: "clavicle", 10: "distal_arm", 11: "hand"}
#: de Leva (1996) segments each chain length is proportioned on (``None``: stature only), for the
#: lengths of every chain (``paper12``'s lumped ``distal_arm``, ``arm14``'s ``upper_arm`` and
#: ``forearm``); a length not named here scales with stature only, the racket (equipment) not at all.
#: The torso is proportioned on the chain's own trunk (:func:`servelib.dynamics.trunk_segment`:
#: CERV-MIDH on ``paper12``, SUPR-MIDH on ``arm14``); ``"trunk"`` here is the paper's.
LENGTH_SEGMENTS = {"torso": ("trunk",), "clavicle": None, "distal_arm": ("upper_arm", "forearm"),
                   "upper_arm": ("upper_arm",), "forearm": ("forearm",), "hand": ("hand",)}
#: Chain lengths that are equipment (kept by every player).
EQUIPMENT = ("racket",)


@dataclass(frozen=True)
class Player:
    """The server: ``height`` (stature, m), ``mass`` (body mass, kg), ``sex`` (``"male"`` /
    ``"female"``: de Leva's Table 4 column) and ``hand`` (``"right"`` / ``"left"``).

    Ranges: ``data/body.toml`` ``player.height`` and ``player.mass``; :class:`InputError` outside.
    """

    height: float
    mass: float
    sex: str = "male"
    hand: str = "right"

    def __post_init__(self):
        d = load("body")
        h = d.array("player.height", "m", (2,), 0.5, 3.0)
        m = d.array("player.mass", "kg", (2,), 10.0, 300.0)
        object.__setattr__(self, "height", check_range("player height", self.height, h[0], h[1], "m"))
        object.__setattr__(self, "mass", check_range("player mass", self.mass, m[0], m[1], "kg"))
        if self.sex not in SEXES:
            raise InputError(f"player sex must be one of {SEXES}, got {self.sex!r}")
        if self.hand not in HANDS:
            raise InputError(f"player hand must be one of {HANDS}, got {self.hand!r}")

    @classmethod
    def subject(cls) -> "Player":
        """The stated subject of ``data/body.toml`` (male, right-handed)."""
        d = load("body")
        return cls(height=d.number("subject.stature", "m"), mass=d.number("subject.mass", "kg"))

    def as_dict(self) -> dict:
        return {"height": float(self.height), "mass": float(self.mass), "sex": self.sex, "hand": self.hand}


def length_factors(player: Player, model: ChainModel | None = None) -> dict:
    """Factor on each ``ChainModel.lengths`` entry (and ``hip_height``) for ``player`` (1).

    ``H / H_subject`` times, for a woman, ``(l_F / H_F) / (l_M / H_M)`` with ``l`` the de Leva
    (1996, Table 4) length of the segment(s) the chain length is proportioned on
    (:data:`LENGTH_SEGMENTS`) and ``H_F``, ``H_M`` the samples' statures. The racket keeps 1.
    ``model``: the chain whose lengths are meant (default the paper's, ``paper12``). On a chain
    with a pelvis (``chain.pelvis``) the pelvis is proportioned on its segment and the torso on the
    trunk less it.
    """
    d = load("body")
    k = player.height / d.number("subject.stature", "m", 1.0, 2.5)
    names = (("torso", "clavicle", "distal_arm", "hand") if model is None
             else tuple(n for n in model.lengths if n not in EQUIPMENT))
    out = {"racket": 1.0, "hip_height": k}
    pelvis = None if model is None else pelvis_segment(model)
    for name in names:
        segs, less = LENGTH_SEGMENTS.get(name), ()
        if name == "torso" and model is not None:
            segs = (trunk_segment(model),)
            less = () if pelvis is None else (pelvis,)
        if name == "pelvis" and pelvis is not None:
            segs = (pelvis,)
        if segs is None or player.sex == "male":
            out[name] = k
            continue

        def per_stature(table):
            ref = d.number(f"{table}.reference_stature", "m", 1.0, 2.5)
            length = sum(d.number(f"{table}.{s}.length", "m", 0.0, 1.0, lo_open=True) for s in segs)
            for s in less:
                length = length - d.number(f"{table}.{s}.length", "m", 0.0, 1.0, lo_open=True)
            return length / ref

        out[name] = k * per_stature("de_leva_female") / per_stature("de_leva")
    return out


def length_joints(model: ChainModel) -> dict:
    """``{joint number: length name}``: the length each joint's offset ``p0`` is (the chain file's
    ``joint.<n>.offset``; :data:`LENGTH_JOINT` on the paper's chain)."""
    spec = load_chain(model.name)
    return {int(k.split(".")[1]): spec.entries[k].value[0] for k in spec.keys("joint.") if k.endswith(".offset")}


def scale_chain(model: ChainModel, factors: dict) -> ChainModel:
    """``model`` with its lengths times ``factors`` (``{length name or "hip_height": factor}``,
    missing names keep 1): joint offsets (:func:`length_joints`), the racket-head distance and the
    hip height. Angles, axes and the court position are unchanged."""
    bad = set(factors) - set(model.lengths) - {"hip_height"}
    if bad:
        raise InputError(f"factors must name lengths among {sorted(model.lengths) + ['hip_height']}, got {sorted(bad)}")
    f = {n: check_range(f"factor {n}", v, 0.0, None, "1", lo_open=True) for n, v in factors.items()}
    carries = length_joints(model)
    joints = []
    for j in model.joints:
        name = carries.get(j.number)
        p0 = j.p0 if name is None else j.p0 * f.get(name, 1.0)
        joints.append(Joint(j.number, j.parent, _ro(p0), j.R0, j.axis, j.label))
    lengths = {n: L * f.get(n, 1.0) for n, L in model.lengths.items()}
    standing = None if model.standing_hip is None else model.standing_hip * f.get("hip_height", 1.0)
    return dataclasses.replace(model, joints=tuple(joints), lengths=lengths,
                               r_hip_B=_ro(model.r_hip_B * f.get("hip_height", 1.0)), standing_hip=standing)


def scale_body(body: BodyParams, length: float, mass: float) -> BodyParams:
    """Dimensional scaling: centres of mass times ``length``, masses times ``mass``, inertias times
    ``mass * length^2`` (gravity unchanged)."""
    k = check_range("length factor", length, 0.0, None, "1", lo_open=True)
    m = check_range("mass factor", mass, 0.0, None, "1", lo_open=True)
    return BodyParams(masses=body.masses * m, com_local=body.com_local * k,
                      inertia_local=body.inertia_local * (m * k * k), g=body.g, subject=body.subject)


def player_model(player: Player, convention: str | None = None, chain: str | None = None) -> ChainModel:
    """The chain ``chain`` (default ``paper12``, with the lengths of ``data/kinematics.toml``)
    scaled to ``player`` (:func:`length_factors`)."""
    model = ChainModel.from_data(convention, chain=chain)
    return scale_chain(model, length_factors(player, None if chain is None else model))


def player_body(player: Player, model: ChainModel) -> BodyParams:
    """Mass properties of ``player`` on ``model`` (its lengths should be :func:`player_model`'s)."""
    return BodyParams.from_data(model, sex=player.sex, stature=player.height, mass=player.mass)


def contact_point(player: Player, model: ChainModel) -> np.ndarray:
    """Contact point a player reaches (m), court frame of ``model`` (``x`` toward the dominant
    side): one clavicle length toward the dominant side of the hip, ``physics.contact_forward``
    ahead of it and ``physics.contact_height_per_stature`` times the stature high
    (``data/aero.toml``)."""
    d = load("aero")
    ratio = d.number("physics.contact_height_per_stature", "1", 0.5, 2.5, lo_open=True)
    fwd = d.number("physics.contact_forward", "m", -1.0, 1.0)
    return model.server_position_C + np.array([model.lengths["clavicle"], fwd, ratio * player.height])


#: Sign of each joint angle and torque (paper order) of the mirrored chain written with the
#: right-hander's local axes in the fixed court frame (module docstring): +1 for the joints about
#: a local x axis (theta_2, theta_6, theta_8), -1 for the others (:func:`mirror_signs` of paper12).
MIRROR_SIGNS = np.array([-1.0, 1.0, -1.0, -1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0, -1.0, -1.0])


def mirror_signs(model: ChainModel) -> np.ndarray:
    """Sign of each joint angle and torque (``q`` order) of :func:`mirror_chain`: ``-S a = s a`` for
    a local axis ``a = +-e_k`` (``s = +1`` along ``x``, ``-1`` along ``y`` or ``z``); any other axis
    raises :class:`InputError` (its reflection is not a multiple of itself)."""
    S = MIRROR
    out = np.empty(model.n_joints)
    for j in model.joints:
        a = np.asarray(j.axis, dtype=float)
        m = -S @ a
        if np.allclose(m, a, rtol=0.0, atol=1e-15):
            out[j.number - 1] = 1.0
        elif np.allclose(m, -a, rtol=0.0, atol=1e-15):
            out[j.number - 1] = -1.0
        else:
            raise InputError(f"mirror_chain needs joint axes along local coordinate axes; joint {j.number} of "
                             f"{model.name!r} turns about {a.round(6).tolist()}")
    return out


def reflect_chain(model: ChainModel) -> ChainModel:
    """The reflection ``x -> -x`` of ``model``'s body frame (``S`` = :data:`MIRROR`) for any chain:
    axes ``a' = -S a``, offsets ``S p0``, pre-rotations ``S R0 S``, hip, court position, palm and
    thumb mirrored. With ``Q = -S`` (a proper rotation, ``Q^2 = I``), ``S Rot(a, t) S =
    Q Rot(a, t) Q^T = Rot(Q a, t)``, so its forward kinematics at the SAME ``q`` is ``S`` times
    ``model``'s, and (moments and axes both pseudovectors, ``-S``) its torques equal ``model``'s."""
    S = MIRROR
    joints = tuple(Joint(j.number, j.parent, _ro(S @ j.p0), _ro(S @ j.R0 @ S), _ro(-S @ j.axis), j.label)
                   for j in model.joints)
    return dataclasses.replace(model, joints=joints, r_hip_B=_ro(S @ model.r_hip_B),
                               server_position_C=_ro(S @ model.server_position_C),
                               palm=_ro(S @ model.palm), thumb=_ro(S @ model.thumb))


def mirror_chain(model: ChainModel) -> ChainModel:
    """The mirror image ``S model S`` (``S`` = :data:`MIRROR`) with the right-hander's local joint
    axes: offsets ``S p0``, pre-rotations ``S R0 S``, hip and court position mirrored, palm and
    thumb ``S palm``, ``S thumb``. Its forward kinematics at ``mirror_signs(model) * q``
    (:data:`MIRROR_SIGNS` on paper12) is ``S`` times ``model``'s at ``q``: for the joints whose
    local axis ``a`` is perpendicular to ``x``, ``S Rot(a, t) S = Rot(a, -t)``; along ``x``,
    ``S Rot(a, t) S = Rot(a, t)`` (:func:`reflect_chain` with the axes ``-S a = s a`` turned back
    to ``a``, the sign moved onto the angle)."""
    S = MIRROR
    signs = mirror_signs(model)
    if model.inputs == "paper":   # the paper's joints (chain.inputs): the signs of MIRROR_SIGNS
        expected = {n: MIRROR_SIGNS[n - 1] for n in CHAIN_ORDER}
        if {j.number: signs[j.number - 1] for j in model.joints} != expected:
            raise InputError("mirror_chain supports chains whose joint axes are local coordinate axes "
                             "with the signs of MIRROR_SIGNS")
    joints = tuple(Joint(j.number, j.parent, _ro(S @ j.p0), _ro(S @ j.R0 @ S), j.axis, j.label)
                   for j in model.joints)
    return dataclasses.replace(model, joints=joints, r_hip_B=_ro(S @ model.r_hip_B),
                               server_position_C=_ro(S @ model.server_position_C),
                               palm=_ro(S @ model.palm), thumb=_ro(S @ model.thumb))


def mirror_body(body: BodyParams) -> BodyParams:
    """Mass properties in the mirrored chain's body frames: ``S c``, ``S I S``, ``S g``."""
    S = MIRROR
    return BodyParams(masses=body.masses, com_local=body.com_local @ S,
                      inertia_local=S @ body.inertia_local @ S, g=S @ body.g, subject=body.subject)


def _ro(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
