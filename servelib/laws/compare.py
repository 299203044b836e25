"""The law comparison: what each trajectory law's swing asks of the body, against the measurements.

For one serve and each law of :mod:`servelib.laws` (its own ``T``), sampled at the pipeline's
``samples`` uniform times on ``[0, T]``:

* ``tau`` (N m): the exact inverse dynamics of Sec. 5 (:func:`servelib.dynamics.inverse_dynamics`),
  with its inertial and gravity parts (Eqs. 30-31); peak ``|tau_j|`` per joint;
* the anatomical moments of :func:`servelib.anatomy.anatomical_moments` at the events
  ``data/literature.toml`` gives them (Elliott, Fleisig, Nicholls & Escamilla 2003): shoulder
  internal rotation (and elbow varus) at the swing's maximal external rotation
  (:func:`servelib.anatomy.mer_sample`), the largest horizontal adduction (signed);
* peak joint speeds ``|dq_j/dt|`` (rad/s) against the measured group means of Fleisig, Nicholls,
  Elliott & Escamilla 2003, per named motion (``data/trajectory.toml`` [physiology.joints]);
* the kinematic sequence: the angular speed ``|omega_b| = |J_omega,b dq/dt|`` (Eq. 12) of each
  segment ``b`` of :data:`SEQUENCE`, and the time of its peak (a parabola through the largest sample
  and its neighbours; the segment's peak at an end of the swing stays at that sample);
* the plausibility goals of ``data/laws.toml`` [plausibility] (shoulder internal-rotation band at
  MER, trunk torque bound, speed band, proximal-to-distal order, no joint at its speed cap at impact).

The figures and tables read these results (:meth:`LawComparison.as_dict`) and never recompute them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servelib import anatomy, dynamics
from servelib.errors import InputError
from servelib.kinematics import (ChainModel, ChainState, forward_kinematics, head_jacobian, load_chain,
                                 rotational_jacobian)
from servelib.laws.common import GROUPS, LawResult
from servelib.params import load

#: The segments of the kinematic sequence, proximal to distal (bodies of servelib.kinematics).
SEQUENCE = ("torso", "arm", "hand", "racket")


def plausibility_bounds() -> dict:
    """The bounds of ``data/laws.toml`` [plausibility] that a swing's goals and a design's verdict
    share: ``ir_band`` (lo, hi) x Elliott et al.'s mean, ``trunk_max`` N m, ``speed_factor`` x
    Fleisig et al.'s mean, ``at_cap_fraction`` of a joint's speed cap (1)."""
    d = load("laws")
    return {"ir_band": (d.number("plausibility.ir_low", "1", 0.0, 10.0), d.number("plausibility.ir_high", "1", 0.0, 10.0)),
            "trunk_max": d.number("plausibility.trunk_max", "N m", 1.0, 1e5),
            "speed_factor": d.number("plausibility.speed_factor", "1", 1.0, 10.0),
            "at_cap_fraction": d.number("plausibility.at_cap_fraction", "1", 0.0, 1.0)}


@dataclass(frozen=True)
class Plausibility:
    """The goals a plausible swing meets (``data/laws.toml`` [plausibility]) and the anchors.

    ``ir_reference`` N m (at maximal external rotation, MER) and ``hadd_reference`` % body weight
    x height (peak of the adduction sign), Elliott et al. 2003, the group of ``sex``;
    ``ir_band`` (lo, hi) factors of ``ir_reference`` for the model's moment at its own MER;
    ``trunk_max`` N m (peak |tau| of theta1..3); ``speed_factor``: peak speed per named motion at
    most this x Fleisig et al. 2003's mean (the sex's where the source gives one, else pooled);
    ``fleisig``: ``{name: (mean rad/s, joints)}``; ``bw_height``: body weight x stature, N m;
    ``at_cap_fraction``: a joint at least this fraction of its speed cap at impact is at its cap;
    ``mer_min_elbow_flexion``, ``er_branch_low`` (rad): the MER detection (``data/laws.toml`` [events]).
    """

    ir_reference: float
    hadd_reference: float
    ir_band: tuple
    trunk_max: float
    speed_factor: float
    fleisig: dict
    bw_height: float
    at_cap_fraction: float = 0.99
    mer_min_elbow_flexion: float = 0.0
    er_branch_low: float = -np.pi / 2
    sex: str = "male"
    #: ``{name: +1 | -1 | 0}``: the measured sense of each motion of ``fleisig`` (0: a magnitude).
    fleisig_sign: dict | None = None

    @classmethod
    def from_data(cls, traj) -> "Plausibility":
        """The goals for ``traj``'s player (``TrajectoryParams.sex``; paper12's subject of
        data/body.toml is a man)."""
        d, lit, b = load("laws"), load("literature"), load("body")
        group = {"male": "men", "female": "women"}[traj.sex]
        return cls(ir_reference=lit.number(f"elliott2003.{group}.shoulder_internal_rotation_moment", "N m"),
                   hadd_reference=lit.number(f"elliott2003.{group}.shoulder_horizontal_adduction_moment", "% BW height"),
                   **plausibility_bounds(),
                   fleisig=dict(traj.physiology or {}),
                   bw_height=float(np.linalg.norm(b.array("gravity.g", "m/s^2", (3,))))
                   * b.number("subject.mass", "kg") * b.number("subject.stature", "m"),
                   mer_min_elbow_flexion=np.deg2rad(d.number("events.mer_min_elbow_flexion", "deg", 0.0, 90.0)),
                   er_branch_low=np.deg2rad(d.number("events.er_branch_low", "deg", -360.0, 360.0)), sex=traj.sex,
                   fleisig_sign=dict(traj.physiology_sign or {}))


@dataclass(frozen=True)
class LawComparison:
    """One law's swing for one serve, sampled (module docstring). Arrays on the leading axis ``N``.

    ``t`` (N,) s; ``q, qd, qdd`` (N, 12); ``torques`` (:class:`servelib.dynamics.Torques`, N m);
    ``moments`` (:class:`servelib.anatomy.AnatomicalMoments`, N m); ``segment_speed``
    ``{segment: (N,)}`` rad/s; ``sequence_time`` ``{segment: s}`` time of the peak from the start;
    ``result`` the :class:`LawResult`; ``plausibility`` the goals; ``chain`` the forward kinematics of
    ``q`` and ``v_head`` (N, 3) the racket-head velocity ``J_v dq/dt`` (Eq. 11), m/s (for recordings).
    """

    law: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    torques: dynamics.Torques
    moments: anatomy.AnatomicalMoments
    segment_speed: dict
    sequence_time: dict
    result: LawResult
    plausibility: Plausibility
    chain: ChainState | None = None
    v_head: np.ndarray | None = None
    #: Segments of the kinematic sequence (:func:`sequence_of`) and joint groups (:func:`groups_of`).
    sequence: tuple = SEQUENCE
    groups: dict | None = None
    #: The law's joint-speed caps (n_joints,), rad/s (:class:`LawSettings`), for the at-cap goal.
    speed_cap: np.ndarray | None = None
    chain_model: ChainModel | None = None

    @property
    def trunk_joints(self) -> np.ndarray:
        """Zero-based indices of the trunk joints."""
        return np.array((self.groups or GROUPS)["trunk"]) - 1

    @property
    def T(self) -> float:
        return float(self.result.T)

    @property
    def peak_tau(self) -> np.ndarray:
        """max_t |tau_j| (12,), N m."""
        return np.max(np.abs(self.torques.tau), axis=0)

    @property
    def peak_speed(self) -> np.ndarray:
        """max_t |dq_j/dt| (12,), rad/s."""
        return np.max(np.abs(self.qd), axis=0)

    @property
    def mer_index(self) -> int | None:
        """The sample of maximal external rotation (:func:`servelib.anatomy.mer_sample`); ``None`` on a
        chain without an elbow (:func:`servelib.anatomy.has_elbow`), where MER is undefined."""
        if not anatomy.has_elbow(self.chain_model):
            return None
        p = self.plausibility
        return anatomy.mer_sample(self.chain_model, self.q, p.mer_min_elbow_flexion, self.chain, p.er_branch_low)

    def anatomical_peaks(self) -> dict:
        """The moments (N m) at the events Elliott et al. 2003 report them: internal rotation at MER
        (+ internal; and its largest internal value over the swing, ``..._peak``), the largest
        horizontal adduction (+ adduction, signed: negative when the swing never adducts) and in %
        BW x height; |wrist flexion|, |radial deviation| (peaks of either sign, no measured
        reference); MER's time before impact (s). The values at MER are ``None`` on a chain without
        an elbow (:attr:`mer_index`): no such event to compare at."""
        m, k = self.moments, self.mer_index
        had = float(np.max(m.shoulder_horizontal_adduction))
        out = {"shoulder_internal_rotation": None if k is None else float(m.shoulder_internal_rotation[k]),
               "shoulder_internal_rotation_peak": float(np.max(m.shoulder_internal_rotation)),
               "mer_time_before_impact": None if k is None else float(self.t[-1] - self.t[k]),
               "shoulder_horizontal_adduction": had,
               "shoulder_horizontal_adduction_pct_bw_height": 100.0 * had / self.plausibility.bw_height,
               "wrist_flexion": float(np.max(np.abs(m.wrist_flexion))),
               "wrist_radial_deviation": float(np.max(np.abs(m.wrist_radial_deviation)))}
        if m.elbow_varus is not None and k is not None:
            out["elbow_varus"] = float(m.elbow_varus[k])
        return out

    def at_cap(self) -> list:
        """Joint numbers whose |speed| at impact is at least ``at_cap_fraction`` of the cap."""
        return [] if self.speed_cap is None else joints_at_cap(self.qd[-1], self.speed_cap,
                                                               self.plausibility.at_cap_fraction)

    def speed_ratios(self) -> dict:
        """``{motion: peak rate / Fleisig et al. 2003 mean}`` (1): the largest rate over the swing of
        the motion's joints in the motion's measured sense (``fleisig_sign``; a magnitude where it
        is 0), as :func:`servelib.serve.literature_rows` compares it."""
        sign = self.plausibility.fleisig_sign or {}
        out = {}
        for nm, (ref, jt) in self.plausibility.fleisig.items():
            rate, sg = self.qd[:, np.asarray(jt) - 1], sign.get(nm, 0)
            out[nm] = float((np.abs(rate) if sg == 0 else sg * rate).max() / ref)
        return out

    def shoulder_ir_ratio(self) -> float | None:
        """The internal-rotation moment at MER over Elliott et al. 2003's at MER (the sex's group);
        ``None`` where MER is undefined (no elbow)."""
        v = self.anatomical_peaks()["shoulder_internal_rotation"]
        return None if v is None else v / self.plausibility.ir_reference

    def goals(self) -> dict:
        """Each goal of [plausibility] -> bool (met), or ``None`` where the chain cannot show the
        quantity (the IR band at MER on a chain without an elbow)."""
        p, ir = self.plausibility, self.shoulder_ir_ratio()
        trunk = float(self.peak_tau[self.trunk_joints].max())
        times = [self.sequence_time[b] for b in self.sequence]
        return {"shoulder_ir_in_band": None if ir is None else bool(p.ir_band[0] <= ir <= p.ir_band[1]),
                "trunk_within_bound": bool(trunk <= p.trunk_max),
                "speeds_within_band": bool(max(self.speed_ratios().values(), default=0.0) <= p.speed_factor),
                "proximal_to_distal": bool(all(a < b for a, b in zip(times, times[1:]))),
                "no_joint_at_cap_at_impact": not self.at_cap()}

    def goal_values(self) -> dict:
        """The goals' settings as the results record them (``results.json`` ``plausibility``)."""
        p = self.plausibility
        return {"ir_reference": p.ir_reference, "ir_band": list(p.ir_band), "trunk_max": p.trunk_max,
                "speed_factor": p.speed_factor, "hadd_reference_pct_bw_height": p.hadd_reference,
                "group": {"male": "men", "female": "women"}[p.sex]}

    def as_dict(self, series: bool = True) -> dict:
        """The ``results.json`` object ``serves.<serve>.laws.<law>`` (``paper/README.md``)."""
        r, p = self.result, self.plausibility
        a, g = self.anatomical_peaks(), self.goals()
        out = {
            "T": self.T, "cost": float(r.cost), "cost_name": r.cost_name, "solver": r.solver, "status": r.status,
            "iterations": int(r.iterations),
            "tau_peak": {f"theta{j + 1}": float(v) for j, v in enumerate(self.peak_tau)},
            "trunk_peak": float(self.peak_tau[self.trunk_joints].max()),
            "anatomical_peak": a,
            "shoulder_ir_ratio": self.shoulder_ir_ratio(),
            "shoulder_hadd_ratio": a["shoulder_horizontal_adduction_pct_bw_height"] / p.hadd_reference,
            "speed_peak": {f"theta{j + 1}": float(v) for j, v in enumerate(self.peak_speed)},
            "speed_ratio_fleisig": self.speed_ratios(),
            "sequence_time": {b: float(self.sequence_time[b]) for b in self.sequence},
            "sequence_peak_speed": {b: float(np.max(self.segment_speed[b])) for b in self.sequence},
            "goals": g,
            "plausible": all(v for v in g.values() if v is not None),
            "goals_not_evaluable": [k for k, v in g.items() if v is None],
            "at_speed_cap_at_impact": [f"theta{j}" for j in self.at_cap()],
        }
        if series:
            out.update(t=self.t.tolist(), q=self.q.tolist(), tau=self.torques.tau.tolist(),
                       tau_in=self.torques.tau_in.tolist(), tau_g=self.torques.tau_g.tolist(),
                       segment_speed={b: self.segment_speed[b].tolist() for b in self.sequence})
        return out


def joints_at_cap(qd_impact, speed_cap, fraction: float) -> list:
    """Joint numbers (1-based) whose |speed| at impact ``qd_impact`` (rad/s) reaches ``fraction``
    of its finite cap ``speed_cap`` (rad/s)."""
    qd, cap = np.abs(np.asarray(qd_impact, dtype=float)), np.asarray(speed_cap, dtype=float)
    return [int(j) + 1 for j in np.flatnonzero(np.isfinite(cap) & (qd >= fraction * cap))]


def sequence_of(model: ChainModel) -> tuple:
    """The kinematic-sequence segments of ``model``: :data:`SEQUENCE` on a chain with the paper's
    inputs (``chain.inputs``), the chain file's ``sequence.bodies`` otherwise."""
    if model.inputs == "paper":
        return SEQUENCE
    spec = load_chain(model.name)
    return tuple(spec.entries["sequence.bodies"].value) if "sequence.bodies" in spec else tuple(model.bodies)


def groups_of(model: ChainModel) -> dict:
    """Joint groups of ``model`` (:data:`servelib.laws.common.GROUPS` on a chain with the paper's
    inputs, ``chain.inputs``; the chain file's ``[torque.groups]`` otherwise)."""
    if model.inputs == "paper":
        return dict(GROUPS)
    spec = load_chain(model.name)
    return {k.split(".", 2)[2]: tuple(int(j) for j in spec.entries[k].value) for k in spec.keys("torque.groups.")}


def segment_speeds(model: ChainModel, q, qd, state: ChainState | None = None, sequence: tuple | None = None) -> dict:
    """``{segment: |omega_b|}`` (N,) rad/s of the kinematic sequence (:func:`sequence_of`, default
    :data:`SEQUENCE`) (Eq. 12: ``omega = J_omega dq/dt``)."""
    st = forward_kinematics(model, np.atleast_2d(q)) if state is None else state
    return {b: np.linalg.norm(np.einsum("nij,nj->ni", rotational_jacobian(model, st, b), np.atleast_2d(qd)), axis=-1)
            for b in (SEQUENCE if sequence is None else sequence)}


def peak_time(t, y) -> float:
    """Time of the largest ``y`` (s): the vertex of the parabola through the largest sample and its
    two neighbours (uniform ``t``); the sample itself at an end of the range."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    k = int(np.argmax(y))
    if k == 0 or k == y.size - 1:
        return float(t[k])
    y0, y1, y2 = y[k - 1], y[k], y[k + 1]
    den = y0 - 2.0 * y1 + y2
    off = 0.0 if den == 0.0 else 0.5 * (y0 - y2) / den
    return float(t[k] + np.clip(off, -0.5, 0.5) * (t[k + 1] - t[k]))


def law_comparison(model: ChainModel, body: dynamics.BodyParams, result: LawResult, samples: int,
                   plausibility: Plausibility, speed_cap=None) -> LawComparison:
    """Sample ``result`` at ``samples`` uniform times on ``[0, T]`` and evaluate it (module
    docstring); ``speed_cap`` (rad/s, the law's :class:`LawSettings`) for the at-cap goal."""
    if not isinstance(result, LawResult):
        raise InputError(f"result must be a LawResult, got {type(result).__name__}")
    if int(samples) < 3:
        raise InputError(f"samples must be >= 3, got {samples}")
    t = np.linspace(0.0, result.T, int(samples))
    q, qd, qdd = result.evaluate(t)
    tau = dynamics.inverse_dynamics(model, body, q, qd, qdd, result.a_root(t))
    st = forward_kinematics(model, q)
    mom = anatomy.anatomical_moments(model, body, q, qd, qdd, result.a_root(t))
    seq = sequence_of(model)
    w = segment_speeds(model, q, qd, st, seq)
    return LawComparison(law=result.law, t=t, q=q, qd=qd, qdd=qdd, torques=tau, moments=mom, segment_speed=w,
                         sequence_time={b: peak_time(t, w[b]) for b in seq}, result=result,
                         plausibility=plausibility, chain=st,
                         v_head=np.einsum("nij,nj->ni", head_jacobian(model, st), qd),
                         sequence=seq, groups=groups_of(model), chain_model=model,
                         speed_cap=None if speed_cap is None else np.asarray(speed_cap, dtype=float))
