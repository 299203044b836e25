"""Minimum jerk (Flash & Hogan 1985, J Neurosci 5:1688-1703) from rest to theta^f with the impact
velocity of Eq. 25, in closed form through its KKT system.

Problem (angles rad, ``s = t / T``): minimise ``int_0^T |d^3 q/dt^3|^2 dt`` over the free joints
subject to ``q(0) = theta^I``, ``dq/dt(0) = d^2q/dt^2(0) = 0`` (from rest), ``q(T) = theta^f``,
``J_f dq/dt(T) = v`` (Eq. 25; 3 rows coupling the joints) and, by default, ``d^2q/dt^2(T) = 0``.

The Euler-Lagrange equation ``q^(6) = 0`` makes every joint a quintic; with the rest conditions
``q_j(s) = theta^I_j + b3 s^3 + b4 s^4 + b5 s^5`` and the cost is
``T^-5 sum_j b_j' H b_j`` with ``H = int_0^1 g g' ds``, ``g = (6, 24 s, 60 s^2)``. The constraints
are linear in ``b``: ``(1, 1, 1) b_j = Delta_j``; ``(6, 12, 20) b_j = 0`` (zero final acceleration);
``T^-1 sum_j J_ij (3, 4, 5) b_j = v_i``. One linear KKT solve gives ``b`` and the multipliers.

Final acceleration: ``"zero"`` (default, ``data``-free choice stated here): the joint speeds peak at
impact, as a throw's distal speeds do (the racket head is fastest at impact); it also makes the
one-joint rest-to-rest limit the textbook quintic ``10 s^3 - 15 s^4 + 6 s^5``. ``"free"``: the
natural boundary condition of the variational problem instead.
"""

from __future__ import annotations

import numpy as np

from servelib.errors import InputError, SolverError
from servelib.laws.common import T_grid, check_inputs, finish

FINAL_ACCELERATION = ("zero", "free")
_GX, _GW = np.polynomial.legendre.leggauss(4)
_GS, _GW = 0.5 * (_GX + 1.0), 0.5 * _GW
#: H = int_0^1 g g' ds with g = (6, 24 s, 60 s^2), exact by 4-point Gauss-Legendre (degree 4).
_G = np.stack([6.0 + 0 * _GS, 24.0 * _GS, 60.0 * _GS**2])
H_JERK = (_G * _GW) @ _G.T


def quintic_kkt(delta, T, J, v, final_acceleration: str = "zero"):
    """Solve the minimum-jerk KKT system for ``nf`` joints, for problems on leading axes.

    Parameters
    ----------
    delta : array (..., nf)
        ``theta^f - theta^I`` of the joints, rad.
    T : float or array (...)
        Duration, s.
    J : array (..., m, nf)
        Velocity-constraint matrix (the racket-head Jacobian columns, m/rad), ``J dq/dt(T) = v``.
    v : array (..., m)
        Prescribed ``J dq/dt(T)``, m/s.
    final_acceleration : ``"zero"`` or ``"free"``.

    The leading axes of the inputs broadcast (one problem: none; a grid of ``T``; one problem per
    sample); every problem is one matrix of a batched ``numpy.linalg.solve``. Constraint rows: per
    joint ``(1, 1, 1) b_j = Delta_j`` then (zero final acceleration) ``(6, 12, 20) b_j = 0``, then
    the ``m`` velocity rows.

    Returns
    -------
    b : ndarray (..., nf, 3)
        ``(b3, b4, b5)`` per joint, rad (``q = theta^I + b3 s^3 + b4 s^4 + b5 s^5``).
    nu : ndarray (..., m)
        Multipliers of the velocity rows.
    cost : float or ndarray (...)
        ``int_0^T |d^3q/dt^3|^2 dt``, rad^2/s^5 (a float for one problem).
    """
    if final_acceleration not in FINAL_ACCELERATION:
        raise InputError(f"final_acceleration must be one of {FINAL_ACCELERATION}, got {final_acceleration!r}")
    delta = np.atleast_1d(np.asarray(delta, float))
    J = np.asarray(J, float)
    J = J.reshape(1, -1) if J.ndim < 2 else J
    v = np.atleast_1d(np.asarray(v, float))
    T = np.asarray(T, float)
    nf, m = delta.shape[-1], J.shape[-2]
    lead = np.broadcast_shapes(delta.shape[:-1], T.shape, J.shape[:-2], v.shape[:-1])
    per = 2 if final_acceleration == "zero" else 1
    nc = nf * per + m
    nvar = 3 * nf
    A = np.zeros(lead + (nc, nvar))
    rhs = np.zeros(lead + (nvar + nc,))
    for j in range(nf):
        A[..., per * j, 3 * j:3 * j + 3] = 1.0
        rhs[..., nvar + per * j] = delta[..., j]
        if per == 2:
            A[..., per * j + 1, 3 * j:3 * j + 3] = (6.0, 12.0, 20.0)
    Jb = np.broadcast_to(J, lead + (m, nf))
    A[..., per * nf:, :] = (Jb[..., None] * np.array([3.0, 4.0, 5.0]) / T[..., None, None, None]).reshape(
        lead + (m, nvar))
    rhs[..., nvar + per * nf:] = v
    # the rows of one joint leave b_j one direction (two with a free final acceleration) on which
    # (3, 4, 5) is not zero, so A has full row rank exactly when J does
    rank = np.linalg.matrix_rank(Jb) if nf >= m else np.zeros(lead, int)
    if np.any(rank < m):
        raise SolverError(f"minimum-jerk constraints are rank deficient (J of rank {int(np.min(rank))} < {m}): "
                          "J restricted to the free joints must have full row rank")
    K = np.zeros(lead + (nvar + nc, nvar + nc))
    K[..., :nvar, :nvar] = np.kron(np.eye(nf), 2.0 * H_JERK)
    K[..., :nvar, nvar:] = np.swapaxes(A, -1, -2)
    K[..., nvar:, :nvar] = A
    z = np.linalg.solve(K, rhs[..., None])[..., 0]
    b = z[..., :nvar].reshape(lead + (nf, 3))
    cost = np.einsum("...ja,ab,...jb->...", b, H_JERK, b) / T**5
    return b, z[..., nvar + nc - m:], (float(cost) if cost.ndim == 0 else cost)


def quintic_values(q_initial, b, T, s):
    """Angles, rates, accelerations of minimum-jerk swings at normalised times ``s = t / T``, for
    swings on leading axes: ``q = theta^I + (b3 s^3 + b4 s^4 + b5 s^5)`` per joint.

    ``q_initial``: (..., n_joints) rad; ``b``: (..., n_joints, 3) rad, ``(b3, b4, b5)`` per joint
    (0 on the joints the law does not move); ``T``: float or (...) s; ``s``: (M,). Returns ``(q, qd,
    qdd)`` in rad, rad/s, rad/s^2, each (..., M, n_joints).
    """
    S = np.asarray(s, float)[:, None]
    Tn = np.asarray(T, float)[..., None, None]
    b3, b4, b5 = (np.asarray(b, float)[..., None, :, k] for k in range(3))
    q = np.asarray(q_initial, float)[..., None, :] + (b3 * S**3 + b4 * S**4 + b5 * S**5)
    qd = (3 * b3 * S**2 + 4 * b4 * S**3 + 5 * b5 * S**4) / Tn
    qdd = (6 * b3 * S + 12 * b4 * S**2 + 20 * b5 * S**3) / Tn**2
    return q, qd, qdd


def _evaluator(qI, idx, b, T):
    full = np.zeros((qI.size, 3))
    full[idx] = b
    return lambda t: quintic_values(qI, full, T, np.asarray(t, float) / T)


def plan(model, q_initial, q_final, v_target, T=None, *, settings, traj, body=None,
         final_acceleration: str = "zero", **_):
    """Minimum-jerk swing (module docstring). ``T`` (s) or ``None``: the least cost on the
    ``data/laws.toml`` window grid. Cost ``int |q'''|^2 dt`` (rad^2/s^5). Limits are not enforced
    (a kinematic law; :mod:`servelib.laws.effort` and :mod:`~servelib.laws.torque` enforce them)."""
    qI, qF, v, J, free = check_inputs(model, q_initial, q_final, v_target, traj.free)
    idx = np.flatnonzero(free)
    grid = None
    if T is None:
        Ts = T_grid(settings)
        costs = quintic_kkt((qF - qI)[idx], np.asarray(Ts, float), J[:, idx], v, final_acceleration)[2]
        T = float(Ts[int(np.argmin(costs))])
        grid = {"T": Ts, "cost": costs}
    b, nu, cost = quintic_kkt((qF - qI)[idx], float(T), J[:, idx], v, final_acceleration)
    return finish("min_jerk", float(T), qI, qF, v, J, _evaluator(qI, idx, b, float(T)), settings.extrapolation,
                  solver="closed form KKT (numpy.linalg.solve)", status="solved", tolerances={},
                  iterations=0, cost=cost, cost_name="int |q'''|^2 dt (rad^2/s^5)",
                  info={"b": b, "multipliers": nu, "final_acceleration": final_acceleration, "T_grid": grid})
