"""Predictive swing: minimum effort of joint torque generators by direct collocation (CasADi + IPOPT).

The swing is an optimal control problem, not a boundary problem on a fixed duration:

* states ``q, qd`` of the free joints, controls ``a+, a-`` in ``[0, 1]`` (the activations of the
  joint torque generators of :mod:`servelib.actuators`, the chain file's ``[actuators]``) and the
  accelerations ``qdd``, tied by the inverse dynamics (implicit form, as in Ackermann & van den
  Bogert 2010, J Biomech 43(6):1055-1060):
  ``tau_ID(q, qd, qdd) = a+ T+ f(qd/w_max) - a- T- f(-qd/w_max)`` at every node, ``tau_ID`` by
  :func:`servelib.rnea.newton_euler` on CasADi symbols (exact derivatives);
* phase 1, from the preparation posture at rest (``q(0) = theta^I``, ``qd(0) = 0``) to impact at
  ``T`` (the optimiser's, in the ``data/laws.toml`` window): ``q(T) = theta^f`` (the IK posture) and
  ``J(theta^f) qd(T) = v_racket`` (Eq. 25);
* phase 2, a follow-through of ``T_f`` in ``[follow_min, follow_max]``: free end posture within the
  ranges, decelerating (racket-head speed at its end at most ``end_speed_fraction |v_racket|``);
* joint ranges (``data/ik.toml`` / the chain's ``[limits]``) at every node and at the middle of
  every interval (on the interpolant of :meth:`LawResult.evaluate`), ``0 <= a <= 1`` at every node;
  no joint-speed caps (the generators' torque-velocity capacity limits speed);
* cost ``int sum_j (a+_j^2 + a-_j^2) dt`` over both phases, the squared-activation effort of
  Anderson & Pandy 2001 (J Biomech Eng 123(5):381-390) and Ackermann & van den Bogert 2010, plus
  ``acceleration_weight int sum_j (qdd_j / scale_qdd)^2 dt``, the small joint-acceleration term of
  Falisse et al. 2019 (J R Soc Interface 16:20190402), which keeps joints whose axes nearly align
  (the shoulder's plane of elevation and axial rotation with the arm hanging) from counter-rotating
  at no effort (the result reports both parts: ``cost`` is the effort, ``info['regularisation']``
  the acceleration term).

Transcription: trapezoidal collocation (Betts 2010, 'Practical Methods for Optimal Control and
Estimation Using Nonlinear Programming', SIAM, Sec. 4.6) on ``swing_nodes`` and ``follow_nodes``
equal intervals of each phase, ``q_{k+1} - q_k = h/2 (qd_k + qd_{k+1})``,
``qd_{k+1} - qd_k = h/2 (qdd_k + qdd_{k+1})``, the cost by the trapezoidal rule. Solved by IPOPT
(Waechter & Biegler 2006) through CasADi (Andersson et al. 2019) with exact Hessians; the settings
are ``data/laws.toml`` [predictive]. The start is the min_jerk law's swing; a mesh finer than
``start_nodes`` swing intervals starts from the solution on ``start_nodes`` (mesh continuation).

:meth:`LawResult.evaluate` interpolates the nodes: ``q`` by the cubic Hermite polynomial of the node
states ``(q, qd)`` on each interval, ``qd`` its derivative, ``qdd`` linearly between the node
accelerations (the collocation's own interpolant of the accelerations); it is exact at the nodes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from servelib import actuators, dynamics, rnea
from servelib.errors import InputError, SolverError
from servelib.laws import min_jerk
from servelib.laws.common import LIMIT_ATOL, check_inputs, finish
from servelib.params import load

WARM_STARTS = ("min_jerk",)


@dataclass(frozen=True)
class PredictiveSettings:
    """``data/laws.toml`` [predictive] (see the file for each reason)."""

    swing_nodes: int
    follow_nodes: int
    follow_min: float
    follow_max: float
    end_speed_fraction: float
    ipopt_tol: float
    ipopt_constr_viol_tol: float
    ipopt_max_iter: int
    defect_atol: float
    scale_qd: float
    scale_qdd: float
    speed_bound: float
    acceleration_weight: float
    warm_start: str
    start_nodes: int

    @classmethod
    def from_data(cls, **overrides) -> "PredictiveSettings":
        d = load("laws")
        kw = dict(
            swing_nodes=int(d.number("predictive.swing_nodes", "1", 4, 2000)),
            follow_nodes=int(d.number("predictive.follow_nodes", "1", 1, 2000)),
            follow_min=d.number("predictive.follow_min", "s", 0.0, 2.0),
            follow_max=d.number("predictive.follow_max", "s", 0.0, 2.0),
            end_speed_fraction=d.number("predictive.end_speed_fraction", "1", 0.0, 1.0),
            ipopt_tol=d.number("predictive.ipopt_tol", "1", 1e-14, 1e-2),
            ipopt_constr_viol_tol=d.number("predictive.ipopt_constr_viol_tol", "1", 1e-14, 1e-2),
            ipopt_max_iter=int(d.number("predictive.ipopt_max_iter", "1", 1, 1e6)),
            defect_atol=d.number("predictive.defect_atol", "1", 1e-14, 1e-2),
            scale_qd=d.number("predictive.scale_qd", "rad/s", 1e-3, 1e4),
            scale_qdd=d.number("predictive.scale_qdd", "rad/s^2", 1e-3, 1e6),
            speed_bound=d.number("predictive.speed_bound", "rad/s", 1.0, 1e4),
            acceleration_weight=d.number("predictive.acceleration_weight", "1", 0.0, 1e3),
            warm_start=d.string("predictive.warm_start", WARM_STARTS),
            start_nodes=int(d.number("predictive.start_nodes", "1", 4, 2000)),
        )
        kw.update(overrides)
        s = cls(**kw)
        if s.swing_nodes < 4 or s.follow_nodes < 1:
            raise InputError(f"swing_nodes must be >= 4 and follow_nodes >= 1, got {s.swing_nodes}, {s.follow_nodes}")
        if s.follow_max < s.follow_min:
            raise InputError(f"follow_max ({s.follow_max:g} s) must be >= follow_min ({s.follow_min:g} s)")
        return s


def hermite_evaluator(t_nodes, q, qd, qdd):
    """``t -> (q, qd, qdd)`` (module docstring) from node times ``(K,)`` and node values ``(K, n)``;
    beyond the ends the end intervals' polynomials are continued."""
    t_nodes = np.asarray(t_nodes, float)

    def ev(t):
        t = np.atleast_1d(np.asarray(t, float))
        i = np.clip(np.searchsorted(t_nodes, t, side="right") - 1, 0, t_nodes.size - 2)
        h = (t_nodes[i + 1] - t_nodes[i])[:, None]
        s = (t[:, None] - t_nodes[i][:, None]) / h
        q0, q1, v0, v1 = q[i], q[i + 1], qd[i], qd[i + 1]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
        qq = h00 * q0 + h10 * h * v0 + h01 * q1 + h11 * h * v1
        vv = (d00 * q0 + d01 * q1) / h + d10 * v0 + d11 * v1
        aa = qdd[i] + s * (qdd[i + 1] - qdd[i])
        return qq, vv, aa

    return ev


def _warm(model, body, qI, qF, v, J, free, settings, traj, ps, N1, N2, act, hip):
    """Start: the min_jerk swing at the window's upper end, then a uniformly decelerating follow-through."""
    T = settings.T_max
    res = min_jerk.plan(model, qI, qF, v, T, settings=settings, traj=traj)
    t1 = np.linspace(0.0, T, N1 + 1)
    q1, v1, a1 = res.evaluate(t1)
    Tf = 0.5 * (ps.follow_min + ps.follow_max)
    tf = np.linspace(0.0, Tf, N2 + 1)[1:, None]
    vI = v1[-1]
    q2 = qF + vI * (tf - tf**2 / (2 * Tf))
    v2 = vI * (1 - tf / Tf)
    a2 = np.broadcast_to(-vI / Tf, q2.shape)
    q, qd, qdd = np.vstack([q1, q2]), np.vstack([v1, v2]), np.vstack([a1, a2])
    q = np.clip(q, settings.lower, settings.upper)
    tau = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    cp, cn = actuators.capacity(act, qd)
    with np.errstate(divide="ignore", invalid="ignore"):
        ap = np.where(cp > 0, np.clip(tau / cp, 0, 1), 0.0)
        an = np.where(cn > 0, np.clip(-tau / cn, 0, 1), 0.0)
    return T, Tf, q, qd, qdd, ap, an


def _from_solution(start, N1, N2):
    """A start on ``N1 + N2`` intervals from a solution dict of :func:`solve` on another mesh (its
    interpolant at the new nodes, activations linearly)."""
    T, Tf = start["T"], start["T_follow"]
    t = np.concatenate([np.linspace(0.0, T, N1 + 1), T + np.linspace(0.0, Tf, N2 + 1)[1:]])
    q, qd, qdd = hermite_evaluator(start["t"], start["q"], start["qd"], start["qdd"])(t)
    ap = np.stack([np.interp(t, start["t"], a) for a in start["a_pos"].T], 1)
    an = np.stack([np.interp(t, start["t"], a) for a in start["a_neg"].T], 1)
    return T, Tf, q, qd, qdd, ap, an


def solve(model, body, qI, qF, v, J, free, settings, traj, ps: PredictiveSettings, hip=None, start=None):
    """Build and solve the NLP (module docstring). Returns a dict of the solution and diagnostics.
    ``start``: a solution dict on another mesh to start from (else the warm start of ``ps``)."""
    from servelib.rnea import import_casadi

    ca = import_casadi()
    act = actuators.ActuatorParams.for_model(model)
    act.check_actuated(free)
    idx = np.flatnonzero(free)
    nf, NJ = idx.size, model.n_joints
    N1, N2 = ps.swing_nodes, ps.follow_nodes
    K = N1 + N2 + 1
    f_id = rnea.casadi_function(model, body).map(K)
    dh = 0.0 if hip is None else float(hip.h_impact - hip.h_start)

    opti = ca.Opti()
    Q = opti.variable(nf, K)
    Vs = opti.variable(nf, K)
    As = opti.variable(nf, K)
    AP = opti.variable(nf, K)
    AN = opti.variable(nf, K)
    T1 = opti.variable()
    T2 = opti.variable()
    V, A = ps.scale_qd * Vs, ps.scale_qdd * As
    S = np.zeros((NJ, nf))
    S[idx, np.arange(nf)] = 1.0
    base = np.where(free, 0.0, qI)[:, None]
    Qf = ca.mtimes(S, Q) + np.tile(base, (1, K))
    Vf, Af = ca.mtimes(S, V), ca.mtimes(S, A)
    s_nodes = np.linspace(0.0, 1.0, N1 + 1)
    az_shape = np.concatenate([60.0 * s_nodes * (1 - s_nodes) * (1 - 2 * s_nodes), np.zeros(N2)])
    AR = ca.vertcat(ca.DM.zeros(2, K), ca.DM(az_shape).T * dh / T1**2)
    tau, _, vhead = f_id(Qf, Vf, Af, AR)
    tau = tau[idx.tolist(), :]
    # generator torques
    rows = []
    for a_, j in enumerate(idx):
        rows.append(actuators.generator_torque(act, int(j), AP[a_, :], AN[a_, :], V[a_, :]))
    tau_gen = ca.vertcat(*rows)
    cap = np.maximum(act.positive[idx], act.negative[idx])[:, None]
    dyn = (tau - tau_gen) / np.tile(cap, (1, K))
    opti.subject_to(ca.vec(dyn) == 0)
    h1, h2 = T1 / N1, T2 / N2
    hs = [h1] * N1 + [h2] * N2
    dq, dv = [], []
    for k in range(K - 1):
        h = hs[k]
        dq.append(Q[:, k + 1] - Q[:, k] - h / 2 * (V[:, k] + V[:, k + 1]))
        dv.append((V[:, k + 1] - V[:, k] - h / 2 * (A[:, k] + A[:, k + 1])) / ps.scale_qd)
    DQ, DV = ca.horzcat(*dq), ca.horzcat(*dv)
    opti.subject_to(ca.vec(DQ) == 0)
    opti.subject_to(ca.vec(DV) == 0)
    # boundary conditions
    opti.subject_to(Q[:, 0] == qI[idx])
    opti.subject_to(Vs[:, 0] == 0)
    opti.subject_to(Q[:, N1] == qF[idx])
    opti.subject_to(ca.mtimes(J[:, idx], V[:, N1]) == v)
    vnorm = float(np.linalg.norm(v))
    ve = vhead[:, K - 1]
    opti.subject_to(ca.sumsqr(ve) <= (ps.end_speed_fraction * vnorm) ** 2)
    # bounds
    lo, hi = settings.lower[idx][:, None], settings.upper[idx][:, None]
    opti.subject_to(opti.bounded(np.tile(lo, (1, K)), Q, np.tile(hi, (1, K))))
    # and at the middle of every interval, on the interpolant of evaluate(): q(h/2) of the cubic Hermite
    mid = [0.5 * (Q[:, k] + Q[:, k + 1]) + hs[k] / 8 * (V[:, k] - V[:, k + 1]) for k in range(K - 1)]
    opti.subject_to(opti.bounded(np.tile(lo, (1, K - 1)), ca.horzcat(*mid), np.tile(hi, (1, K - 1))))
    opti.subject_to(opti.bounded(-ps.speed_bound / ps.scale_qd, ca.vec(Vs), ps.speed_bound / ps.scale_qd))
    opti.subject_to(opti.bounded(0, ca.vec(AP), 1))
    opti.subject_to(opti.bounded(0, ca.vec(AN), 1))
    opti.subject_to(opti.bounded(settings.T_min, T1, settings.T_max))
    opti.subject_to(opti.bounded(ps.follow_min, T2, ps.follow_max))
    # cost: trapezoidal integral of the squared activations
    e = ca.sum1(AP**2 + AN**2)
    ea = ps.acceleration_weight * ca.sum1(As**2)
    cost, reg = 0, 0
    for k in range(K - 1):
        cost += hs[k] / 2 * (e[k] + e[k + 1])
        reg += hs[k] / 2 * (ea[k] + ea[k + 1])
    opti.minimize(cost + reg)
    # start
    if start is None:
        Tw, Tfw, q0, v0, a0, ap0, an0 = _warm(model, body, qI, qF, v, J, free, settings, traj, ps, N1, N2, act, hip)
        ap0, an0 = ap0[:, idx], an0[:, idx]
    else:
        Tw, Tfw, q0, v0, a0, ap0, an0 = _from_solution(start, N1, N2)
    opti.set_initial(Q, q0[:, idx].T)
    opti.set_initial(Vs, v0[:, idx].T / ps.scale_qd)
    opti.set_initial(As, a0[:, idx].T / ps.scale_qdd)
    opti.set_initial(AP, ap0.T)
    opti.set_initial(AN, an0.T)
    opti.set_initial(T1, Tw)
    opti.set_initial(T2, Tfw)
    opti.solver("ipopt", {"print_time": False, "expand": True},
                {"tol": ps.ipopt_tol, "constr_viol_tol": ps.ipopt_constr_viol_tol, "max_iter": ps.ipopt_max_iter,
                 "print_level": 0, "sb": "yes", "mu_strategy": "adaptive"})
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        val = sol.value
        stats = sol.stats()
    except RuntimeError as exc:
        stats = opti.stats()
        raise SolverError(f"predictive law: IPOPT status '{stats.get('return_status', 'unknown')}' after "
                          f"{stats.get('iter_count', '?')} iterations (expected 'Solve_Succeeded'): {exc}") from exc
    seconds = time.perf_counter() - t0
    status = stats.get("return_status", "")
    if not stats.get("success", False):
        raise SolverError(f"predictive law: IPOPT status '{status}' (expected 'Solve_Succeeded')")
    out = {"T": float(val(T1)), "T_follow": float(val(T2)), "q": np.array(val(Qf)).T, "qd": np.array(val(Vf)).T,
           "qdd": np.array(val(Af)).T, "a_pos": np.array(val(AP)).T, "a_neg": np.array(val(AN)).T,
           "tau": np.array(val(tau)).T, "tau_generators": np.array(val(tau_gen)).T,
           "defect_q": float(np.max(np.abs(val(DQ)))), "defect_qd": float(np.max(np.abs(val(DV)))) * ps.scale_qd,
           "dynamics_residual": float(np.max(np.abs(val(dyn)))), "cost": float(val(cost)), "regularisation": float(val(reg)),
           "iterations": int(stats.get("iter_count", 0)), "status": status, "seconds": seconds,
           "free": idx, "actuators": act, "nodes": (N1, N2)}
    out["t"] = np.concatenate([np.linspace(0.0, out["T"], N1 + 1),
                               out["T"] + np.linspace(0.0, out["T_follow"], N2 + 1)[1:]])
    return out


def plan(model, q_initial, q_final, v_target, T=None, *, settings, traj, body=None, hip=None,
         predictive: PredictiveSettings | None = None, **_):
    """Predictive swing (module docstring). ``T`` must be ``None`` (the optimiser chooses the impact
    time in the window) or inside the window, which then fixes it. Cost ``int sum a^2 dt`` (s)."""
    qI, qF, v, J, free = check_inputs(model, q_initial, q_final, v_target, traj.free)
    body = body if body is not None else dynamics.BodyParams.from_data(model)
    ps = predictive if predictive is not None else PredictiveSettings.from_data()
    if T is not None:
        T = float(T)
        if not settings.T_min <= T <= settings.T_max:
            raise InputError(f"T must lie in the window [{settings.T_min:g}, {settings.T_max:g}] s "
                             f"(data/laws.toml [window]), got {T:g} s")
        from dataclasses import replace

        settings = replace(settings, T_min=T, T_max=T)
    for name, qq in (("theta^I", qI), ("theta^f", qF)):
        bad = np.flatnonzero(free & ((qq < settings.lower - LIMIT_ATOL) | (qq > settings.upper + LIMIT_ATOL)))
        if bad.size:
            j = int(bad[0])
            raise InputError(f"{name} puts theta{j + 1} at {np.rad2deg(qq[j]):.3f} deg, outside its range "
                             f"[{np.rad2deg(settings.lower[j]):g}, {np.rad2deg(settings.upper[j]):g}] deg")
    start = None
    if ps.swing_nodes > ps.start_nodes:
        # mesh continuation: solve on the coarse mesh first and start the fine one from it
        from dataclasses import replace

        coarse = replace(ps, swing_nodes=ps.start_nodes,
                         follow_nodes=max(1, round(ps.follow_nodes * ps.start_nodes / ps.swing_nodes)))
        start = solve(model, body, qI, qF, v, J, free, settings, traj, coarse, hip)
    sol = solve(model, body, qI, qF, v, J, free, settings, traj, ps, hip, start)
    if start is not None:
        sol["start_iterations"], sol["start_seconds"] = start["iterations"], start["seconds"]
    worst = max(sol["defect_q"], sol["defect_qd"], sol["dynamics_residual"])
    if worst > ps.defect_atol:
        raise SolverError(f"predictive law: collocation defect or dynamics residual {worst:.2e} above "
                          f"defect_atol {ps.defect_atol:g} (data/laws.toml [predictive])")
    ev = hermite_evaluator(sol["t"], sol["q"], sol["qd"], sol["qdd"])
    N1 = ps.swing_nodes
    idx = sol["free"]
    at_range = [int(j) + 1 for j in idx if min(abs(sol["q"][N1, j] - settings.lower[j]),
                                                abs(sol["q"][N1, j] - settings.upper[j])) <= 1e-6]
    sat = [int(j) + 1 for a_, j in enumerate(idx) if max(sol["a_pos"][N1, a_], sol["a_neg"][N1, a_]) >= 0.99]
    info = dict(sol)
    info.update({"max_defect": max(sol["defect_q"], sol["defect_qd"]), "at_range_at_impact": at_range,
                 "saturated_at_impact": sat,
                 "speed_bound_hit": bool(np.max(np.abs(sol["qd"])) >= ps.speed_bound * (1 - 1e-6))})
    return finish("predictive", sol["T"], qI, qF, v, J, ev, settings.extrapolation,
                  solver="direct collocation (trapezoidal), IPOPT via CasADi", status=sol["status"],
                  tolerances={"ipopt_tol": ps.ipopt_tol, "constr_viol_tol": ps.ipopt_constr_viol_tol,
                              "defect_atol": ps.defect_atol, "swing_nodes": ps.swing_nodes,
                              "follow_nodes": ps.follow_nodes},
                  iterations=sol["iterations"], cost=sol["cost"], cost_name="int sum(a+^2 + a-^2) dt (s), trapezoidal",
                  info=info)
