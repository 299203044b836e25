"""The aim solver (Sec. 3, Eqs. 19-21): the launch velocity of a given speed that lands the ball
on a court point, for any coefficient model.

Launch angles in radians: azimuth from +y toward +x, elevation above the horizontal; the launch
direction is ``(cos(el) sin(az), cos(el) cos(az), sin(el))`` (:func:`launch_direction`). The
vacuum closed form (:func:`vacuum_aim_angles`) starts Newton on the two angles over fast-path
flights (:mod:`servelib.aero.flight`); see :func:`solve_aim`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from servelib.aero.coefficients import AIM_AT, AeroParams, BallParams, check_spin, model_name
from servelib.aero.flight import NoLanding, check_r0, fast_accel, fast_landing, fast_landing_batch, per_ball
from servelib.errors import InputError, SolverError, as_finite_array, check_range

#: Launch elevations are kept within +-(pi/2 - this) rad in :func:`solve_aim` (away from vertical,
#: where the azimuth is undefined).
ELEVATION_MARGIN = 1e-3
#: Backtracking halvings of one Newton step, and evaluations of the Nelder-Mead closest-approach
#: search of an unreachable aim (bounds on the solver's loops).
BACKTRACK_STEPS = 12
CLOSEST_APPROACH_MAX_EVALUATIONS = 600
#: Newton polish of a converged aim (:func:`polish_aim`); numerical settings, not physics. The
#: Newton-Broyden iteration stops within ``aim.tolerance`` (0.1 um) of the aim at a point that
#: depends on its path (and so on last-bit round-off); a few Newton steps with a fresh
#: central-difference Jacobian bring it to the root itself (the landing on the aim to ~1e-14 m).
#: Iteration cap (quadratic convergence from within 0.1 um: 2 iterations).
POLISH_MAX_ITERATIONS = 8
#: Converged after a step below this (rad): the root is then known to round-off (the landing
#: carries ~1e-14 m of round-off, ~1e-15 rad through a Jacobian of ~30 m/rad).
POLISH_STEP_TOLERANCE = 1e-13
#: Central-difference step of the polish Jacobian (rad): O(h^2) truncation ~1e-12 relative and
#: eps / h round-off ~1e-10, which change only the rate of convergence, never the root.
POLISH_FD_STEP = 1e-6


@dataclass(frozen=True)
class AimSolution:
    """Launch velocity of a given speed that lands the ball on ``aim`` (fast path).

    Attributes
    ----------
    model, at : str
        Coefficient model; ``"landing"`` (centre at z = 0) or ``"bounce"`` (centre at z = R).
    r0, spin, aim : ndarray, (3,)
        Launch point (m), spin (rad/s), aim point on the court (m, z = 0).
    speed : float
        Launch speed (m/s).
    azimuth, elevation : float
        Launch angles (rad): azimuth from +y toward +x, elevation above the horizontal.
    launch_velocity : ndarray, (3,)
        ``speed (cos(el) sin(az), cos(el) cos(az), sin(el))`` (m/s).
    landing_point : ndarray, (3,)
        Where the fast path lands it (m): the landing (centre at z = 0) or, for ``at="bounce"``, the
        bounce point.
    miss : float
        ``|landing_point - aim|`` (m).
    iterations : int
        Newton (Broyden) iterations.
    trajectories : int
        Fast-path flights integrated.
    status : str
        ``"converged"``.
    polish_iterations : int
        Newton iterations of the polish onto the root (:func:`polish_aim`; 0: not polished, the
        point is the Newton-Broyden one within ``aim.tolerance``).
    """

    model: str
    at: str
    r0: np.ndarray
    spin: np.ndarray
    aim: np.ndarray
    speed: float
    azimuth: float
    elevation: float
    launch_velocity: np.ndarray
    landing_point: np.ndarray
    miss: float
    iterations: int
    trajectories: int
    status: str
    polish_iterations: int = 0


def launch_direction(azimuth, elevation) -> np.ndarray:
    """Unit launch direction for azimuth (from +y toward +x) and elevation (rad), array-likes of one
    broadcast shape (not empty); returns shape (..., 3)."""
    az, el = as_finite_array("azimuth", azimuth), as_finite_array("elevation", elevation)
    if az.size == 0 or el.size == 0:
        raise InputError(f"azimuth and elevation must not be empty, got shapes {az.shape} and {el.shape}")
    try:
        az, el = np.broadcast_arrays(az, el)
    except ValueError as exc:
        raise InputError(f"azimuth {az.shape} and elevation {el.shape} must broadcast to one shape") from exc
    return np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], -1)


def vacuum_aim_angles(r0, speed: float, aim, g: float, z_plane: float = 0.0):
    """Closed-form low (direct) launch angles ``(azimuth, elevation)`` (rad) of a vacuum parabola
    of ``speed`` (m/s) from ``r0`` through ``aim`` at height ``z_plane`` (m); ``None`` for the
    elevation when the aim is out of vacuum range.

    ``tan(el) = (V^2 - sqrt(V^4 - g (g D^2 + 2 dz V^2))) / (g D)``, ``D`` horizontal distance
    (> 0), ``dz = z_plane - r0_z``; ``r0`` (3,) and ``aim`` (2,) or (3,) array-likes, ``speed`` and
    ``g`` > 0.
    """
    r0 = as_finite_array("r0", r0, shape=(3,))
    aim = as_finite_array("aim", aim)
    if aim.shape not in ((2,), (3,)):
        raise InputError(f"aim must be a court point (x, y) or (x, y, z) in m, got shape {aim.shape}")
    speed = check_range("speed", speed, 0.0, None, "m/s", lo_open=True)
    g = check_range("g", g, 0.0, None, "m/s^2", lo_open=True)
    z_plane = check_range("z_plane", z_plane, None, None, "m")
    dx, dy = aim[0] - r0[0], aim[1] - r0[1]
    D = math.hypot(dx, dy)
    if not D > 0:
        raise InputError("aim must differ from r0 in (x, y): the horizontal distance D must be > 0 m")
    dz = z_plane - r0[2]
    V2 = speed * speed
    disc = V2 * V2 - g * (g * D * D + 2.0 * dz * V2)
    az = math.atan2(dx, dy)
    if disc < 0.0:
        return az, None
    return az, math.atan((V2 - math.sqrt(disc)) / (g * D))


def _check_aim(r0, speed, w0, aim, ball, aero):
    r0 = check_r0(r0, ball)
    speed = check_range("speed", speed, 0.0, aero.speed_max, "m/s", lo_open=True)
    w0 = check_spin("w0", w0, aero)
    aim = as_finite_array("aim", aim)
    if aim.shape == (2,):
        aim = np.array([aim[0], aim[1], 0.0])
    if aim.shape != (3,) or aim[2] != 0.0:
        raise InputError(f"aim must be a court point (x, y) or (x, y, 0) in m, got {aim.tolist()}")
    if aim[1] <= r0[1]:
        raise InputError(f"aim y = {aim[1]:g} m is behind the server (r0 y = {r0[1]:g} m): the aim "
                         "must lie farther toward the net, aim y > r0 y")
    return r0, speed, w0, aim


def aim_iterations(p, tol: float, max_iterations: int, h: float, el_max: float):
    """The Newton-Broyden iteration of :func:`solve_aim` on the launch angles, as a generator.

    It yields the angles ``(azimuth, elevation)`` (rad) whose landing residual it needs and receives
    that residual (``(x - x_aim, y - y_aim)`` m, or ``None`` when the flight does not land), so that
    one iteration serves a single aim (:func:`solve_aim`) and many aims whose flights are integrated
    together (:func:`solve_aim_batch`). A forward-difference Jacobian (step ``h`` rad), Broyden
    rank-one updates after accepted steps, backtracking on ``|F|`` (at most
    :data:`BACKTRACK_STEPS` halvings, the elevation clipped to ``+-el_max``), a fresh Jacobian when
    the secant model fails. Stops at ``|F| <= tol`` (m) or after ``max_iterations``; returns
    ``((|F|, p, F) of the best point, iterations)``.
    """
    F = yield p.copy()
    if F is None:
        p[1] = 0.0
        F = yield p.copy()
    best = (np.inf, p.copy(), F)
    it = 0
    J, fresh = None, False
    while F is not None:
        nF = float(np.hypot(F[0], F[1]))
        if nF < best[0]:
            best = (nF, p.copy(), F)
        if nF <= tol or it >= max_iterations:
            break
        it += 1
        if J is None:  # forward-difference Jacobian; Broyden rank-one updates after accepted steps
            J = np.empty((2, 2))
            for j in range(2):
                q = p.copy()
                q[j] += h
                Fj = yield q
                J[:, j] = (F - F if Fj is None else Fj - F) / h
            fresh = True
        try:
            step = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            break
        lam, accepted = 1.0, False
        for _ in range(BACKTRACK_STEPS):  # backtracking on |F|
            q = p + lam * step
            q[1] = min(max(q[1], -el_max), el_max)
            Fq = yield q
            if Fq is not None and np.hypot(Fq[0], Fq[1]) < nF:
                dp, dF = q - p, Fq - F
                J = J + np.outer(dF - J @ dp, dp) / (dp @ dp)
                if lam < 1.0:
                    J = None  # a damped step: the secant model was poor, rebuild it
                p, F, accepted, fresh = q, Fq, True, False
                break
            lam *= 0.5
        if not accepted:
            if not fresh:
                J = None  # the Broyden model failed: retry with a fresh Jacobian
                continue
            break
    return best, it


def polish_aim(residual, p, F):
    """Newton on the landing residual ``F(p) = 0`` from a converged aim ``(p, F)``: a fresh
    central-difference Jacobian (:data:`POLISH_FD_STEP`) at every iterate, at most
    :data:`POLISH_MAX_ITERATIONS` iterations, until a step below :data:`POLISH_STEP_TOLERANCE`.
    Returns ``(p, F, iterations)``, or ``None`` (the caller keeps its point) when a flight does not
    land or Newton does not converge."""
    p = np.array(p, dtype=float)
    step, it = np.inf, 0
    while it < POLISH_MAX_ITERATIONS and step > POLISH_STEP_TOLERANCE:
        it += 1
        J = np.empty((2, 2))
        for j in range(2):
            qp, qm = p.copy(), p.copy()
            qp[j] += POLISH_FD_STEP
            qm[j] -= POLISH_FD_STEP
            Fp, Fm = residual(qp), residual(qm)
            if Fp is None or Fm is None:
                return None
            J[:, j] = (Fp - Fm) / (2.0 * POLISH_FD_STEP)
        try:
            dp = np.linalg.solve(J, -F)
        except np.linalg.LinAlgError:
            return None
        p = p + dp
        F = residual(p)
        if F is None:
            return None
        step = float(np.max(np.abs(dp)))
    return (p, F, it) if step <= POLISH_STEP_TOLERANCE else None


def solve_aim(r0, speed, w0, aim, model: str | None = None, *, at: str = "landing",
              ball: BallParams | None = None, aero: AeroParams | None = None) -> AimSolution:
    """Solve the two launch angles so a ball of ``speed`` lands on ``aim`` (Sec. 3's inverse problem).

    Newton on ``(azimuth, elevation)`` with the vacuum closed form (:func:`vacuum_aim_angles`, low
    branch) as the initial guess, a forward-difference Jacobian (step ``aim.fd_step``) that is then
    updated by Broyden's rank-one formula after each accepted full step (rebuilt after a damped step
    or a failed one), and backtracking on the miss; each residual is one fast-path flight (RK4,
    ``fast_step``) with the landing found by cubic Hermite interpolation. Converged when the landing
    is within ``aim.tolerance`` of the aim; typically 6 iterations, 9 flights, ~2 ms
    (``benchmarks/bench_aero.py``); then Newton with fresh central-difference Jacobians polishes
    the angles onto the root itself (:func:`polish_aim`, ~2 iterations, 10 flights). Unreachable aims: after Newton stalls, a Nelder-Mead search
    of the miss over both angles gives the closest approach reported in the error.

    Parameters
    ----------
    r0 : array_like, (3,)
        Impact (launch) point (m).
    speed : float
        Launch speed (m/s), in (0, speed_max].
    w0 : array_like, (3,)
        Spin (rad/s), ``|w0| <= spin_max``.
    aim : array_like, (2,) or (3,)
        Court point (m) with ``y > r0_y``.
    model : str, optional
        Coefficient model (default robinson2018).
    at : {"landing", "bounce"}
        Land the centre at z = 0 (paper convention) or at z = R (physical bounce).

    Returns
    -------
    AimSolution
        Raises :class:`InputError` for bad input (aim behind the server, non-finite, speed <= 0 or
        above ``speed_max``, spin above ``spin_max``, unknown model) and :class:`SolverError` when no launch at this speed reaches the aim,
        saying how close the best attempt got.
    """
    ball = BallParams.from_data() if ball is None else ball
    aero = AeroParams.from_data() if aero is None else aero
    model = model_name(model, aero)
    if at not in AIM_AT:
        raise InputError(f"at must be one of {AIM_AT}, got {at!r}")
    r0, speed, w0, aim = _check_aim(r0, speed, w0, aim, ball, aero)
    z_plane = 0.0 if at == "landing" else ball.radius
    f = fast_accel(model, ball, aero, w0)
    count = [0]
    el_max = 0.5 * math.pi - ELEVATION_MARGIN

    def residual(p):
        count[0] += 1
        v = speed * launch_direction(p[0], p[1])
        try:
            x, y, _ = fast_landing(r0, v, w0, f, aero, z_plane)
        except NoLanding:
            return None
        return np.array([x - aim[0], y - aim[1]])

    az, el = vacuum_aim_angles(r0, speed, aim, ball.g, z_plane)
    iterations = aim_iterations(np.array([az, 0.0 if el is None else el]), aero.aim_tolerance,
                                aero.aim_max_iterations, aero.aim_fd_step, el_max)
    try:
        q = next(iterations)
        while True:
            q = iterations.send(residual(q))
    except StopIteration as stop:
        best, it = stop.value
    nF, p, F = best
    if nF > aero.aim_tolerance:
        # Out of reach (or a stall): say how close any launch at this speed gets.
        def miss(q):
            Fq = residual(np.array([q[0], min(max(q[1], -el_max), el_max)]))
            return 1e6 if Fq is None else float(np.hypot(Fq[0], Fq[1]))
        opt = minimize(miss, p, method="Nelder-Mead",
                       options={"xatol": 1e-9, "fatol": 1e-9, "maxfev": CLOSEST_APPROACH_MAX_EVALUATIONS})
        close = min(nF, float(opt.fun))
        raise SolverError(
            f"aim ({aim[0]:.3f}, {aim[1]:.3f}) m is unreachable from r0 = {np.round(r0, 3).tolist()} m "
            f"at speed {speed:g} m/s with model {model!r}: the best launch lands {close:.3f} m from it "
            f"(tolerance {aero.aim_tolerance:g} m)")
    polished = polish_aim(residual, p, F)
    polish_iterations = 0
    if polished is not None and np.hypot(*polished[1]) <= aero.aim_tolerance and abs(polished[0][1]) <= el_max:
        p, F, polish_iterations = polished
    v = speed * launch_direction(p[0], p[1])
    x, y = aim[0] + F[0], aim[1] + F[1]
    landing = np.array([x, y, 0.0])
    return AimSolution(model=model, at=at, r0=r0, spin=w0, aim=aim, speed=speed, azimuth=float(p[0]),
                       elevation=float(p[1]), launch_velocity=v, landing_point=landing,
                       miss=float(np.linalg.norm(landing - aim)), iterations=it,
                       trajectories=count[0], status="converged", polish_iterations=polish_iterations)


def solve_aim_batch(r0, speed: float, w0, aim, model: str | None = None, *, at: str = "landing",
                    ball: BallParams | None = None, aero: AeroParams | None = None):
    """:func:`solve_aim` for N balls: the same Newton-Broyden iteration (:func:`aim_iterations`) per
    ball, the flights of every ball's next residual integrated together
    (:func:`~servelib.aero.flight.fast_landing_batch`).

    ``r0``, ``w0`` (N, 3) m, rad/s; one ``speed`` (m/s) and ``aim`` (court point, m) for all;
    ``aero`` may hold per-ball coefficients (an (N,) array field, e.g. a sampled ``cd0``). No
    polishing and no closest-approach search: returns ``(launch_velocity (N, 3) m/s, miss (N,) m,
    converged (N,) bool)``, ``converged`` False where the iteration stopped above ``aim.tolerance``
    (:func:`solve_aim` of that ball then says why).
    """
    ball = BallParams.from_data() if ball is None else ball
    aero = AeroParams.from_data() if aero is None else aero
    model = model_name(model, aero)
    if at not in AIM_AT:
        raise InputError(f"at must be one of {AIM_AT}, got {at!r}")
    r0 = as_finite_array("r0", r0)
    if r0.ndim != 2 or r0.shape[1] != 3:
        raise InputError(f"r0 must have shape (N, 3) (m), got {r0.shape}")
    n = r0.shape[0]
    w0 = np.broadcast_to(as_finite_array("w0", w0), (n, 3))
    checked = [_check_aim(r0[i], speed, w0[i], aim, ball, aero) for i in range(n)]
    aim = checked[0][3] if n else np.zeros(3)
    z_plane = 0.0 if at == "landing" else ball.radius
    el_max = 0.5 * math.pi - ELEVATION_MARGIN
    iters, req = [], {}
    for i in range(n):
        az, el = vacuum_aim_angles(r0[i], speed, aim, ball.g, z_plane)
        iters.append(aim_iterations(np.array([az, 0.0 if el is None else el]), aero.aim_tolerance,
                                    aero.aim_max_iterations, aero.aim_fd_step, el_max))
        req[i] = next(iters[i])
    best = {}
    while req:
        ids = np.array(sorted(req))
        P = np.array([req[i] for i in ids])
        v = speed * launch_direction(P[:, 0], P[:, 1])
        xs, ys, _, ok = fast_landing_batch(r0[ids], v, w0[ids], model, ball, per_ball(aero, ids), z_plane)
        nxt = {}
        for k, i in enumerate(ids):
            try:
                nxt[i] = iters[i].send(np.array([xs[k] - aim[0], ys[k] - aim[1]]) if ok[k] else None)
            except StopIteration as stop:
                best[i] = stop.value[0]
        req = nxt
    p = np.array([best[i][1] for i in range(n)]).reshape(n, 2)
    miss = np.array([best[i][0] for i in range(n)])
    return speed * launch_direction(p[:, 0], p[:, 1]), miss, miss <= aero.aim_tolerance
