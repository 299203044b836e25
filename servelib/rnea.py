"""Recursive Newton-Euler inverse dynamics written once for numpy arrays and CasADi symbols.

The same function :func:`newton_euler` evaluates a :class:`~servelib.kinematics.ChainModel` with
the mass properties of :class:`~servelib.dynamics.BodyParams` on

* numpy arrays: every joint coordinate is an array of samples (shape ``(N,)``), so one call
  evaluates ``N`` states;
* CasADi ``SX``/``MX`` scalars: the call builds the expression graph that the predictive law
  (:mod:`servelib.laws.predictive`) differentiates exactly.

Only ``+``, ``-``, ``*``, ``sin`` and ``cos`` of scalars are used (vectors are lists of three
scalars, rotations lists of three rows); products with constant zeros of the chain tables (the
coordinate axes, the offsets) are skipped, so the symbolic graph stays small.

Recursion (world frame, chain order ``j = 0 .. n-1``; Featherstone 2008, 'Rigid Body Dynamics
Algorithms', Springer, Ch. 5, in its vector form): ``d_j = R_{j-1} p0_j``, ``o_j = o_{j-1} + d_j``,
``a_j = a_{j-1} + alpha_{j-1} x d_j + omega_{j-1} x (omega_{j-1} x d_j)`` (origin acceleration,
starting from ``a_root - g`` so that gravity and a prescribed root acceleration enter every body as
an acceleration of the base), ``n_j = R_{j-1} R0_j axis_j``, ``R_j = R_{j-1} R0_j Rot(axis_j, q_j)``,
``omega_j = omega_{j-1} + n_j qd_j``, ``alpha_j = alpha_{j-1} + n_j qdd_j + omega_{j-1} x n_j qd_j``.
Each body (on the frame of its joint): ``F = m a_G``, ``N = I alpha + omega x I omega`` with
``I = R I_body R'``. Backward: the wrench of the distal bodies about the world origin
``(f, M)`` is accumulated tip to root and ``tau_j = n_j . (M - o_j x f)``, the same sign as
:func:`servelib.dynamics.inverse_dynamics` (the torque the actuator exerts on the distal bodies
about ``+n_j``).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np

from servelib.errors import InputError


def _is_symbolic(x) -> bool:
    mod = type(x).__module__
    return mod.startswith("casadi")


def _trig(x):
    if _is_symbolic(x):
        import casadi

        return casadi.sin(x), casadi.cos(x)
    return np.sin(x), np.cos(x)


def _nz(c) -> bool:
    return not (isinstance(c, (int, float, np.floating)) and float(c) == 0.0)


def _add(a, b):
    """``a + b`` skipping exact constant zeros."""
    if not _nz(a):
        return b
    if not _nz(b):
        return a
    return a + b


def _mul(a, b):
    """``a * b`` skipping exact constant zeros and ones."""
    if not _nz(a) or not _nz(b):
        return 0.0
    if isinstance(a, (int, float, np.floating)) and float(a) == 1.0:
        return b
    if isinstance(b, (int, float, np.floating)) and float(b) == 1.0:
        return a
    return a * b


def _dot(u, v):
    out = 0.0
    for a, b in zip(u, v):
        out = _add(out, _mul(a, b))
    return out


def _vadd(u, v):
    return [_add(a, b) for a, b in zip(u, v)]


def _vsub(u, v):
    return [_add(a, _mul(-1.0, b)) for a, b in zip(u, v)]


def _vscale(u, s):
    return [_mul(a, s) for a in u]


def _cross(u, v):
    return [_add(_mul(u[1], v[2]), _mul(-1.0, _mul(u[2], v[1]))),
            _add(_mul(u[2], v[0]), _mul(-1.0, _mul(u[0], v[2]))),
            _add(_mul(u[0], v[1]), _mul(-1.0, _mul(u[1], v[0])))]


def _matvec(R, v):
    return [_dot(R[i], v) for i in range(3)]


def _matTvec(R, v):
    return [_dot([R[0][i], R[1][i], R[2][i]], v) for i in range(3)]


def _matmul(A, B):
    return [[_dot(A[i], [B[0][j], B[1][j], B[2][j]]) for j in range(3)] for i in range(3)]


def _const(M):
    """A constant numpy matrix or vector as nested lists of floats."""
    return np.asarray(M, float).tolist()


@dataclass(frozen=True)
class ChainTables:
    """The constants of one chain and its bodies for :func:`newton_euler` (chain order)."""

    numbers: tuple        # joint number of each chain position
    p0: tuple             # (3,) offsets, m
    R0: tuple             # (3, 3) pre-rotations or None
    axis: tuple           # (3,) local unit axes
    K: tuple              # (K, K^2) of each axis
    body_at: dict         # chain position -> body index
    mass: tuple           # kg
    com: tuple            # (3,) m, body frame
    inertia: tuple        # (3, 3) kg m^2 about the COM, body frame
    g: tuple              # (3,) m/s^2
    r_hip: tuple          # (3,) m
    head_local: tuple     # (3,) m, tip-body frame
    n_joints: int


def tables(model, body) -> ChainTables:
    """:class:`ChainTables` of ``model`` (ChainModel) with ``body`` (BodyParams)."""
    if len(body.masses) != len(model.bodies):
        raise InputError(f"body has {len(body.masses)} bodies but the chain {model.name!r} has "
                         f"{len(model.bodies)} ({', '.join(model.bodies)})")
    order = list(model.chain_order)
    body_at = {order.index(model.body_frame_joint[b]): k for k, b in enumerate(model.bodies)}
    Ks = []
    for jt in model.joints:
        a = np.asarray(jt.axis, float)
        K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        Ks.append((_const(K), _const(K @ K)))
    return ChainTables(
        numbers=tuple(jt.number for jt in model.joints),
        p0=tuple(_const(jt.p0) for jt in model.joints),
        R0=tuple(None if np.array_equal(np.asarray(jt.R0, float), np.eye(3)) else _const(jt.R0)
                 for jt in model.joints),
        axis=tuple(_const(jt.axis) for jt in model.joints), K=tuple(Ks), body_at=body_at,
        mass=tuple(float(m) for m in body.masses), com=tuple(_const(c) for c in body.com_local),
        inertia=tuple(_const(i) for i in body.inertia_local), g=tuple(float(x) for x in body.g),
        r_hip=tuple(float(x) for x in model.r_hip_B), head_local=tuple(_const(model.head_local)),
        n_joints=model.n_joints)


def newton_euler(tb: ChainTables, q, qd, qdd, a_root=None):
    """Joint torques, racket-head position and velocity by the recursion of the module docstring.

    Parameters
    ----------
    tb : ChainTables
        From :func:`tables`.
    q, qd, qdd : sequence of n_joints scalars
        Joint angles (rad), rates (rad/s), accelerations (rad/s^2) in joint-number order; each a
        float, a numpy array of samples or a CasADi scalar.
    a_root : sequence of 3 scalars, optional
        Prescribed world acceleration of the root (hip), m/s^2.

    Returns
    -------
    tau : list of n_joints scalars
        N m, joint-number order.
    r_head, v_head : list of 3 scalars
        Racket-head centre (m) and its velocity ``J qd`` (m/s), world frame.
    """
    n = tb.n_joints
    if not (len(q) == len(qd) == len(qdd) == n):
        raise InputError(f"q, qd and qdd must each have {n} entries, got {len(q)}, {len(qd)}, {len(qdd)}")
    R = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    o = list(tb.r_hip)
    acc = [-x for x in tb.g] if a_root is None else [_add(a_root[i], -tb.g[i]) for i in range(3)]
    w, al, vo = [0.0] * 3, [0.0] * 3, [0.0] * 3
    axes, origins, bodies = [None] * n, [None] * n, {}
    for j in range(n):
        num = tb.numbers[j] - 1
        p0 = tb.p0[j]
        if any(_nz(c) for c in p0):
            d = _matvec(R, p0)
            o = _vadd(o, d)
            acc = _vadd(acc, _vadd(_cross(al, d), _cross(w, _cross(w, d))))
            vo = _vadd(vo, _cross(w, d))
        Rpre = R if tb.R0[j] is None else _matmul(R, tb.R0[j])
        nj = _matvec(Rpre, tb.axis[j])
        s, c = _trig(q[num])
        K, K2 = tb.K[j]
        RK, RK2 = _matmul(Rpre, K), _matmul(Rpre, K2)
        one_c = 1.0 - c
        R = [[_add(_add(Rpre[r][k], _mul(RK[r][k], s)), _mul(RK2[r][k], one_c)) for k in range(3)]
             for r in range(3)]
        u = _vscale(nj, qd[num])
        al = _vadd(_vadd(al, _vscale(nj, qdd[num])), _cross(w, u))
        w = _vadd(w, u)
        axes[j], origins[j] = nj, o
        if j in tb.body_at:
            bodies[j] = (tb.body_at[j], R, o, w, al, acc, vo)
    f, M = [0.0] * 3, [0.0] * 3
    tau_chain = [None] * n
    for j in range(n - 1, -1, -1):
        if j in bodies:
            k, Rb, ob, wb, alb, ab, _ = bodies[j]
            r = _matvec(Rb, tb.com[k])
            G = _vadd(ob, r)
            aG = _vadd(_vadd(ab, _cross(alb, r)), _cross(wb, _cross(wb, r)))
            F = _vscale(aG, tb.mass[k])
            Iw = _matvec(Rb, _matvec(tb.inertia[k], _matTvec(Rb, wb)))
            Ia = _matvec(Rb, _matvec(tb.inertia[k], _matTvec(Rb, alb)))
            N = _vadd(Ia, _cross(wb, Iw))
            f = _vadd(f, F)
            M = _vadd(M, _vadd(_cross(G, F), N))
        tau_chain[j] = _dot(axes[j], _vsub(M, _cross(origins[j], f)))
    tau = [None] * n
    for j in range(n):
        tau[tb.numbers[j] - 1] = tau_chain[j]
    _, Rt, ot, wt, _, _, vt = bodies[n - 1]
    rh = _matvec(Rt, tb.head_local)
    return tau, _vadd(ot, rh), _vadd(vt, _cross(wt, rh))


def inverse_dynamics(model, body, q, qd, qdd, a_root=None):
    """:func:`newton_euler` on numpy arrays ``(N, n_joints)`` (rad, rad/s, rad/s^2): returns
    ``(tau (N, n_joints) N m, r_head (N, 3) m, v_head (N, 3) m/s)``."""
    tb = tables(model, body)
    q, qd, qdd = (np.atleast_2d(np.asarray(x, float)) for x in (q, qd, qdd))
    cols = [[x[:, i] for i in range(x.shape[1])] for x in (q, qd, qdd)]
    ar = None if a_root is None else [np.broadcast_to(np.asarray(a_root, float), (q.shape[0], 3))[:, i]
                                      for i in range(3)]
    tau, rh, vh = newton_euler(tb, *cols, ar)
    N = q.shape[0]
    out = [np.broadcast_to(np.asarray(x, float), (N,)) for x in tau]
    return (np.stack(out, axis=1), np.stack([np.broadcast_to(x, (N,)) for x in rh], 1),
            np.stack([np.broadcast_to(x, (N,)) for x in vh], 1))


def import_casadi():
    """The ``casadi`` module, or :class:`~servelib.errors.SolverError` when it cannot load because
    this process loaded OpenSim first (or inherited the ``LD_LIBRARY_PATH`` that ``import opensim``
    sets): OpenSim 4.6's wheel bundles its own CasADi (3.6.5) under the
    library name of the ``casadi`` package's (``libcasadi.so.3.7``), and one process holds only one."""
    try:
        import casadi
    except ImportError as exc:
        if "opensim" in sys.modules or "opensim" in os.environ.get("LD_LIBRARY_PATH", ""):
            from servelib.errors import SolverError

            raise SolverError("CasADi cannot load in a process that has already loaded OpenSim, or whose "
                              "LD_LIBRARY_PATH names OpenSim's folder (OpenSim 4.6 bundles its own CasADi "
                              "under the same library name): run the predictive law in a process of its own") from exc
        raise
    return casadi


def casadi_function(model, body, name: str = "newton_euler"):
    """A ``casadi.Function`` ``(q, qd, qdd, a_root) -> (tau, r_head, v_head)`` (SX graph of
    :func:`newton_euler`; vectors of n_joints, n_joints, n_joints, 3 entries)."""
    casadi = import_casadi()

    tb = tables(model, body)
    n = tb.n_joints
    q, qd, qdd, ar = (casadi.SX.sym(s, k) for s, k in (("q", n), ("qd", n), ("qdd", n), ("a_root", 3)))
    tau, rh, vh = newton_euler(tb, [q[i] for i in range(n)], [qd[i] for i in range(n)],
                               [qdd[i] for i in range(n)], [ar[i] for i in range(3)])
    return casadi.Function(name, [q, qd, qdd, ar], [casadi.vertcat(*tau), casadi.vertcat(*rh), casadi.vertcat(*vh)],
                           ["q", "qd", "qdd", "a_root"], ["tau", "r_head", "v_head"])
