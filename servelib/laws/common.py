"""Shared pieces of the trajectory laws: settings, the result type, clamped B-splines, the joint
limits, the quadratic programs (OSQP, cross-checked by Clarabel) and the mass matrix.

Conventions: angles in rad, times in s, joint vectors in the paper's order theta_1..theta_12
(shape ``(..., 12)``); the racket-head velocity is in the body (world) frame of Sec. 2, m/s.

Splines (:class:`Spline`): a clamped uniform B-spline of degree ``p`` on ``[0, T]`` with
``n = segments + p`` control points per joint. Two properties carry the limits:

* convex hull: ``q(t)`` lies in the convex hull of the control points, so ``lo <= c_i <= hi`` for
  every control point keeps ``lo <= q(t) <= hi`` for every ``t`` in ``[0, T]``, not only at samples;
* the derivative is a B-spline of degree ``p - 1`` whose control points are
  ``p (c_{i+1} - c_i) / (t_{i+p+1} - t_{i+1})``; bounding them bounds ``|dq/dt|`` everywhere.

Both are sufficient (slightly conservative) conditions, linear in the control points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.optimize import linprog

from servelib import dynamics, ik
from servelib.errors import InputError, SolverError, as_finite_array, check_range
from servelib.kinematics import ChainModel, check_q, forward_kinematics, head_jacobian, load_chain
from servelib.params import DataFile, load
from servelib.trajectory import FROZEN_ATOL, TrajectoryParams, check_times

#: Joint groups for the torque weights and the reports (paper numbers).
GROUPS = {"trunk": (1, 2, 3), "shoulder": (4, 5, 6), "arm": (7, 8), "wrist": (9, 10), "grip": (11, 12)}
#: Solvers of the spline QPs (:func:`qp_solve`) and rules of the torque law's ``T``.
QP_SOLVERS = ("daqp", "osqp")
TORQUE_T_RULES = ("effort", "grid")
#: A limit counts as violated beyond this (rad, rad/s): rounding of the solvers, not physics.
LIMIT_ATOL = 1e-7


# --------------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LawSettings:
    """Settings of every law (``data/laws.toml``), the ranges and caps (rad, rad/s).

    Attributes
    ----------
    T_min, T_max, n_T : the window and grid of durations a law may choose ``T`` from, s.
    degree, effort_segments, torque_segments, gauss_points : spline and quadrature settings.
    extrapolation : how far beyond ``[0, T]`` a law may be evaluated, s.
    lower, upper : ndarray (n_joints,) joint ranges, rad (``data/ik.toml`` of the model's convention).
    speed_cap : ndarray (n_joints,) joint-speed caps, rad/s (``inf`` where none).
    cap_source : tuple of str, per joint, where its cap comes from.
    torque_scale : ndarray (n_joints,) the torque law's scales, N m (``W = diag(1/scale^2)``).
    fd_step_q, fd_step_qd : finite-difference steps of the linearisation, rad, rad/s.
    trust_radius, trust_min, cost_rtol, step_tol, max_iter : the Gauss-Newton iteration.
    osqp_eps_abs, osqp_eps_rel, osqp_max_iter : OSQP settings (polishing on).
    clarabel_tol, agreement : cross-check solver tolerance and the required agreement.
    qp_solver : ``"daqp"`` (dual active set, the default) or ``"osqp"`` (ADMM with polishing).
    daqp_primal_tol, daqp_dual_tol, daqp_iter_limit : DAQP settings.
    torque_T : how the torque law chooses ``T`` when not given: ``"effort"`` (the effort law's choice) or
        ``"grid"`` (its own least cost on the window grid).
    er_max, er_min_elbow_flexion : the torque law's bound on the trunk-referenced external rotation
        (:func:`servelib.anatomy.trunk_external_rotation`), rad, ``inf`` on a chain without an elbow,
        and the least elbow flexion of the samples it applies at, rad (``data/laws.toml``
        limits.external_rotation_factor); ``er_branch_low``: the branch of its first sample, rad;
        ``er_atol``: the excess over the bound allowed at the converged swing, rad; ``er_rounds``: the
        effort law's linearisations of it at most.
    """

    T_min: float
    T_max: float
    n_T: int
    degree: int
    effort_segments: int
    torque_segments: int
    gauss_points: int
    extrapolation: float
    lower: np.ndarray
    upper: np.ndarray
    speed_cap: np.ndarray
    cap_source: tuple
    torque_scale: np.ndarray
    fd_step_q: float
    fd_step_qd: float
    trust_radius: float
    trust_min: float
    cost_rtol: float
    step_tol: float
    max_iter: int
    osqp_eps_abs: float
    osqp_eps_rel: float
    osqp_max_iter: int
    clarabel_tol: float
    agreement: float
    qp_solver: str = "daqp"
    daqp_primal_tol: float = 1e-9
    daqp_dual_tol: float = 1e-12
    daqp_iter_limit: int = 10_000
    torque_T: str = "effort"
    #: The torque law's bound on the trunk-referenced external rotation (rad; ``inf``: none, a chain
    #: without an elbow) and the least elbow flexion (rad) of the samples it applies at.
    er_max: float = np.inf
    er_min_elbow_flexion: float = 0.0
    er_branch_low: float = -np.pi / 2
    er_atol: float = 1e-6
    er_rounds: int = 20
    #: Joint groups (name -> joint numbers) of the torque scales and the reports (:data:`GROUPS` on paper12).
    groups: dict = field(default_factory=lambda: dict(GROUPS))

    def __post_init__(self):
        check_range("T_min", self.T_min, 0.0, None, "s", lo_open=True)
        check_range("T_max", self.T_max, self.T_min, None, "s")
        n = np.size(self.lower)
        for name in ("lower", "upper", "speed_cap", "torque_scale"):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (n,) or np.any(np.isnan(a)):
                raise InputError(f"{name} must have shape ({n},) without NaN, got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if np.any(self.lower > self.upper):
            j = int(np.flatnonzero(self.lower > self.upper)[0]) + 1
            raise InputError(f"joint range of theta{j}: lower {np.rad2deg(self.lower[j - 1]):g} deg must be "
                             f"<= upper {np.rad2deg(self.upper[j - 1]):g} deg")
        if np.any(self.speed_cap <= 0):
            j = int(np.flatnonzero(self.speed_cap <= 0)[0]) + 1
            raise InputError(f"speed cap of theta{j} must be > 0 rad/s, got {self.speed_cap[j - 1]:g}")
        if np.any(self.torque_scale <= 0):
            raise InputError(f"torque scales must be > 0 N m, got {self.torque_scale.tolist()}")
        if self.qp_solver not in QP_SOLVERS:
            raise InputError(f"qp_solver must be one of {QP_SOLVERS}, got {self.qp_solver!r}")
        if self.torque_T not in TORQUE_T_RULES:
            raise InputError(f"torque_T must be one of {TORQUE_T_RULES}, got {self.torque_T!r}")
        if self.degree < 3:
            raise InputError(f"spline degree must be >= 3 (accelerations continuous), got {self.degree}")

    @property
    def W(self) -> np.ndarray:
        """Torque weights ``diag(1 / scale^2)`` (n_joints,), 1/(N m)^2."""
        return 1.0 / self.torque_scale**2

    @property
    def n_joints(self) -> int:
        """Number of joints of the chain these settings belong to."""
        return int(self.lower.size)

    @classmethod
    def from_data(cls, model: ChainModel | None = None, data: DataFile | None = None,
                  traj: TrajectoryParams | None = None, **overrides) -> "LawSettings":
        """Read ``data/laws.toml``; ranges from ``data/ik.toml`` for ``model.convention`` (a chain
        with its own inputs: its ``[limits]``, :meth:`servelib.ik.IKParams.for_model`); caps from
        ``data/literature.toml`` through ``TrajectoryParams.physiology`` (the player's sex's values
        where the source gives them, else the pooled ones) x ``cap_factor``, the
        joints without a measured peak as the chain says (paper12: theta4, theta5 at
        ``limits.shoulder_plane_cap``; a chain file's ``[caps]``); torque scales per joint group
        (:data:`GROUPS`, or the chain file's ``[torque.groups]``)."""
        d = data if data is not None else load("laws")
        own = model is not None and ik.chain_inputs(model) == "chain"
        if traj is not None:
            tp = traj
        else:
            tp = TrajectoryParams.for_model(model) if own else TrajectoryParams.from_data()
        ikp = ik.IKParams.for_model(model) if own else ik.IKParams.from_data(
            convention=None if model is None else model.convention)
        N = ikp.n_joints
        factor = d.number("limits.cap_factor", "1", 1.0, 10.0)
        cap = np.full(N, np.inf)
        src = ["none (frozen)"] * N
        for name, (ref, joints) in (tp.physiology or {}).items():
            for j in joints:
                cap[j - 1] = factor * ref
                src[j - 1] = f"{factor:g} x Fleisig et al. 2003 {name} ({(tp.physiology_group or {}).get(name, 'pooled')})"
        plane = np.deg2rad(d.number("limits.shoulder_plane_cap", "deg/s", 1.0, 1e5))
        spec = load_chain(model.name) if own else None
        extra = {"shoulder_plane": (4, 5)} if spec is None else {
            k.split(".", 1)[1]: tuple(int(j) for j in spec.int_array(k, "1", (len(spec.entries[k].value),), 1, N))
            for k in spec.keys("caps.")}
        for name, joints in extra.items():
            if name == "shoulder_plane":
                value, why = plane, "assumption (laws.toml limits.shoulder_plane_cap)"
            elif name in (tp.physiology or {}):
                value, why = factor * tp.physiology[name][0], (f"{factor:g} x Fleisig et al. 2003 {name} "
                                                               f"({(tp.physiology_group or {}).get(name, 'pooled')}, by analogy)")
            else:
                raise InputError(f"caps.{name} of chain {model.name!r} must name shoulder_plane or a motion of "
                                 f"fleisig2003.peak_speed.<group> {sorted(tp.physiology or {})}")
            for j in joints:
                if not np.isfinite(cap[j - 1]):
                    cap[j - 1] = value
                    src[j - 1] = why
        groups = dict(GROUPS) if spec is None else {
            k.split(".", 2)[2]: tuple(int(j) for j in spec.int_array(k, "1", (len(spec.entries[k].value),), 1, N))
            for k in spec.keys("torque.groups.")}
        scale = np.full(N, np.nan)
        for g, key in (("trunk", "scale_trunk"), ("shoulder", "scale_shoulder"), ("arm", "scale_arm"),
                       ("wrist", "scale_wrist"), ("grip", "scale_wrist")):
            scale[np.array(groups[g]) - 1] = d.number(f"torque.{key}", "N m", 1e-3, 1e5)
        if np.any(np.isnan(scale)):
            raise InputError(f"torque groups of chain {model.name!r} leave joints "
                             f"{(np.flatnonzero(np.isnan(scale)) + 1).tolist()} without a scale")
        kw = dict(
            T_min=d.number("window.T_min", "s", 0.01, 5.0), T_max=d.number("window.T_max", "s", 0.01, 5.0),
            n_T=int(d.number("window.n_T", "1", 1, 1000)),
            degree=int(d.number("spline.degree", "1", 3, 9)),
            effort_segments=int(d.number("spline.effort_segments", "1", 1, 1000)),
            torque_segments=int(d.number("spline.torque_segments", "1", 1, 1000)),
            gauss_points=int(d.number("spline.gauss_points", "1", 1, 20)),
            extrapolation=d.number("spline.extrapolation", "s", 0.0, 1.0),
            lower=ikp.lower, upper=ikp.upper, speed_cap=cap, cap_source=tuple(src), torque_scale=scale,
            fd_step_q=d.number("torque.fd_step_q", "rad", 1e-12, 1e-2),
            fd_step_qd=d.number("torque.fd_step_qd", "rad/s", 1e-12, 10.0),
            trust_radius=d.number("torque.trust_radius", "rad", 1e-9, 10.0),
            trust_min=d.number("torque.trust_min", "rad", 0.0, 1.0),
            cost_rtol=d.number("torque.cost_rtol", "1", 0.0, 1.0),
            step_tol=d.number("torque.step_tol", "rad", 0.0, 1.0),
            max_iter=int(d.number("torque.max_iter", "1", 1, 10_000)),
            osqp_eps_abs=d.number("osqp.eps_abs", "1", 1e-15, 1.0),
            osqp_eps_rel=d.number("osqp.eps_rel", "1", 1e-15, 1.0),
            osqp_max_iter=int(d.number("osqp.max_iter", "1", 1, 1e9)),
            clarabel_tol=d.number("clarabel.tol", "1", 1e-15, 1.0),
            agreement=d.number("clarabel.agreement", "1", 0.0, 1.0),
            qp_solver=d.string("qp.solver", QP_SOLVERS),
            daqp_primal_tol=d.number("daqp.primal_tol", "1", 1e-15, 1e-3),
            daqp_dual_tol=d.number("daqp.dual_tol", "1", 1e-15, 1e-3),
            daqp_iter_limit=int(d.number("daqp.iter_limit", "1", 1, 1e7)),
            torque_T=d.string("torque.T_rule", TORQUE_T_RULES),
            groups=groups,
        )
        from servelib import anatomy

        if model is not None and anatomy.has_elbow(model):
            kw["er_max"] = np.deg2rad(d.number("limits.external_rotation_factor", "1", 0.5, 2.0)
                                      * load("literature").number("fleisig2003.posture.max_external_rotation", "deg"))
            kw["er_min_elbow_flexion"] = np.deg2rad(d.number("events.mer_min_elbow_flexion", "deg", 0.0, 90.0))
            kw["er_branch_low"] = np.deg2rad(d.number("events.er_branch_low", "deg", -360.0, 360.0))
            kw["er_atol"] = d.number("limits.external_rotation_atol", "rad", 0.0, 0.1)
            kw["er_rounds"] = int(d.number("effort.er_rounds", "1", 1, 1000))
        kw.update(overrides)
        return cls(**kw)


# --------------------------------------------------------------------------------------------------
# Result
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LawResult:
    """A planned swing under one law (the common interface of :mod:`servelib.laws`).

    Attributes
    ----------
    law : str
        Registry name.
    T : float
        Duration from theta^I to impact, s.
    q_initial, q_final : ndarray (n_joints,)
        theta^I, theta^f, rad.
    v_target : ndarray (3,)
        Prescribed racket-head velocity at impact, m/s (world frame).
    residual_q0, residual_qT : ndarray (n_joints,)
        ``q(0) - theta^I``, ``q(T) - theta^f``, rad (evaluated from the law).
    residual_v : ndarray (3,)
        ``J(theta^f) dq/dt(T) - v_target``, m/s (analytic Jacobian, evaluated from the law).
    solver, status : str
        Solver name(s) and final status.
    tolerances : dict
        The solver settings used.
    iterations : int
        Solver iterations (outer iterations for the sequential QP; 0 for closed forms).
    cost, cost_name : float, str
        The law's own objective at the solution and what it is (with units).
    info : dict
        Law-specific extras (cross-check agreement, step norms, T grid costs, ...).
    extrapolation : float
        :meth:`evaluate` accepts ``t`` in ``[-extrapolation, T + extrapolation]``, s.
    hip : HipDrive or None
        The chain's prescribed vertical hip drive over this swing (:mod:`servelib.hipdrive`), whose
        acceleration every torque of the swing includes (:meth:`a_root`); ``None``: a still hip.
    """

    law: str
    T: float
    q_initial: np.ndarray
    q_final: np.ndarray
    v_target: np.ndarray
    residual_q0: np.ndarray
    residual_qT: np.ndarray
    residual_v: np.ndarray
    solver: str
    status: str
    tolerances: dict
    iterations: int
    cost: float
    cost_name: str
    info: dict
    extrapolation: float
    _eval: object = field(repr=False, default=None)
    hip: object = None

    def a_root(self, t):
        """The prescribed root (hip) acceleration at times ``t`` (``(N, 3)``, m/s^2) of a chain
        with a hip drive (:mod:`servelib.hipdrive`, ``hip``), else ``None``."""
        return None if self.hip is None else self.hip.a_root(np.atleast_1d(t), self.T)

    def evaluate(self, t):
        """``(q, qd, qdd)`` at times ``t`` (s, scalar or 1-D), each ``(N, 12)`` in rad, rad/s, rad/s^2."""
        return self._eval(check_times(t, self.T, self.extrapolation))


def finish(law, T, qI, qF, v, J, evaluator, extrapolation, **kw) -> LawResult:
    """Build a :class:`LawResult`, computing the boundary residuals from ``evaluator``."""
    q, qd, _ = evaluator(np.array([0.0, T]))
    return LawResult(law=law, T=float(T), q_initial=qI, q_final=qF, v_target=v,
                     residual_q0=q[0] - qI, residual_qT=q[1] - qF, residual_v=J @ qd[1] - v,
                     extrapolation=extrapolation, _eval=evaluator, **kw)


# --------------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------------
def check_inputs(model, q_initial, q_final, v_target, free):
    """Validated ``(qI, qF, v, J, free)``; ``J = head_jacobian`` at ``q_final`` (3, 12), m/rad."""
    if not isinstance(model, ChainModel):
        raise InputError(f"model must be a ChainModel, got {type(model).__name__}")
    NJ = model.n_joints
    qI, qF = check_q(q_initial, "q_initial", NJ), check_q(q_final, "q_final", NJ)
    if qI.shape != (NJ,) or qF.shape != (NJ,):
        raise InputError(f"q_initial and q_final must have shape ({NJ},), got {qI.shape}, {qF.shape}")
    v = as_finite_array("v_target", v_target, shape=(3,))
    free = np.asarray(free, dtype=bool)
    moved = ~free & (np.abs(qF - qI) > FROZEN_ATOL)
    if moved.any():
        js = (np.flatnonzero(moved) + 1).tolist()
        raise InputError(f"q_final must equal q_initial on the frozen (grip) joints theta{js}")
    J = head_jacobian(model, forward_kinematics(model, qF))
    return qI.copy(), qF.copy(), v.copy(), J, free


def check_limits(qI, qF, v, J, free, s: LawSettings):
    """Raise :class:`InputError` naming the joint and the bound if the limits admit no swing.

    Checks ``theta^I`` and ``theta^f`` inside ``[lower, upper]`` and, by a linear program
    (scipy HiGHS), that some ``dq/dt`` with ``|dq_j/dt| <= cap_j`` gives ``J dq/dt = v`` (a joint
    that ends on a range bound must arrive moving toward it, or at rest): the largest ``sigma`` with
    ``J dq/dt = sigma v`` must be ``>= 1``; otherwise the joints at their caps in that solution, and
    the joints ending on a bound, are named.
    """
    for name, q in (("theta^I", qI), ("theta^f", qF)):
        for j in np.flatnonzero(free):
            lo, hi = s.lower[j], s.upper[j]
            if q[j] < lo - LIMIT_ATOL or q[j] > hi + LIMIT_ATOL:
                bound = "lower" if q[j] < lo else "upper"
                raise InputError(f"{name} puts theta{j + 1} at {np.rad2deg(q[j]):.3f} deg, outside its "
                                 f"{bound} bound {np.rad2deg(lo if bound == 'lower' else hi):.3f} deg "
                                 f"(range [{np.rad2deg(lo):g}, {np.rad2deg(hi):g}] deg)")
    idx = np.flatnonzero(free)
    cap = s.speed_cap[idx]
    lo, hi = -cap.copy(), cap.copy()
    at_upper = np.abs(qF[idx] - s.upper[idx]) <= LIMIT_ATOL
    at_lower = np.abs(qF[idx] - s.lower[idx]) <= LIMIT_ATOL
    lo[at_upper] = 0.0          # a joint that ends on its upper bound must arrive moving up (or not at all)
    hi[at_lower] = 0.0
    A = np.hstack([J[:, idx], -v[:, None]])
    bounds = [(a if np.isfinite(a) else None, b if np.isfinite(b) else None) for a, b in zip(lo, hi)] + [(0, None)]
    c = np.zeros(idx.size + 1)
    c[-1] = -1.0
    r = linprog(c, A_eq=A, b_eq=np.zeros(3), bounds=bounds, method="highs")
    if r.status == 0 and r.x[-1] < 1.0 - 1e-9:
        qd = r.x[:-1]
        at = [f"theta{int(idx[k]) + 1} {'<=' if qd[k] > 0 else '>='} {np.rad2deg(qd[k]):+.0f} deg/s"
              for k in range(idx.size) if np.isfinite(cap[k]) and abs(abs(qd[k]) - cap[k]) <= 1e-9 * cap[k]]
        ends = [f"theta{int(idx[k]) + 1} ends on its {'upper' if at_upper[k] else 'lower'} bound "
                f"{np.rad2deg(qF[idx[k]]):.2f} deg, so d theta{int(idx[k]) + 1}/dt(T) "
                f"{'>=' if at_upper[k] else '<='} 0" for k in range(idx.size) if at_upper[k] or at_lower[k]]
        raise InputError(f"joint-speed caps admit no impact velocity: with every joint at most at its cap, "
                         f"J dq/dt reaches {r.x[-1]:.3f} of v_racket (|v| = {np.linalg.norm(v):.2f} m/s); "
                         f"binding speed bounds: {', '.join(at)}" + (f"; {'; '.join(ends)}" if ends else ""))


# --------------------------------------------------------------------------------------------------
# Clamped uniform B-splines
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Spline:
    """Clamped uniform B-spline basis of degree ``degree`` on ``[0, T]`` (``segments`` intervals)."""

    T: float
    segments: int
    degree: int

    @property
    def knots(self) -> np.ndarray:
        p = self.degree
        inner = np.linspace(0.0, self.T, self.segments + 1)
        return np.concatenate([np.zeros(p), inner, np.full(p, self.T)])

    @property
    def n(self) -> int:
        """Control points per joint."""
        return self.segments + self.degree

    def basis(self, t, nu: int = 0) -> np.ndarray:
        """Design matrix ``B`` (len(t), n) of the ``nu``-th derivative: ``q^(nu)(t) = B c``.

        Outside ``[0, T]`` the end polynomial pieces are continued (``extrapolate=True``).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        b = BSpline(self.knots, np.eye(self.n), self.degree, extrapolate=True)
        return b.derivative(nu)(t) if nu else b(t)

    def quadrature(self, points: int):
        """Gauss-Legendre nodes and weights on every knot interval: ``(t, w)`` (s, s)."""
        x, w = np.polynomial.legendre.leggauss(points)
        edges = np.linspace(0.0, self.T, self.segments + 1)
        h = np.diff(edges)
        t = (edges[:-1, None] + 0.5 * h[:, None] * (x[None, :] + 1.0)).ravel()
        return t, (0.5 * h[:, None] * w[None, :]).ravel()

    def derivative_matrix(self) -> np.ndarray:
        """``D`` (n - 1, n): control points of ``dq/dt`` (a degree ``p - 1`` spline) ``= D c``."""
        p, k = self.degree, self.knots
        D = np.zeros((self.n - 1, self.n))
        for i in range(self.n - 1):
            f = p / (k[i + p + 1] - k[i + 1])
            D[i, i], D[i, i + 1] = -f, f
        return D

    def evaluator(self, C: np.ndarray):
        """``t -> (q, qd, qdd)`` for control points ``C`` (n, 12)."""
        b = BSpline(self.knots, C, self.degree, extrapolate=True)
        d1, d2 = b.derivative(1), b.derivative(2)
        return lambda t: (b(t), d1(t), d2(t))


# --------------------------------------------------------------------------------------------------
# The spline QP: constraints shared by the effort and torque laws
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SplineQP:
    """The free joints' interior control points ``x`` and their linear constraints ``l <= A x <= u``.

    The clamped spline gives ``q(0) = c_0``, ``dq/dt(0) = p (c_1 - c_0) / h`` and ``q(T) = c_{n-1}``,
    so ``c_0 = c_1 = theta^I`` and ``c_{n-1} = theta^f`` meet the rest start and both postures exactly
    (to rounding); the unknowns are ``c_2 .. c_{n-2}`` of each free joint, joint-major:
    ``x[a m + i]`` is interior point ``i`` of free joint ``a`` (``m = n - 3``). Rows of ``A``: the
    impact velocity ``J_f dq/dt(T) = v`` (3 equalities, first), the ranges on every interior control
    point (``n_box`` rows, convex hull), the speed caps on every derivative control point.
    ``controls(x) = base + E x`` per joint.
    """

    spline: Spline
    free: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    n_eq: int
    n_box: int
    base: np.ndarray      # (n, 12) control points with the interior of the free joints at 0
    E: np.ndarray         # (n, m) selection of the interior control points
    J_f: np.ndarray       # (3, nf) head Jacobian columns of the free joints
    v: np.ndarray

    @property
    def n_var(self) -> int:
        return int(self.free.sum()) * self.E.shape[1]

    def controls(self, x) -> np.ndarray:
        """Full control points (n, 12): free joints from ``x``, frozen ones at theta^I."""
        idx = np.flatnonzero(self.free)
        C = self.base.copy()
        C[:, idx] += self.E @ np.asarray(x).reshape(idx.size, self.E.shape[1]).T
        return C

    def exact_velocity(self, x) -> np.ndarray:
        """``x`` with the minimum-norm change of the last interior points ``c_{n-2}`` that makes
        ``J_f dq/dt(T) = v`` hold to rounding (the QP solvers meet it to their tolerance only)."""
        b1T = self.spline.basis(self.spline.T, 1)[0]
        C = self.controls(x)
        idx = np.flatnonzero(self.free)
        err = self.J_f @ (b1T @ C[:, idx]) - self.v
        k = self.spline.n - 2                       # dq/dt(T) depends on c_{n-2} with weight b1T[k]
        dc = -np.linalg.lstsq(self.J_f * b1T[k], err, rcond=None)[0]
        x = np.array(x, dtype=float).reshape(idx.size, self.E.shape[1])
        x[:, -1] += dc
        return x.ravel()


def spline_constraints(spline: Spline, qI, qF, v, J, free, s: LawSettings) -> SplineQP:
    """The constraints of :class:`SplineQP` for one serve."""
    idx = np.flatnonzero(free)
    nf, n = idx.size, spline.n
    m = n - 3
    base = np.tile(qI, (n, 1))
    base[-1] = qF
    base[2:n - 1, idx] = 0.0
    E = np.zeros((n, m))
    E[2:n - 1] = np.eye(m)
    b1T = spline.basis(spline.T, 1)[0]
    Jf = J[:, idx]
    I_f = sp.identity(nf, format="csr")
    v_rhs = v - Jf @ (b1T @ base[:, idx])
    D = spline.derivative_matrix()
    d_base = D @ base[:, idx]                                  # (n - 1, nf)
    cap = np.where(np.isfinite(s.speed_cap[idx]), s.speed_cap[idx], 1e30)
    A = sp.vstack([sp.csr_matrix(np.kron(Jf, (b1T @ E)[None, :])), sp.identity(nf * m, format="csr"),
                   sp.kron(I_f, sp.csr_matrix(D @ E))], format="csc")
    l = np.concatenate([v_rhs, np.repeat(s.lower[idx], m), (-cap[None, :] - d_base).T.ravel()])
    u = np.concatenate([v_rhs, np.repeat(s.upper[idx], m), (cap[None, :] - d_base).T.ravel()])
    return SplineQP(spline, free.copy(), A, l, u, 3, nf * m, base, E, Jf.copy(), v.copy())


class ExternalRotationBound:
    """The bound ``er(q(t_k)) <= er_max`` (:attr:`LawSettings.er_max`) on the trunk-referenced
    external rotation (:func:`servelib.anatomy.trunk_external_rotation`, the angle Fleisig et al.
    2003 measure) at the Gauss nodes ``t_k`` of ``qp``'s spline, linearised about an iterate ``x``:
    rows ``G x <= h`` with ``G[k, a m + i] = d er_k / d q_a * B0[k, i]`` (``B0``: the basis on the
    interior control points; ``d er / d q`` by central differences, step ``fd_step_q``, on the angle
    sample by sample so that no perturbation crosses the unwrapping).

    The angle is defined where the elbow is flexed (:attr:`LawSettings.er_min_elbow_flexion`, the
    MER event's threshold): the bound is measured there (:meth:`violation`) and linearised wherever
    the elbow is flexed at least half as much, so that a node flexing past the threshold in a step
    was already bounded (:meth:`rows`: one per node, zero with an infinite bound elsewhere;
    :func:`with_rows` drops those)."""

    def __init__(self, model: ChainModel, qp: "SplineQP", s: LawSettings):
        self.model, self.qp, self.s = model, qp, s
        self.t = qp.spline.quadrature(s.gauss_points)[0]
        self.Bc = qp.spline.basis(self.t)                  # (K, n) on all control points
        self.B0 = self.Bc @ qp.E                            # (K, m) on the interior ones
        self.idx = np.flatnonzero(qp.free)

    def angle(self, x):
        """``(er, sin_elbow)`` at the nodes: the unwrapped angle (rad) and the elbow's sine."""
        from servelib import anatomy

        return anatomy.trunk_external_rotation(self.model, self.Bc @ self.qp.controls(x),
                                               branch_low=self.s.er_branch_low)

    def rows(self, x):
        """``(G, h)``, (K, nf m) and (K,): the bound linearised at ``x``."""
        from servelib import anatomy

        q = self.Bc @ self.qp.controls(x)
        K, nf, NJ, h = q.shape[0], self.idx.size, q.shape[1], self.s.fd_step_q
        er, sin_e = self.angle(x)
        Q = np.repeat(q[:, None, :], 2 * nf, axis=1)
        Q[:, np.arange(nf), self.idx] += h
        Q[:, nf + np.arange(nf), self.idx] -= h
        a = anatomy.external_rotation_angle(self.model, Q.reshape(-1, NJ))[0].reshape(K, 2 * nf)
        d = np.angle(np.exp(1j * (a[:, :nf] - a[:, nf:]))) / (2 * h)        # (K, nf) rad/rad
        G = (d[:, :, None] * self.B0[:, None, :]).reshape(K, -1)
        on = sin_e >= np.sin(0.5 * self.s.er_min_elbow_flexion)
        bound = np.where(on, self.s.er_max - er + G @ x, 1e30)
        G[~on] = 0.0
        return G, bound

    def violation(self, x) -> float:
        """The largest excess over the bound at the nodes where the angle is defined, rad (0: none)."""
        er, sin_e = self.angle(x)
        ok = sin_e >= np.sin(self.s.er_min_elbow_flexion)
        return float(max(0.0, np.max(er[ok] - self.s.er_max, initial=0.0)))


def with_rows(qp: "SplineQP", l, u, G, h) -> tuple:
    """``(qp', l', u')``: ``qp`` with the rows ``G x <= h`` whose bound is finite appended after its
    speed caps (a row without a bound would be a zero row, which an active-set solver may cycle on),
    and the bounds ``l``, ``u`` extended to them."""
    keep = h < 1e29
    G, h = G[keep], h[keep]
    return (replace(qp, A=sp.vstack([qp.A, sp.csc_matrix(G)], format="csc")),
            np.concatenate([l, np.full(h.size, -1e30)]), np.concatenate([u, h]))


@dataclass(frozen=True)
class WhitenedQP:
    """``min 1/2 x'Px + g'x, l <= A x <= u`` in whitened variables ``z = L' x`` (``P = L L'``):
    ``min 1/2 z'z + (L^-1 g)'z, l <= (A L^-T) z <= u``.

    The inertia-weighted Hessians here have condition numbers ~1e8 (trunk against wrist inertia,
    times the spline's Gram matrix); OSQP's solution polishing fails on them, and succeeds on the
    whitened problem (unit Hessian). Both solvers solve this same whitened problem.
    """

    Linv_T: np.ndarray   # x = Linv_T z
    A: np.ndarray        # dense (rows, n_var)
    g: np.ndarray
    l: np.ndarray
    u: np.ndarray
    n_eq: int

    def x(self, z) -> np.ndarray:
        return self.Linv_T @ z


def whiten(P, g, qp: SplineQP, l=None, u=None) -> WhitenedQP:
    """The :class:`WhitenedQP` of ``P`` (symmetric positive definite), ``g`` and ``qp``'s rows."""
    P = 0.5 * (P + P.T)
    try:
        L = np.linalg.cholesky(P)
    except np.linalg.LinAlgError as exc:
        raise SolverError(f"QP Hessian is not positive definite (Cholesky failed: {exc})") from exc
    Linv = np.linalg.solve(L, np.eye(L.shape[0]))
    return WhitenedQP(Linv.T, qp.A.toarray() @ Linv.T, Linv @ g, qp.l if l is None else l,
                      qp.u if u is None else u, qp.n_eq)


def _dense_csc(M):
    """``M`` as CSC with every entry stored (a fixed sparsity pattern for OSQP updates)."""
    M = np.asarray(M, dtype=float)
    r, c = M.shape
    indptr = np.arange(0, r * c + 1, r)
    indices = np.tile(np.arange(r), c)
    return sp.csc_matrix((M.T.ravel(), indices, indptr), shape=(r, c))


def osqp_setup(w: WhitenedQP, s: LawSettings):
    """An OSQP problem for the whitened QP, set up once (unit ``P``; ``A`` with a dense pattern, so
    ``update(Ax=A.T.ravel())`` can replace it). eps_abs, eps_rel, max_iter from ``s``; polishing on."""
    import osqp

    prob = osqp.OSQP()
    prob.setup(P=sp.identity(w.A.shape[1], format="csc"), q=w.g, A=_dense_csc(w.A), l=w.l, u=w.u,
               eps_abs=s.osqp_eps_abs, eps_rel=s.osqp_eps_rel, max_iter=s.osqp_max_iter, polishing=True,
               verbose=False)
    return prob


def osqp_solve(prob, w: WhitenedQP, what: str, s: LawSettings | None = None, require_polish: bool = True):
    """Solve, check the status (``solved``) and that polishing succeeded; return ``(x, info)`` in
    the original variables. If polishing fails and ``s`` is given, solve once more with eps_abs and
    eps_rel 100x tighter (a better active-set guess for the polish); if it still fails, raise
    (``require_polish``) or refine on OSQP's active set (:func:`refine_active_set`, the same step
    as the polish, with rounds that add violated rows)."""
    res = prob.solve(raise_error=False)
    if s is not None and str(res.info.status) == "solved" and int(res.info.status_polish) != 1:
        prob.update_settings(eps_abs=s.osqp_eps_abs / 100, eps_rel=s.osqp_eps_rel / 100)
        res = prob.solve(raise_error=False)
        prob.update_settings(eps_abs=s.osqp_eps_abs, eps_rel=s.osqp_eps_rel)
    status = str(res.info.status)
    if status != "solved" or res.x is None or not np.all(np.isfinite(res.x)):
        raise SolverError(f"OSQP status '{status}' for {what} (expected 'solved'): "
                          + ("the limits admit no trajectory of this spline; check the joint ranges, speed caps "
                             "and T" if "infeasible" in status else "raise osqp.max_iter or loosen eps"))
    if int(res.info.status_polish) != 1 and not require_polish:
        return w.x(refine_active_set(w, np.asarray(res.x, dtype=float))), res.info
    if int(res.info.status_polish) != 1:
        raise SolverError(f"OSQP solution polishing failed for {what} (status_polish "
                          f"{int(res.info.status_polish)}): the solution holds only to eps; tighten osqp.eps_abs/eps_rel")
    return w.x(np.asarray(res.x, dtype=float)), res.info


def qp_tolerances(s: LawSettings) -> dict:
    """The settings of the QP solver ``s.qp_solver`` (for :attr:`LawResult.tolerances`)."""
    if s.qp_solver == "daqp":
        return {"qp_solver": "daqp", "primal_tol": s.daqp_primal_tol, "dual_tol": s.daqp_dual_tol,
                "iter_limit": s.daqp_iter_limit}
    return {"qp_solver": "osqp", "eps_abs": s.osqp_eps_abs, "eps_rel": s.osqp_eps_rel, "polishing": True,
            "max_iter": s.osqp_max_iter}


def daqp_solve(P, g, qp: SplineQP, what: str, s: LawSettings, l=None, u=None, x0=None, infeasible_ok=False):
    """``min 1/2 x'Px + g'x`` under ``qp``'s rows (``l``, ``u`` replace its bounds) by DAQP, the dual
    active-set method of Arnstrom, Bemporad & Axehill 2022 (IEEE TAC 67(8):4220-4234).

    The control-point rows of ``qp.A`` are the identity, so they go to DAQP as simple bounds; the
    impact-velocity rows as equalities (sense 5), the speed-cap rows as inequalities. An active-set
    method ends on the exact KKT point of its final active set (no polishing needed); it works on
    ``P`` itself (a Cholesky factor updated per active-set change, the conditioning ~1e8 of the
    inertia-weighted Hessians costs ~8 digits of the 16). ``x0``: a primal start (warm start: its
    nearly active rows seed the active set). Returns ``(x, info)``, ``info`` with ``iterations``,
    ``exitflag``, ``violation`` (largest row violation, rad or rad/s); :class:`SolverError` unless
    the exit flag is 1 (optimal); with ``infeasible_ok`` an infeasible problem (exit -1) or cycling
    (exit -2) returns ``(None, info)`` instead.
    """
    import daqp

    l = qp.l if l is None else l
    u = qp.u if u is None else u
    ne, nb = qp.n_eq, qp.n_box
    A = qp.A.toarray()
    rows = np.r_[0:ne, ne + nb:A.shape[0]]
    bu = np.minimum(np.concatenate([u[ne:ne + nb], u[rows]]), 1e20)
    bl = np.maximum(np.concatenate([l[ne:ne + nb], l[rows]]), -1e20)
    sense = np.zeros(bu.size, dtype=np.int32)
    sense[nb:nb + ne] = 5
    kw = {} if x0 is None else {"primal_start": np.asarray(x0, dtype=float)}
    args = (0.5 * (P + P.T), np.asarray(g, dtype=float), np.ascontiguousarray(A[rows]), bu, bl, sense)
    opts = dict(primal_tol=s.daqp_primal_tol, dual_tol=s.daqp_dual_tol, iter_limit=s.daqp_iter_limit)
    x, _, flag, info = daqp.solve(*args, **opts, **kw)
    if flag == -2 and kw:
        # cycling (exit -2) from the warm start's active set, which nearly dependent rows can cause:
        # solve again from DAQP's own start
        x, _, flag, info = daqp.solve(*args, **opts)
    if flag in (-1, -2) and infeasible_ok:
        return None, {"iterations": int(info["iterations"]), "exitflag": int(flag), "violation": np.inf}
    if flag != 1 or x is None or not np.all(np.isfinite(x)):
        why = {-1: "infeasible: the limits admit no trajectory of this spline; check the joint ranges, speed caps and T",
               -4: "iteration limit: raise daqp.iter_limit"}.get(int(flag), "see the DAQP exit flags")
        raise SolverError(f"DAQP exit flag {int(flag)} for {what} (expected 1, optimal): {why}")
    x = np.asarray(x, dtype=float)
    Ax = qp.A @ x
    viol = float(np.max(np.maximum(l - Ax, 0.0) + np.maximum(Ax - u, 0.0)))
    return x, {"iterations": int(info["iterations"]), "exitflag": int(flag), "violation": viol}


def clarabel_solve(w: WhitenedQP, s: LawSettings) -> np.ndarray:
    """The same whitened QP through cvxpy with Clarabel (the cross-check solver); status must be
    optimal. Returns ``x`` in the original variables."""
    import cvxpy as cp

    z = cp.Variable(w.A.shape[1])
    eq = np.arange(w.n_eq)
    ineq = np.arange(w.n_eq, w.A.shape[0])
    cons = [w.A[eq] @ z == w.l[eq], w.A[ineq] @ z <= w.u[ineq], w.A[ineq] @ z >= w.l[ineq]]
    prob = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(z) + w.g @ z), cons)
    tol = s.clarabel_tol
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)     # cvxpy's 'may be inaccurate' note
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=tol, tol_gap_rel=tol, tol_feas=tol)
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or z.value is None:
        raise SolverError(f"Clarabel status '{prob.status}' (expected 'optimal', tol {tol:g})")
    # 'optimal_inaccurate' (tolerance not reached to the last digit) is accepted here because the
    # active-set refinement and the caller's agreement check decide
    return w.x(refine_active_set(w, np.asarray(z.value, dtype=float)))


def refine_active_set(w: WhitenedQP, z, atol: float = 1e-6, rounds: int = 5) -> np.ndarray:
    """Solve the equality-constrained QP on the active set of the interior-point solution ``z``.

    Rows within ``atol (1 + |bound|)`` of a bound (and the equalities) are held at that bound:
    ``[[I, A_a'], [A_a, 0]] [z; lambda] = [-g; b_a]`` (least squares if rows are dependent); rows
    the refined point violates join the set, for at most ``rounds`` rounds. An interior-point method
    stops a distance ~ its tolerance inside the active bounds; this is the step OSQP's polishing
    takes, so both solvers are compared at their polished solutions. The active set is Clarabel's
    own, detected at ``atol / 100``, ``atol`` and ``100 atol``: of the feasible refined points the
    least cost is returned (a missing active row gives an infeasible point, a spurious one a higher
    cost); if none is feasible, ``z`` is returned unchanged.
    """
    best, best_cost = z, np.inf
    for at in (atol / 100, atol, atol * 100):        # the nearest set with a feasible KKT point wins
        zr = _refine(w, z, at, rounds)
        if zr is not None:
            c = 0.5 * float(zr @ zr) + float(w.g @ zr)
            if c < best_cost:
                best, best_cost = zr, c
    return best


def _refine(w: WhitenedQP, z, atol, rounds):
    Az = w.A @ z
    act_u = np.abs(Az - w.u) <= atol * (1.0 + np.abs(w.u))
    act_l = np.abs(Az - w.l) <= atol * (1.0 + np.abs(w.l))
    act_u[:w.n_eq] = True
    tol = 1e-9 * (1.0 + np.maximum(np.abs(w.l), np.abs(w.u)))
    n = z.size
    for _ in range(rounds):
        rows = np.flatnonzero(act_u | act_l)
        b = np.where(act_u[rows], w.u[rows], w.l[rows])
        Aa = w.A[rows]
        K = np.block([[np.eye(n), Aa.T], [Aa, np.zeros((rows.size, rows.size))]])
        zr = np.linalg.lstsq(K, np.concatenate([-w.g, b]), rcond=None)[0][:n]
        Ar = w.A @ zr
        over, under = Ar > w.u + tol, Ar < w.l - tol
        if not (over.any() or under.any()):
            return zr
        act_u |= over
        act_l |= under
    return None


# --------------------------------------------------------------------------------------------------
# Mass matrix and torque integral
# --------------------------------------------------------------------------------------------------
def torque_integral(model: ChainModel, body: dynamics.BodyParams, result: LawResult, W, n: int = 2001):
    """``int_0^T tau' W tau dt`` by the composite Simpson rule on ``n`` (odd) samples, 1 (W in 1/(N m)^2).

    ``tau`` from :func:`servelib.dynamics.inverse_dynamics` along ``result.evaluate`` (independent of
    any law's own quadrature). Returns ``(value, t, tau)``.
    """
    if n < 3 or n % 2 == 0:
        raise InputError(f"n must be an odd number of samples >= 3, got {n}")
    t = np.linspace(0.0, result.T, n)
    q, qd, qdd = result.evaluate(t)
    tau = dynamics.inverse_dynamics(model, body, q, qd, qdd, result.a_root(t)).tau
    f = np.sum(np.asarray(W) * tau**2, axis=-1)
    h = result.T / (n - 1)
    val = h / 3.0 * (f[0] + f[-1] + 4.0 * f[1:-1:2].sum() + 2.0 * f[2:-1:2].sum())
    return float(val), t, tau


def T_grid(s: LawSettings) -> np.ndarray:
    """The durations a law chooses ``T`` from, s."""
    return np.linspace(s.T_min, s.T_max, s.n_T) if s.n_T > 1 else np.array([s.T_min])


def timed(fn):
    """``(result, seconds)`` of ``fn()``."""
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0
