"""Minimum inertia-weighted effort: a clamped B-spline minimising ``int_0^T qdd' M(q_ref) qdd dt``.

``M(q_ref)`` is the joint-space inertia (kg m^2) of :func:`servelib.dynamics.mass_matrix` at
``q_ref = (theta^I + theta^f) / 2`` (``data/laws.toml`` effort.reference), restricted to the free
joints; the integrand is twice the kinetic-energy rate's inertial part frozen at ``q_ref`` (no
velocity terms, no gravity: the torque law keeps those). With control points ``C`` the cost is
``sum_{jl} M_jl c_j' G c_l`` with ``G = int B'' B''' dt`` (exact by Gauss-Legendre), a convex QP:

* from rest: ``q(0) = theta^I``, ``dq/dt(0) = 0``; ``q(T) = theta^f``; ``J_f dq/dt(T) = v`` (Eq. 25);
* joint ranges (``data/ik.toml``) on every control point and speed caps on every derivative control
  point (:mod:`servelib.laws.common`: they then hold for every ``t``, not only at samples).

Solved by DAQP (dual active set, :func:`~servelib.laws.common.daqp_solve`; exact on its final
active set, exit flag checked), or with ``qp.solver = "osqp"`` by OSQP (its own interface, set up
once per solve; polishing on and required, status checked) on the whitened problem (:class:`~servelib.laws.common.WhitenedQP`; on the raw Hessian,
condition ~1e8, polishing fails); the impact-velocity rows then hold to the solver's tolerance, and a
minimum-norm change of the last interior control points makes them hold to rounding
(:meth:`~servelib.laws.common.SplineQP.exact_velocity`). The cross-check (``cross_check=True``)
solves the same whitened problem with Clarabel through cvxpy, refines it on its own active set
and compares in the cost's metric (relative; ``data/laws.toml`` clarabel.agreement).

The plain cvxpy route (build and compile per serve) was not used for the solve: its compile alone
exceeds the 50 ms budget of a solve; cvxpy serves the cross-check. DAQP solves the 180-variable QP
in 2-8 ms against OSQP's 50-150 ms with polishing (benchmarks/bench_laws.py prints both), to the
same point (8e-13 rad apart on the paper-mode flat serve).
"""

from __future__ import annotations

import numpy as np

from servelib import dynamics
from servelib.errors import SolverError
from servelib.laws.common import (ExternalRotationBound, Spline, T_grid, check_inputs, check_limits, clarabel_solve,
                                  daqp_solve, finish, osqp_setup, osqp_solve, qp_tolerances, spline_constraints, whiten,
                                  with_rows)


def effort_qp(model, body, qI, qF, v, J, free, T, segments, settings):
    """``(qp, P, g, c0, M_f)``: constraints and the cost ``1/2 x'Px + g'x + c0`` in the interior
    control points (``P = 2 M_f (x) E'GE`` with the Gram matrix ``G`` of the second-derivative
    basis), and ``M_f``."""
    spline = Spline(float(T), int(segments), settings.degree)
    qp = spline_constraints(spline, qI, qF, v, J, free, settings)
    idx = np.flatnonzero(free)
    M = dynamics.mass_matrix(model, body, 0.5 * (qI + qF))[np.ix_(idx, idx)]
    t, w = spline.quadrature(settings.gauss_points)
    B2 = spline.basis(t, 2)
    G = (B2 * w[:, None]).T @ B2
    Cb = qp.base[:, idx]                                         # (n, nf)
    P = 2.0 * np.kron(M, qp.E.T @ G @ qp.E)
    g = 2.0 * ((qp.E.T @ G @ Cb) @ M).T.ravel()                  # joint-major, M symmetric
    c0 = float(np.sum(M * (Cb.T @ G @ Cb)))
    return qp, P, g, c0, M


def solve_effort(model, body, qI, qF, v, J, free, T, segments, settings, cross_check=False):
    """Solve the effort QP at fixed ``T``; returns ``(qp, x, cost, info)``."""
    qp, P, g, c0, _ = effort_qp(model, body, qI, qF, v, J, free, T, segments, settings)
    sc = float(np.max(np.abs(P)))               # objective scaling (does not move the minimiser)
    what = f"the effort QP (T = {T:g} s)"

    def solve(qk, l, u):
        w = whiten(P / sc, g / sc, qk, l=l, u=u) if (cross_check or settings.qp_solver == "osqp") else None
        if settings.qp_solver == "daqp":
            x, inf = daqp_solve(P / sc, g / sc, qk, what, settings, l=l, u=u)
            return x, w, {"qp_iterations": inf["iterations"], "qp_status": "optimal"}
        x, inf = osqp_solve(osqp_setup(w, settings), w, what, settings)
        return x, w, {"qp_iterations": int(inf.iter), "qp_status": str(inf.status)}

    x, w, info = solve(qp, qp.l, qp.u)
    info["segments"], info["er_rounds"] = int(segments), 0
    if np.isfinite(settings.er_max):
        # the bound on the trunk-referenced external rotation, by sequential linearisation: each round
        # solves the QP with the bound linearised at the previous solution (ExternalRotationBound)
        er = ExternalRotationBound(model, qp, settings)
        while er.violation(x) > settings.er_atol:
            if info["er_rounds"] == settings.er_rounds:
                raise SolverError(f"effort law (T = {T:g} s): the swing still rotates the shoulder "
                                  f"{np.rad2deg(er.violation(x)):.2f} deg past the external-rotation bound after "
                                  f"{settings.er_rounds} linearisations (data/laws.toml effort.er_rounds)")
            qk, lk, uk = with_rows(qp, qp.l, qp.u, *er.rows(x))
            x, w, inf = solve(qk, lk, uk)
            info["qp_iterations"] += inf["qp_iterations"]
            info["er_rounds"] += 1
        info["er_violation"] = er.violation(x)
    x = qp.exact_velocity(x)
    cost = 0.5 * float(x @ P @ x) + float(g @ x) + c0
    if cross_check:
        xc = qp.exact_velocity(clarabel_solve(w, settings))
        # agreement in the cost's own metric |L'(x - xc)| / |L' xc| (P = L L'): the Hessian's condition
        # number ~1e8 leaves weak directions of x that change the cost by ~1e-16 only, so the plain
        # |x - xc| / |xc| (also recorded) measures rounding there, not the solvers
        zx, zc = np.linalg.solve(w.Linv_T, x), np.linalg.solve(w.Linv_T, xc)
        agree = float(np.linalg.norm(zx - zc) / np.linalg.norm(zc))
        info.update(clarabel_x=xc, agreement=agree, agreement_x=float(np.linalg.norm(x - xc) / np.linalg.norm(xc)),
                    clarabel_cost=0.5 * float(xc @ P @ xc) + float(g @ xc) + c0)
        if agree > settings.agreement:
            raise SolverError(f"{settings.qp_solver.upper()} and Clarabel disagree on the effort QP: relative difference {agree:.3e} "
                              f"> {settings.agreement:g}")
    return qp, x, cost, info


def plan(model, q_initial, q_final, v_target, T=None, *, settings, traj, body=None, segments=None,
         cross_check=False, **_):
    """Minimum-effort spline swing (module docstring); ``T`` (s) or ``None``: the least cost on the
    ``data/laws.toml`` window grid. Cost ``int qdd' M(q_ref) qdd dt`` (kg m^2 rad^2/s^3)."""
    qI, qF, v, J, free = check_inputs(model, q_initial, q_final, v_target, traj.free)
    body = body if body is not None else dynamics.BodyParams.from_data(model)
    check_limits(qI, qF, v, J, free, settings)
    segments = settings.effort_segments if segments is None else int(segments)
    grid = None
    if T is None:
        Ts = T_grid(settings)
        sols = [solve_effort(model, body, qI, qF, v, J, free, Tk, segments, settings) for Tk in Ts]
        k = int(np.argmin([c for _, _, c, _ in sols]))
        grid = {"T": Ts, "cost": np.array([c for _, _, c, _ in sols])}
        T = float(Ts[k])
        if cross_check:
            sol = solve_effort(model, body, qI, qF, v, J, free, T, segments, settings, cross_check=True)
        else:
            sol = sols[k]
    else:
        sol = solve_effort(model, body, qI, qF, v, J, free, float(T), segments, settings, cross_check)
    qp, x, cost, info = sol
    info["T_grid"] = grid
    info["x"] = x
    return finish("effort", float(T), qI, qF, v, J, qp.spline.evaluator(qp.controls(x)), settings.extrapolation,
                  solver=settings.qp_solver.upper() + (" (cross-checked by Clarabel)" if cross_check else ""),
                  status="solved", tolerances=qp_tolerances(settings),
                  iterations=info["qp_iterations"], cost=cost,
                  cost_name="int qdd' M(q_ref) qdd dt (kg m^2 rad^2/s^3)", info=info)
