"""Forward-dynamics replay: the torques of Sec. 5 run forward reproduce the swing of Sec. 4.

Inverse dynamics gives ``tau(t) = M(q) qdd + h(q, qd)`` along the planned swing (Eqs. 26-31).
Integrating the equations of motion

    M(q) qdd = tau(t) - h(q, qd)

from the swing's initial state ``(q(0), qd(0))`` with that ``tau(t)`` must return the swing: the
final posture ``q(T)`` and the racket-head velocity at impact (Eq. 11). The pieces:

* :func:`servelib.dynamics.mass_matrix`: the joint-space inertia matrix by the
  composite-rigid-body algorithm (Featherstone 2008, Sec. 6.2).
* :func:`bias`: ``h(q, qd) = tau(q, qd, 0)``, :func:`servelib.dynamics.inverse_dynamics` at zero
  acceleration (Coriolis, centrifugal and gravity terms).
* :func:`replay`: classical fourth-order Runge-Kutta at a fixed step ``dt = T / n``, with
  ``tau(t)`` evaluated at the stage times ``t_n, t_n + dt/2, t_n + dt`` from the swing's analytic
  ``q, qd, qdd`` (:func:`servelib.trajectory.evaluate`) through servelib's inverse dynamics. The
  work ``W(t) = int tau . qd dt`` is integrated with the state, so the energy balance
  ``E_kin + E_pot`` change ``= W`` can be checked
  (:func:`servelib.dynamics.kinetic_energy`, :func:`servelib.dynamics.potential_energy`).

Units: SI; angles rad, torques N m, energies J. Joint vectors in the paper's order (``(..., 12)``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from servelib import trajectory
from servelib.dynamics import BodyParams, inverse_dynamics, kinetic_energy, mass_matrix, potential_energy
from servelib.errors import InputError, SolverError, as_finite_array, check_range
from servelib.kinematics import N_JOINTS, ChainModel, forward_kinematics, head_jacobian

#: Default RK4 step (s): ~300 steps over a 0.3 s swing.
DEFAULT_STEP = 1e-3
#: Most RK4 steps :func:`replay` accepts (about 10 s of computing on one core).
MAX_STEPS = 200_000


def bias(model: ChainModel, body: BodyParams, q, qd) -> np.ndarray:
    """``h(q, qd)`` (N, 12), N m: the torque at zero acceleration (Coriolis, centrifugal, gravity)."""
    q = np.atleast_2d(q)
    return inverse_dynamics(model, body, q, qd, np.zeros_like(q)).tau


def forward_acceleration(model: ChainModel, body: BodyParams, q, qd, tau) -> np.ndarray:
    """``qdd = M(q)^-1 (tau - h(q, qd))`` (N, 12), rad/s^2, for rows ``q, qd, tau`` (N, 12)."""
    q, qd, tau = (np.atleast_2d(np.asarray(x, float)) for x in (q, qd, tau))
    M = mass_matrix(model, body, q)
    rhs = tau - bias(model, body, q, qd)
    try:
        L = np.linalg.cholesky(M)
    except np.linalg.LinAlgError as exc:
        raise SolverError("the mass matrix is not positive definite at this posture (a singular chain "
                          "posture): forward dynamics undefined") from exc
    y = np.linalg.solve(L, rhs[..., None])
    return np.linalg.solve(np.swapaxes(L, -1, -2), y)[..., 0]


@dataclass(frozen=True)
class Replay:
    """A forward-dynamics replay of one swing.

    Attributes
    ----------
    dt : float
        RK4 step, s (``T / steps``).
    t : ndarray (steps + 1,)
        Step times, s.
    q, qd : ndarray (steps + 1, 12)
        Replayed joint angles (rad) and rates (rad/s).
    work : ndarray (steps + 1,)
        ``int_0^t tau . qd dt`` along the replay, J (integrated with the state).
    q_error : float
        ``max |q(T) - q_swing(T)|``, rad.
    qd_error : float
        ``max |qd(T) - qd_swing(T)|``, rad/s.
    v_head_error : float
        ``|v_head(T) - v_head,swing(T)|`` (Eq. 11), m/s.
    energy_error : float
        ``|E(T) - E(0) - W(T)|``, J (``E = E_kin + E_pot``).
    work_scale : float
        ``int |tau . qd| dt`` along the replay, J (a scale for ``energy_error``).
    """

    dt: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    work: np.ndarray
    q_error: float
    qd_error: float
    v_head_error: float
    energy_error: float
    work_scale: float


def _check_start(start, T) -> float:
    t0 = check_range("start", start, 0.0, float(T), "s")
    if t0 >= T:
        raise InputError(f"start must lie in [0, {float(T):g}) s (before the end of the swing), got {t0:g} s")
    return t0


def replay(model: ChainModel, body: BodyParams, swing: trajectory.Trajectory, step: float = DEFAULT_STEP,
           horizon: float | None = None, start: float = 0.0, initial=None) -> Replay:
    """Integrate ``M(q) qdd = tau(t) - h(q, qd)`` over the swing with classical RK4.

    Parameters
    ----------
    model, body : ChainModel, BodyParams
        The chain (with the serve's hip) and its bodies: those the torques were computed for.
    swing : Trajectory
        The planned swing (Sec. 4); ``tau(t)`` is its inverse dynamics at the RK4 stage times.
    step : float
        Largest RK4 step, s, in ``(0, horizon / 4]``; the step used is
        ``dt = horizon / ceil(horizon / step)``.
    horizon : float, optional
        Length of the replayed interval ``[start, start + horizon]``, s (``start + horizon <= T``);
        default up to the end of the swing ``T``.
    start : float
        Start time, s, in ``[0, T)``: the replay starts from the swing's state there.
    initial : (array_like, array_like), optional
        ``(q, qd)`` (12,) each, rad and rad/s, to start from instead of the swing's state (e.g. a
        perturbed one, to measure how the equations amplify deviations).

    Returns
    -------
    Replay
        The states at the step times and their errors against the swing at ``horizon``.

    Notes
    -----
    The replay is open loop: nothing pulls a deviation back to the swing, so the integration
    error made early is amplified by the growth of the equations' unstable modes (the
    linearisation about the swing has real eigenvalues of a few hundred 1/s here, from the
    small inertia of the arm's twist about its near-straight elbow). The errors at ``horizon``
    therefore fall as ``dt^4`` only while that amplification leaves them small.
    """
    if not isinstance(swing, trajectory.Trajectory):
        raise InputError(f"swing must be a servelib.trajectory.Trajectory, got {type(swing).__name__}")
    t0 = _check_start(start, swing.T)
    T = float(swing.T) - t0 if horizon is None else check_range("horizon", horizon, 0.0, float(swing.T) - t0, "s",
                                                                lo_open=True)
    step = check_range("step", step, 0.0, T / 4, "s", lo_open=True)
    steps = _steps(T, step)
    if initial is not None:
        initial = tuple(as_finite_array(nm, x, (N_JOINTS,)) for nm, x in zip(("initial q", "initial qd"), initial))
    return _replays(model, body, swing, [t0], [T], steps, initial)[0]


def _steps(horizon: float, step: float) -> int:
    """RK4 steps over ``horizon`` s with steps of at most ``step`` s (:data:`MAX_STEPS` at most)."""
    steps = math.ceil(horizon / step - 1e-9)
    if steps > MAX_STEPS:
        raise InputError(f"step must give at most {MAX_STEPS} RK4 steps over T = {horizon:g} s, got {steps}")
    return steps


def _replays(model: ChainModel, body: BodyParams, swing: trajectory.Trajectory, starts, horizons, steps: int,
             initial=None) -> list:
    """Classical RK4 of ``M(q) qdd = tau(t) - h(q, qd)`` (:func:`replay`) on several intervals
    ``[starts[i], starts[i] + horizons[i]]`` (s) of one swing at once, each in ``steps`` steps of
    ``horizons[i] / steps`` and from the swing's state at its start (or ``initial``, one interval):
    the intervals are the rows of every array operation. Returns one :class:`Replay` per interval."""
    t0, T = np.asarray(starts, float)[:, None], np.asarray(horizons, float)[:, None]   # (S, 1)
    S = t0.shape[0]
    dt = T / steps
    th = t0 + np.linspace(0.0, T[:, 0], 2 * steps + 1, axis=1)         # (S, 2 steps + 1): t_n and half steps
    qs, qds, qdds = (x.reshape(S, 2 * steps + 1, N_JOINTS) for x in trajectory.evaluate(swing, th.ravel()))
    tau = inverse_dynamics(model, body, qs.reshape(-1, N_JOINTS), qds.reshape(-1, N_JOINTS),
                           qdds.reshape(-1, N_JOINTS)).tau.reshape(qs.shape)  # tau(t) at every stage time

    def f(q, qd, k):
        return qd, forward_acceleration(model, body, q, qd, tau[:, k]), np.einsum("sj,sj->s", tau[:, k], qd)

    q, qd = np.empty((steps + 1, S, N_JOINTS)), np.empty((steps + 1, S, N_JOINTS))
    W = np.zeros((steps + 1, S))
    q[0], qd[0] = qs[:, 0], qds[:, 0]
    if initial is not None:
        q[0], qd[0] = initial
    h = dt[:, 0]
    for i in range(steps):
        k = 2 * i
        y0, v0 = q[i], qd[i]
        a1, b1, w1 = f(y0, v0, k)
        a2, b2, w2 = f(y0 + 0.5 * dt * a1, v0 + 0.5 * dt * b1, k + 1)
        a3, b3, w3 = f(y0 + 0.5 * dt * a2, v0 + 0.5 * dt * b2, k + 1)
        a4, b4, w4 = f(y0 + dt * a3, v0 + dt * b3, k + 2)
        q[i + 1] = y0 + dt / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        qd[i + 1] = v0 + dt / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        W[i + 1] = W[i] + h / 6.0 * (w1 + 2 * w2 + 2 * w3 + w4)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
        raise SolverError(f"the replay diverged (non-finite state) at step dt = {float(h.max()):g} s")
    return [_replay_of(model, body, float(h[j]), th[j, ::2], q[:, j], qd[:, j], W[:, j], qs[j], qds[j], tau[j])
            for j in range(S)]


def _replay_of(model, body, dt, t, q, qd, W, qs, qds, tau) -> Replay:
    """The :class:`Replay` of one interval: its states and their errors against the swing
    (``qs, qds, tau`` at the stage times) at its end."""
    ends = np.stack([q[0], q[-1], qs[-1]])
    st = forward_kinematics(model, ends)
    J = head_jacobian(model, st)
    v_rep, v_ref = J[1] @ qd[-1], J[2] @ qds[-1]
    kin = kinetic_energy(model, body, q[[0, -1]], qd[[0, -1]])
    pot = potential_energy(model, body, q[[0, -1]])
    power = np.abs(np.einsum("nj,nj->n", tau[::2], qd))
    return Replay(dt=dt, t=t, q=q, qd=qd, work=W,
                  q_error=float(np.abs(q[-1] - qs[-1]).max()), qd_error=float(np.abs(qd[-1] - qds[-1]).max()),
                  v_head_error=float(np.linalg.norm(v_rep - v_ref)),
                  energy_error=float(abs(kin[1] + pot[1] - kin[0] - pot[0] - W[-1])),
                  work_scale=float(np.trapezoid(power, dx=dt)))


def multiple_shooting(model: ChainModel, body: BodyParams, swing: trajectory.Trajectory, segment: float,
                      step: float = DEFAULT_STEP) -> list:
    """Replays of consecutive segments of the swing, each from the swing's state at its start.

    ``segment`` (s, in ``(0, T]``): segment length (the last one is shorter if ``T`` is no
    multiple of it, and is merged into the one before if it is under a quarter of ``segment``);
    ``step``: RK4 step, s. Returns the list of :class:`Replay`. With the open loop's growth held
    to a segment, every segment's end errors stay at the integration error of that segment.
    Segments of as many steps are integrated together (the rows of one RK4, :func:`replay`).
    """
    if not isinstance(swing, trajectory.Trajectory):
        raise InputError(f"swing must be a servelib.trajectory.Trajectory, got {type(swing).__name__}")
    T = float(swing.T)
    segment = check_range("segment", segment, 0.0, T, "s", lo_open=True)
    step = check_range("step", step, 0.0, None, "s", lo_open=True)
    starts = list(np.arange(0.0, T - 0.25 * segment, segment)) or [0.0]
    ends = starts[1:] + [T]
    groups: dict = {}
    for k, (a, b) in enumerate(zip(starts, ends)):
        groups.setdefault(_steps(b - a, min(step, (b - a) / 4)), []).append(k)
    out = [None] * len(starts)
    for steps, ks in groups.items():
        reps = _replays(model, body, swing, [starts[k] for k in ks], [ends[k] - starts[k] for k in ks], steps)
        for k, rep in zip(ks, reps):
            out[k] = rep
    return out


def linearisation(model: ChainModel, body: BodyParams, q, qd, tau, eps: float = 1e-6) -> np.ndarray:
    """``A = d(qd, qdd)/d(q, qd)`` (24, 24) of ``qdd = M^-1 (tau - h)`` at one state, by central
    differences of :func:`forward_acceleration` (step ``eps`` in rad and rad/s)."""
    q, qd, tau = (as_finite_array(nm, x, (N_JOINTS,)) for nm, x in (("q", q), ("qd", qd), ("tau", tau)))
    eps = check_range("eps", eps, 0.0, 1e-2, lo_open=True)
    n = 2 * N_JOINTS
    Q, V = np.repeat(q[None], 2 * n, 0), np.repeat(qd[None], 2 * n, 0)
    for j in range(n):
        X = Q if j < N_JOINTS else V
        X[2 * j, j % N_JOINTS] += eps
        X[2 * j + 1, j % N_JOINTS] -= eps
    a = forward_acceleration(model, body, Q, V, np.repeat(tau[None], 2 * n, 0))
    A = np.zeros((n, n))
    A[:N_JOINTS, N_JOINTS:] = np.eye(N_JOINTS)
    A[N_JOINTS:] = ((a[0::2] - a[1::2]) / (2.0 * eps)).T
    return A


def growth(model: ChainModel, body: BodyParams, swing: trajectory.Trajectory, start: float = 0.0,
           end: float | None = None, intervals: int = 300):
    """How much the open-loop equations amplify a deviation from the swing between two times.

    The state-transition matrix of the linearisation about the swing, ``Phi = prod_i
    expm(A(t_i) dt)`` over ``intervals`` equal intervals of ``[start, end]`` (``A`` at their
    midpoints, :func:`linearisation`; the product is second-order accurate in ``dt``). Returns
    ``(sigma, v, Phi)``: its largest singular value (the worst amplification of a state deviation
    ``(dq, dqd)``, rad and rad/s mixed), the unit deviation ``v`` (24,) that is amplified most,
    and ``Phi`` (24, 24).
    """
    from scipy.linalg import expm

    T = float(swing.T)
    a = _check_start(start, T)
    b = T if end is None else check_range("end", end, a, T, "s", lo_open=True)
    n = int(check_range("intervals", intervals, 1, 100_000))
    dt = (b - a) / n
    tm = a + (np.arange(n) + 0.5) * dt
    q, qd, qdd = trajectory.evaluate(swing, tm)
    tau = inverse_dynamics(model, body, q, qd, qdd).tau
    Phi = np.eye(2 * N_JOINTS)
    for i in range(n):
        Phi = expm(linearisation(model, body, q[i], qd[i], tau[i]) * dt) @ Phi
    _, sv, vt = np.linalg.svd(Phi)
    return float(sv[0]), vt[0], Phi


@dataclass(frozen=True)
class ShootingPath:
    """The segments of :func:`multiple_shooting` joined into one path (a "ghost" of the swing).

    Attributes
    ----------
    t : ndarray (K,)
        Step times, s, strictly increasing; every segment's steps without its last one (the next
        segment restarts there), and the last segment's final step ``T``.
    q : ndarray (K, 12)
        Replayed joint angles, rad; at each restart time the swing's own angles.
    restarts : ndarray (S,)
        Start times of the segments, s (``0`` first).
    q_error : float
        Largest ``|q_replay - q_swing|`` at the segments' ends, rad (the integration error the
        restarts hold the open loop to).
    """

    t: np.ndarray
    q: np.ndarray
    restarts: np.ndarray
    q_error: float


def shooting_path(model: ChainModel, body: BodyParams, swing: trajectory.Trajectory, segment: float,
                  step: float = DEFAULT_STEP) -> ShootingPath:
    """:func:`multiple_shooting` of ``swing`` (segments of ``segment`` s, RK4 step ``step`` s)
    joined into one :class:`ShootingPath`, for drawing the replayed chain beside the planned one."""
    segs = multiple_shooting(model, body, swing, segment, step)
    t = np.concatenate([s.t[:-1] for s in segs] + [segs[-1].t[-1:]])
    q = np.concatenate([s.q[:-1] for s in segs] + [segs[-1].q[-1:]])
    return ShootingPath(t=t, q=q, restarts=np.array([s.t[0] for s in segs]),
                        q_error=float(max(s.q_error for s in segs)))
