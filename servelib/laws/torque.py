"""Minimum weighted torque: ``min int_0^T tau' W tau dt`` by a Gauss-Newton sequential QP.

Choice of criterion: the torque itself (not the torque change of Uno, Kawato & Suzuki 1989,
Biol Cybern 61:89-101): the measured anchors (Elliott et al. 2003) are peak moments, and a
minimum-torque-change law needs torque rates, i.e. q'''', which makes the spline degree and the
linearisation one order higher with no measured quantity to set beside it. ``W = diag(1/scale^2)``
per joint group (``data/laws.toml`` [torque]) makes the integrand dimensionless.

``tau = servelib.dynamics.inverse_dynamics(q, qd, qdd)`` (the exact path of Sec. 5) at the
Gauss-Legendre nodes of the spline's knot intervals. Linearisation about the iterate (one batched
inverse-dynamics call of ``K (1 + 5 nf)`` samples for ``K`` nodes and ``nf`` free joints):

* ``d tau / d qdd = M(q)`` exactly: ``tau(q, qd, qdd + e_j) - tau(q, qd, qdd)`` (``tau`` is affine
  in ``qdd``);
* ``d tau / d q``: central differences, step ``fd_step_q`` (rad);
* ``d tau / d qd``: central differences, step ``fd_step_qd`` (rad/s; exact up to rounding since
  ``tau`` is quadratic in ``qd``).

Each Gauss-Newton step solves the convex QP ``min |r + R (x - x_k)|^2`` (``r = sqrt(w W) tau``)
under the effort law's linear constraints (from rest, theta^f, Eq. 25, ranges, speed caps), on a
chain with an elbow the bound on the trunk-referenced external rotation linearised about the
iterate (:class:`~servelib.laws.common.ExternalRotationBound`, ``data/laws.toml``
limits.external_rotation_factor), and a
trust region ``|x - x_k|_inf <= Delta`` merged into the control-point box rows, in whitened
variables (:class:`~servelib.laws.common.WhitenedQP`: unit Hessian, dense ``A`` pattern). The
subproblem solver is DAQP (``data/laws.toml`` qp.solver; dual active set, warm-started from the
iterate's nearly active rows; 5-10 ms per step against OSQP's 60-130 ms with polishing and the
active-set refinement it needs when polishing fails). With ``qp.solver = "osqp"``: OSQP on the
whitened problem, set up once, only ``A``, ``q``, ``l``, ``u`` updated per iterate.
Steps are accepted when the actual reduction is at least 0.1 of the predicted one; ``Delta`` is
quartered below 0.25 and doubled above 0.75 at the boundary. Converged when an accepted step
changes the cost by less than ``cost_rtol`` (relative) and no control point by more than
``step_tol`` (rad), or when the QP model's minimiser lies strictly inside the trust region and
predicts a relative reduction below ``cost_rtol`` (first-order stationarity of the constrained
Gauss-Newton model; ``info["stop"]`` says which; ``final_step`` is the last accepted step). The start is the effort law's solution at the same ``T`` and spline. ``T`` not given: the
effort law's choice (``data/laws.toml`` torque.T_rule, where the reason is given) or the grid.
"""

from __future__ import annotations

import numpy as np

from servelib import dynamics
from servelib.errors import SolverError
from servelib.laws.common import (LIMIT_ATOL, ExternalRotationBound, T_grid, check_inputs, check_limits, daqp_solve,
                                  finish, osqp_setup, osqp_solve, qp_tolerances, whiten, with_rows)
from servelib.laws.effort import solve_effort


class _Problem:
    """Quadrature, basis matrices and the linearised residual of one serve at fixed ``T``."""

    def __init__(self, model, body, qp, settings, hip=None, T=None):
        self.model, self.body, self.qp, self.s = model, body, qp, settings
        t, w = qp.spline.quadrature(settings.gauss_points)
        self.t, self.w = t, w
        self.a = None if hip is None else hip.a_root(t, T)             # the hip drive's acceleration
        self.Bc = [qp.spline.basis(t, k) for k in range(3)]          # on the control points
        self.B = [B @ qp.E for B in self.Bc]                           # on the interior ones
        self.idx = np.flatnonzero(qp.free)
        self.sw = np.sqrt(w)[:, None] * np.sqrt(settings.W)[None, :]   # (K, 12)

    def states(self, x):
        C = self.qp.controls(x)
        return [B @ C for B in self.Bc]

    def residual(self, x):
        q, qd, qdd = self.states(x)
        tau = dynamics.inverse_dynamics(self.model, self.body, q, qd, qdd, self.a).tau
        return (self.sw * tau).ravel()

    def linearise(self, x):
        """``(r, R)``: residual (12K,) and its Jacobian (12K, nf n) in the control points."""
        q, qd, qdd = self.states(x)
        K, nf, s = q.shape[0], self.idx.size, self.s
        NJ = self.model.n_joints
        E = np.zeros((nf, NJ))
        E[np.arange(nf), self.idx] = 1.0
        hq, hv = s.fd_step_q, s.fd_step_qd

        def rep(a):
            return np.repeat(a[:, None, :], 1 + 5 * nf, axis=1)

        Q, V, A = rep(q), rep(qd), rep(qdd)
        A[:, 1:1 + nf] += E
        Q[:, 1 + nf:1 + 2 * nf] += hq * E
        Q[:, 1 + 2 * nf:1 + 3 * nf] -= hq * E
        V[:, 1 + 3 * nf:1 + 4 * nf] += hv * E
        V[:, 1 + 4 * nf:] -= hv * E
        a = None if self.a is None else np.repeat(self.a, 1 + 5 * nf, axis=0)
        tau = dynamics.inverse_dynamics(self.model, self.body, Q.reshape(-1, NJ), V.reshape(-1, NJ),
                                        A.reshape(-1, NJ), a).tau.reshape(K, 1 + 5 * nf, NJ)
        t0 = tau[:, 0]
        dM = tau[:, 1:1 + nf] - t0[:, None]                                          # (K, nf, 12)
        dQ = (tau[:, 1 + nf:1 + 2 * nf] - tau[:, 1 + 2 * nf:1 + 3 * nf]) / (2 * hq)
        dV = (tau[:, 1 + 3 * nf:1 + 4 * nf] - tau[:, 1 + 4 * nf:]) / (2 * hv)
        B0, B1, B2 = self.B
        # d tau_k / d c_{a,i} = dQ[k, a] B0[k, i] + dV[k, a] B1[k, i] + dM[k, a] B2[k, i]
        R = (np.einsum("kam,ki->kmai", dQ, B0) + np.einsum("kam,ki->kmai", dV, B1)
             + np.einsum("kam,ki->kmai", dM, B2))
        R = (self.sw[:, :, None, None] * R).reshape(K * NJ, nf * B0.shape[1])
        return (self.sw * t0).ravel(), R


def solve_torque(model, body, qI, qF, v, J, free, T, segments, settings, x0=None, warm=True, hip=None):
    """Gauss-Newton SQP at fixed ``T`` (module docstring). Returns ``(qp, x, cost, info)``."""
    s = settings
    qp, xe, cost_e, info_e = solve_effort(model, body, qI, qF, v, J, free, T, segments, s)
    x = xe if x0 is None else np.asarray(x0, float)
    pr = _Problem(model, body, qp, s, hip, T)
    er = ExternalRotationBound(model, qp, s) if np.isfinite(s.er_max) else None
    rows = None if er is None else er.rows(x)
    r, R = pr.linearise(x)
    f = float(r @ r)
    box = slice(qp.n_eq, qp.n_eq + qp.n_box)
    lo_box, hi_box = qp.l[box].copy(), qp.u[box].copy()
    l, u = qp.l.copy(), qp.u.copy()
    prob, prob_shape = None, None
    delta = s.trust_radius
    history, step, converged, it, n_qp, stop, qp_iters, n_osqp = [f], np.inf, False, 0, 0, "", 0, 0
    n_relaxed = 0
    while it < s.max_iter:
        it += 1
        H = 2.0 * R.T @ R / f
        H += 1e-12 * np.trace(H) / H.shape[0] * np.eye(H.shape[0])   # keeps the Cholesky defined
        g = 2.0 * R.T @ (r - R @ x) / f
        l[box], u[box] = np.maximum(lo_box, x - delta), np.minimum(hi_box, x + delta)
        what = f"the torque law's Gauss-Newton step {it} (T = {T:g} s)"
        qk, lk, uk = (qp, l, u) if rows is None else with_rows(qp, l, u, *rows)
        if s.qp_solver == "daqp":
            xn, qinfo = daqp_solve(H, g, qk, what, s, l=lk, u=uk, x0=x if warm else None, infeasible_ok=rows is not None)
            qp_iters += qinfo["iterations"]
            if xn is None:
                # the linearised bound leaves the trust region empty (DAQP: infeasible, or cycling on
                # it): the rows x already violates may not grow (x itself is feasible then), the
                # others hold as they are
                G, h = rows
                qk, lk, uk = with_rows(qp, l, u, G, np.where(h < 1e29, np.maximum(h, G @ x), h))
                n_relaxed += 1
                xn, qinfo = daqp_solve(H, g, qk, what, s, l=lk, u=uk, x0=x if warm else None, infeasible_ok=True)
                qp_iters += qinfo["iterations"]
            if xn is None:
                # DAQP cycles among the nearly dependent bound rows of neighbouring nodes: this step by
                # OSQP on the whitened problem (unit Hessian), which keeps no active set
                w = whiten(H, g, qk, l=lk.copy(), u=uk.copy())
                xn, _ = osqp_solve(osqp_setup(w, s), w, what, s, require_polish=False)
                n_osqp += 1
        else:
            w = whiten(H, g, qk, l=lk.copy(), u=uk.copy())
            if prob is None or prob_shape != w.A.shape:
                prob, prob_shape = osqp_setup(w, s), w.A.shape   # set up once per row count; then update A, q, l, u
            else:
                prob.update(Ax=w.A.T.ravel(), q=w.g, l=w.l, u=w.u)
            xn, _ = osqp_solve(prob, w, what, s, require_polish=False)
        n_qp += 1
        dx = xn - x
        m_new = float(np.sum((r + R @ dx) ** 2))
        pred = f - m_new
        rn = pr.residual(xn)
        fn = float(rn @ rn)
        if er is not None and er.violation(xn) > s.er_atol and pred <= s.cost_rtol * f:
            # converged on a linearisation of the external-rotation bound that the new iterate leaves
            # (a node flexed past events.mer_min_elbow_flexion since): take the step, linearise again
            x, step = xn, float(np.max(np.abs(dx)))
            r, R = pr.linearise(x)
            f, rows = float(r @ r), er.rows(xn)
            history.append(f)
            continue
        if pred <= s.cost_rtol * f and np.max(np.abs(dx)) < 0.99 * delta:
            # the model's own minimiser lies inside the trust region and promises less than cost_rtol:
            # x is stationary to that tolerance (first-order measure of constrained Gauss-Newton)
            converged = True
            stop = f"model stationary: predicted relative reduction {pred / f:.1e} < cost_rtol, step inside the trust region"
            if fn < f or (er is not None and er.violation(x) > s.er_atol):   # (x may be a restoration step)
                step, x, f = float(np.max(np.abs(dx))), xn, fn
                history.append(f)
            x = qp.exact_velocity(x)
            break
        rho = (f - fn) / pred
        if rho < 0.25:
            delta *= 0.25
        elif rho > 0.75 and np.max(np.abs(dx)) > 0.99 * delta:
            delta *= 2.0
        if rho > 0.1:
            step = float(np.max(np.abs(dx)))
            rel = (f - fn) / f
            x = xn
            r, R = pr.linearise(x)
            f = float(r @ r)
            history.append(f)
            if er is not None:
                rows = er.rows(x)
            if rel < s.cost_rtol and step < s.step_tol and (er is None or er.violation(x) <= s.er_atol):
                stop = f"relative cost change {rel:.1e} < cost_rtol and step {step:.1e} rad < step_tol"
                x = qp.exact_velocity(x)
                converged = True
                break
        if delta < s.trust_min:
            raise SolverError(f"torque law: trust radius {delta:.2e} rad below trust_min {s.trust_min:g} after "
                              f"{it} iterations (T = {T:g} s) without convergence")
    Ax = qp.A @ x
    viol = float(np.max(np.maximum(qp.l - Ax, 0.0) + np.maximum(Ax - qp.u, 0.0)))
    if viol > LIMIT_ATOL:
        raise SolverError(f"torque law: the converged swing violates a range or speed cap by {viol:.2e} "
                          f"(rad or rad/s, allowed {LIMIT_ATOL:g})")
    if not converged:
        raise SolverError(f"torque law: not converged in max_iter = {s.max_iter} Gauss-Newton iterations "
                          f"(T = {T:g} s; last step {step:.2e} rad, cost {f:.6g})")
    er_viol = 0.0 if er is None else er.violation(x)
    if er_viol > s.er_atol:
        raise SolverError(f"torque law: the converged swing rotates the shoulder {np.rad2deg(er_viol):.2e} deg past "
                          f"the external-rotation bound (allowed {np.rad2deg(s.er_atol):.3g} deg, limits.external_rotation_atol)")
    info = {"iterations": it, "qp_solves": n_qp, "final_step": step, "stop": stop, "history": np.array(history),
            "start_cost_effort": cost_e, "trust_radius": delta, "segments": int(segments),
            "qp_iterations": qp_iters, "osqp_steps": n_osqp, "er_relaxed_steps": n_relaxed, "effort_x": xe,
            "er_max": s.er_max, "er_violation": er_viol}
    return qp, x, f, info


def effort_T(model, body, qI, qF, v, J, free, segments, settings) -> float:
    """The duration the effort law chooses (its least cost on the window grid), s."""
    costs = [solve_effort(model, body, qI, qF, v, J, free, Tk, segments, settings)[2] for Tk in T_grid(settings)]
    return float(T_grid(settings)[int(np.argmin(costs))])


def plan(model, q_initial, q_final, v_target, T=None, *, settings, traj, body=None, segments=None, hip=None, **_):
    """Minimum-torque swing (module docstring); ``T`` (s) or ``None``: by ``data/laws.toml``
    torque.T_rule, the effort law's choice (default) or the least torque cost on the window grid. Cost ``int tau' W tau dt`` (s, W in 1/(N m)^2) by the quadrature."""
    qI, qF, v, J, free = check_inputs(model, q_initial, q_final, v_target, traj.free)
    body = body if body is not None else dynamics.BodyParams.from_data(model)
    check_limits(qI, qF, v, J, free, settings)
    segments = settings.torque_segments if segments is None else int(segments)
    grid = None
    if T is None and settings.torque_T == "grid":
        Ts = T_grid(settings)
        sols = [solve_torque(model, body, qI, qF, v, J, free, Tk, segments, settings, hip=hip) for Tk in Ts]
        k = int(np.argmin([c for _, _, c, _ in sols]))
        grid = {"T": Ts, "cost": np.array([c for _, _, c, _ in sols])}
        T, sol = float(Ts[k]), sols[k]
    else:
        if T is None:       # the effort law's choice (data/laws.toml torque.T_rule)
            T = effort_T(model, body, qI, qF, v, J, free, segments, settings)
        sol = solve_torque(model, body, qI, qF, v, J, free, float(T), segments, settings, hip=hip)
    qp, x, cost, info = sol
    info["T_grid"] = grid
    info["x"] = x
    return finish("torque", float(T), qI, qF, v, J, qp.spline.evaluator(qp.controls(x)), settings.extrapolation,
                  solver=f"Gauss-Newton SQP, {settings.qp_solver.upper()} subproblems", status="converged",
                  tolerances={"cost_rtol": settings.cost_rtol, "step_tol": settings.step_tol,
                              "fd_step_q": settings.fd_step_q, "fd_step_qd": settings.fd_step_qd,
                              **qp_tolerances(settings)},
                  iterations=info["iterations"], cost=cost, cost_name="int tau' W tau dt (s), Gauss-Legendre",
                  info=info)
