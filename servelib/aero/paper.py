"""The paper's serves (Sec. 3, Eqs. 13-21), the impact point its launch vectors imply, and the
aerodynamic answer beside them.

* :class:`ServeSpec`: the paper's speed and spin (Eqs. 13-15), aim point (Eqs. 16-18) and published
  launch velocity (Eqs. 19-21) of one serve (``data/paper.toml``), with its nominal target;
* :func:`fit_impact_point`: the single launch point from which several launches land on their aims
  (least squares over fast-path flights); :func:`paper_impact_fit` does it for the published vectors
  in vacuum; :func:`fit_gravity` frees g as well (closed-form vacuum parabolas);
* :func:`serve_launches`: the pipeline's ball stage, paper mode or physics mode;
* :func:`compare_with_paper`: paper mode reproduced and the published vectors flown with drag and
  Magnus.

The paper does not state the impact point, nor g. Its three launch vectors are vacuum parabolas
from one point, about (3.00, 0.00, 2.30) m, landing (ball centre at z = 0) on the aim points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from servelib.aero.aim import AimSolution, solve_aim
from servelib.aero.coefficients import (AIM_AT, MODES, SERVES, AeroParams, BallParams, check_spin,
                                        check_velocity, model_name)
from servelib.aero.flight import Flight, NoLanding, fast_accel, fast_landing, fly
from servelib.court import CourtParams, ServeJudgement, judge_serve
from servelib.errors import InputError, SolverError, as_finite_array
from servelib.params import load

# Numerical settings of the fits (not physical inputs).
#: Default start of :func:`fit_impact_point` (m): above the centre mark at about a serve's
#: contact height (2.3-2.9 m); the least squares converges from it to the paper's implied point.
FIT_START = (0.0, 0.0, 2.5)
#: Stand-in landing x and y (m) of a launch that does not land within ``t_max`` in
#: :func:`fit_impact_point`: a miss far larger than any on the court, so the fit moves away from it.
NO_LANDING_POINT = 1e3
#: Lowest fitted launch height above the ball radius in :func:`fit_impact_point` (m), and the
#: margin keeping its start strictly inside the bounds (m).
FIT_HEIGHT_MARGIN = 1e-3
FIT_START_MARGIN = 1e-9
#: Tolerances and evaluation bound of the least-squares fits (scipy ``least_squares``, TRF).
FIT_TOLERANCE = 1e-14
FIT_MAX_EVALUATIONS = 2000
#: Gauss-Newton polish of a least-squares fit (:func:`polish_least_squares`). TRF stops on the
#: relative fall of a cost that is flat at its minimum, so its point is known only to ~1e-8 and
#: moves with last-bit round-off (another BLAS kernel); a few Gauss-Newton steps on the normal
#: equations ``J^T r = 0`` bring it to the stationary point itself, a deterministic function of the
#: inputs up to cond(J) * eps. Iteration cap (each iteration costs 2 n_unknowns + 1 residuals; the
#: contraction of Gauss-Newton on these small-residual fits is ~|r| / (m scale), so 2-4 suffice).
POLISH_MAX_ITERATIONS = 12
#: An unknown this close to a bound (m; TRF approaches a binding bound to ~1e-10) is held on it.
POLISH_ACTIVE_TOLERANCE = 1e-6
#: Stop after a step below this times ``max(1, |x|)``. The residuals carry round-off of ~1e-14 m
#: (landing points ~20 m), so the normal equations ``J^T r = 0`` hold only to a floor of ~1e-13 m
#: in the point; a step below this tolerance leaves the iterate on that floor.
POLISH_STEP_TOLERANCE = 1e-12
#: Step of the fourth-order central-difference polish Jacobian, times ``max(1, |x_j|)``. Round-off
#: of the landings (~1e-14 m) divided by it is the noise of J (~1e-11) and therefore of the
#: stationary point (noise x |r| / sigma_min^2); the truncation error ~h^4 is below that. A
#: smaller step (1e-5, the usual optimum of 2-point differences) leaves ~1e-10 m of noise.
POLISH_FD_STEP = 1e-3

@dataclass(frozen=True)
class Polish:
    """Outcome of :func:`polish_least_squares`.

    Attributes
    ----------
    x : ndarray
        Polished point.
    jacobian : ndarray (m, n)
        Central-difference Jacobian of the residuals at the last linearisation.
    gradient : float
        ``|J^T r|`` at ``x`` with the held (active-bound) unknowns left out: the stationarity
        residual of the normal equations (cost gradient / 2).
    step : float
        Largest step of the last iteration.
    iterations, nfev : int
        Gauss-Newton iterations and residual evaluations.
    held : tuple of int
        Unknowns held on a bound.
    """

    x: np.ndarray
    jacobian: np.ndarray
    gradient: float
    step: float
    iterations: int
    nfev: int
    held: tuple


def _central_jacobian(res, x, free):
    """Fourth-order central differences ``(8 (r(x+h) - r(x-h)) - (r(x+2h) - r(x-2h))) / 12 h``."""
    J = np.zeros((res(x).size, x.size))
    for j in free:
        h = POLISH_FD_STEP * max(1.0, abs(x[j]))
        d = []
        for k in (1.0, -1.0, 2.0, -2.0):
            xk = x.copy()
            xk[j] += k * h
            d.append(res(xk))
        J[:, j] = (8.0 * (d[0] - d[1]) - (d[2] - d[3])) / (12.0 * h)
    return J


def polish_least_squares(res, x, lb, ub) -> Polish | None:
    """Gauss-Newton on ``J^T r = 0`` from the least-squares point ``x`` (fourth-order
    central-difference ``J``, :data:`POLISH_FD_STEP`); an unknown within
    :data:`POLISH_ACTIVE_TOLERANCE` of a bound is put on it and held there. At most
    :data:`POLISH_MAX_ITERATIONS` iterations, until the step is below
    :data:`POLISH_STEP_TOLERANCE`. ``None`` when Gauss-Newton does not converge there (a
    large-residual fit, where it is not Newton's method) or would leave the bounds: the caller
    keeps ``x``. ``res`` must be smooth near ``x`` (every launch landing)."""
    x = np.array(x, dtype=float)
    lb, ub = np.broadcast_to(lb, x.shape), np.broadcast_to(ub, x.shape)
    held = (x - lb <= POLISH_ACTIVE_TOLERANCE) | (ub - x <= POLISH_ACTIVE_TOLERANCE)
    x = np.where(x - lb <= POLISH_ACTIVE_TOLERANCE, lb, np.where(ub - x <= POLISH_ACTIVE_TOLERANCE, ub, x))
    free = np.flatnonzero(~held)
    count = [0]

    def f(p):
        count[0] += 1
        return res(p)

    scale = max(1.0, float(np.max(np.abs(x))))
    step, it = np.inf, 0
    while it < POLISH_MAX_ITERATIONS and step > POLISH_STEP_TOLERANCE * scale:
        it += 1
        r = f(x)
        J = _central_jacobian(f, x, free)
        dx = np.zeros_like(x)
        dx[free] = np.linalg.lstsq(J[:, free], -r, rcond=None)[0]
        x = x + dx
        step = float(np.max(np.abs(dx)))
        if np.any((x < lb) | (x > ub)) or not np.all(np.isfinite(x)):
            return None
    if not step <= POLISH_STEP_TOLERANCE * scale:
        return None
    J = _central_jacobian(f, x, free)
    g = float(np.linalg.norm(J[:, free].T @ f(x)))
    return Polish(x=x, jacobian=J, gradient=g, step=step, iterations=it, nfev=count[0],
                  held=tuple(int(i) for i in np.flatnonzero(held)))


@dataclass(frozen=True)
class ServeSpec:
    """One of the paper's serves (Sec. 3): the inputs of both modes.

    Attributes
    ----------
    name : str
        ``"flat"``, ``"slice"`` or ``"kick"``.
    speed : float
        Launch speed (m/s, Eqs. 13-15).
    spin : ndarray, (3,)
        Ball spin at launch (rad/s, Eqs. 13-15).
    aim_point : ndarray, (3,)
        The paper's aim point p_F / p_S / p_K (m, Eqs. 16-18): where its launch vector lands
        (paper mode).
    published_launch_velocity : ndarray, (3,)
        The paper's v_b (m/s, Eqs. 19-21): a paper-mode INPUT.
    target_name : str
        Nominal target (``wide`` / ``t_zone`` / ``body``) the serve is meant to land on.
    target : ndarray, (3,)
        Its point (m): where physics mode lands the serve.
    """

    name: str
    speed: float
    spin: np.ndarray
    aim_point: np.ndarray
    published_launch_velocity: np.ndarray
    target_name: str
    target: np.ndarray

    @classmethod
    def from_data(cls, name: str, aero: AeroParams | None = None) -> "ServeSpec":
        """Read serve ``name`` from ``data/paper.toml`` and its physics target from ``aero``."""
        if name not in SERVES:
            raise InputError(f"serve must be one of {SERVES}, got {name!r}")
        aero = AeroParams.from_data() if aero is None else aero
        d = load("paper")
        tname = dict(aero.physics_targets)[name]
        return cls(name=name,
                   speed=d.number(f"serve.{name}.speed", "m/s", 0.0, 100.0),
                   spin=d.array(f"serve.{name}.spin", "rad/s", (3,), -1e4, 1e4),
                   aim_point=d.array(f"serve.{name}.aim_point", "m", (3,), -50.0, 50.0),
                   published_launch_velocity=d.array(f"serve.{name}.launch_velocity", "m/s", (3,), -100.0, 100.0),
                   target_name=tname,
                   target=d.array(f"targets.{tname}", "m", (3,), -50.0, 50.0))


@dataclass(frozen=True)
class ImpactPointFit:
    """Least-squares impact point of several launches and their aims.

    Attributes
    ----------
    point : ndarray, (3,)
        Fitted launch point (m).
    residuals : ndarray, (n, 2)
        Landing minus aim, x and y, per launch (m).
    rms, max_miss : float
        RMS of all residual components and the largest landing distance ``|residual|`` (m).
    model, at : str
        Coefficient model and landing convention of the fit.
    status : str
        scipy ``least_squares`` message.
    nfev : int
        Residual evaluations of the least squares.
    gradient : float
        ``|J^T r|`` (m) at ``point`` after the Gauss-Newton polish (:func:`polish_least_squares`):
        the stationarity residual of the fit; NaN when the point is TRF's own (no polish: a
        launch that does not land, or a large-residual fit where Gauss-Newton does not converge).
    polish_iterations : int
        Gauss-Newton iterations of the polish (0: not polished).
    """

    point: np.ndarray
    residuals: np.ndarray
    rms: float
    max_miss: float
    model: str
    at: str
    status: str
    nfev: int
    gradient: float = math.nan
    polish_iterations: int = 0

    @property
    def converged(self) -> str:
        """One readable line on how the fit ended (instead of scipy's message)."""
        return f"least squares converged in {self.nfev} evaluations"


def fit_impact_point(launch_velocities, aim_points, model: str = "vacuum", *, spins=None,
                     at: str = "landing", ball: BallParams | None = None,
                     aero: AeroParams | None = None, x0=None, bounds=None) -> ImpactPointFit:
    """The single launch point from which ``launch_velocities`` land on ``aim_points``.

    Least squares (scipy ``least_squares``, TRF, x/f/g tolerances :data:`FIT_TOLERANCE`, at most
    :data:`FIT_MAX_EVALUATIONS` evaluations) over the ``2 n`` landing residuals (x, y) of fast-path
    flights, which are exact for ``model="vacuum"``.

    Parameters
    ----------
    launch_velocities : array_like, (n, 3)
        m/s, n >= 2.
    aim_points : array_like, (n, 2) or (n, 3)
        m (z, if given, must be 0).
    model : str
        Coefficient model (default ``"vacuum"``: the paper's vectors are vacuum parabolas).
    spins : array_like, (n, 3), optional
        rad/s; required unless ``model == "vacuum"``.
    at : {"landing", "bounce"}
        Landing convention.
    x0 : array_like, (3,), optional
        Start (default :data:`FIT_START`, (0, 0, 2.5) m, or the middle of ``bounds``).
    bounds : (lower (3,), upper (3,)), optional
        Box for the point (m); default: anywhere with the height above the ball radius.
    """
    ball = BallParams.from_data() if ball is None else ball
    aero = AeroParams.from_data() if aero is None else aero
    model = model_name(model, aero)
    if at not in AIM_AT:
        raise InputError(f"at must be one of {AIM_AT}, got {at!r}")
    V = as_finite_array("launch_velocities", launch_velocities)
    if V.ndim != 2 or len(V) < 2 or V.shape[1] != 3:
        raise InputError(f"launch_velocities must have shape (n, 3) with n >= 2, got {V.shape}")
    V = check_velocity("launch_velocities", V, aero, last=True)
    P = as_finite_array("aim_points", aim_points)
    if P.ndim != 2 or P.shape[0] != len(V) or P.shape[1] not in (2, 3) or (P.shape[1] == 3 and np.any(P[:, 2] != 0)):
        raise InputError(f"aim_points must have shape ({len(V)}, 2) or ({len(V)}, 3) with z = 0, got {P.shape}")
    if spins is None:
        if model != "vacuum":
            raise InputError(f"spins (n, 3) rad/s are required for model {model!r}")
        spins = np.zeros_like(V)
    Wn = check_spin("spins", spins, aero, last=True)
    if Wn.shape != V.shape:
        raise InputError(f"spins must have shape {V.shape} (one (3,) spin per launch), got {Wn.shape}")
    z_plane = 0.0 if at == "landing" else ball.radius
    laws = [fast_accel(model, ball, aero, w) for w in Wn]
    if bounds is None:
        lb, ub = np.array([-np.inf, -np.inf, ball.radius + FIT_HEIGHT_MARGIN]), np.full(3, np.inf)
    else:
        lb = as_finite_array("bounds[0]", bounds[0], shape=(3,))
        ub = as_finite_array("bounds[1]", bounds[1], shape=(3,))
        if np.any(lb >= ub) or lb[2] <= ball.radius:
            raise InputError(f"bounds must have lower < upper (m) and lower z > ball radius {ball.radius:g} m, "
                             f"got lower {lb.tolist()}, upper {ub.tolist()}")
    if x0 is None:
        x0 = np.array(FIT_START) if bounds is None else 0.5 * (lb + ub)
    x0 = np.clip(as_finite_array("x0", x0, shape=(3,)), lb + FIT_START_MARGIN, ub - FIT_START_MARGIN)

    def res(p):
        out = np.empty((len(V), 2))
        for i, (v, w, f) in enumerate(zip(V, Wn, laws)):
            try:
                x, y, _ = fast_landing(p, v, w, f, aero, z_plane)
            except NoLanding:
                x, y = NO_LANDING_POINT, NO_LANDING_POINT
            out[i] = (x - P[i, 0], y - P[i, 1])
        return out.ravel()

    sol = least_squares(res, x0, bounds=(lb, ub), method="trf", xtol=FIT_TOLERANCE, ftol=FIT_TOLERANCE,
                        gtol=FIT_TOLERANCE, max_nfev=FIT_MAX_EVALUATIONS)
    if not sol.success:
        raise SolverError(f"impact-point fit failed: {sol.message}")
    point, gradient, polish_it = sol.x, math.nan, 0
    if np.all(np.abs(sol.fun) < NO_LANDING_POINT / 2):  # every launch lands: the residual is smooth
        pol = polish_least_squares(res, sol.x, lb, ub)
        if pol is not None:
            point, gradient, polish_it = pol.x, pol.gradient, pol.iterations
    r = res(point).reshape(-1, 2)
    return ImpactPointFit(point=point, residuals=r, rms=float(np.sqrt(np.mean(r ** 2))),
                          max_miss=float(np.max(np.hypot(r[:, 0], r[:, 1]))), model=model, at=at,
                          status=str(sol.message), nfev=int(sol.nfev), gradient=gradient,
                          polish_iterations=polish_it)


@dataclass(frozen=True)
class GravityFit:
    """Least-squares impact point AND gravitational acceleration of vacuum launches and their aims.

    Attributes
    ----------
    point : ndarray, (3,)
        Fitted launch point (m).
    g, g_std : float
        Fitted g and its standard error (m/s^2): ``sqrt(s^2 [(J^T J)^-1]_gg)`` with
        ``s^2 = |residuals|^2 / (2 n - 4)``.
    residuals : ndarray, (n, 2)
        Landing (centre at z = 0) minus aim, x and y, per launch (m).
    rms, max_miss : float
        RMS of all residual components, largest ``|residual|`` (m).
    nfev : int
        Residual evaluations of the least squares.
    gradient : float
        ``|J^T r|`` (m) after the Gauss-Newton polish (:func:`polish_least_squares`).
    polish_iterations : int
        Gauss-Newton iterations of the polish.
    """

    point: np.ndarray
    g: float
    g_std: float
    residuals: np.ndarray
    rms: float
    max_miss: float
    nfev: int
    gradient: float = math.nan
    polish_iterations: int = 0


def vacuum_landing(r0, v0, g):
    """Closed-form court point ``(x, y)`` (m, (..., 2)) where a vacuum parabola from ``r0`` (m) with
    velocity ``v0`` (m/s) brings the ball centre to ``z = 0``: ``T = (v_z + sqrt(v_z^2 + 2 g z0)) / g``,
    ``(x, y) = r0_xy + v_xy T``. Array-likes (..., 3), ``z0 > 0``, ``g > 0`` (m/s^2)."""
    r0, v0 = np.asarray(r0, dtype=float), np.asarray(v0, dtype=float)
    T = (v0[..., 2] + np.sqrt(v0[..., 2] ** 2 + 2.0 * g * r0[..., 2])) / g
    return r0[..., :2] + v0[..., :2] * T[..., None]


def fit_gravity(launch_velocities, aim_points, *, x0=None, ball: BallParams | None = None) -> GravityFit:
    """The launch point and the g (vacuum parabolas, centre at z = 0) from which
    ``launch_velocities`` land on ``aim_points``: 4 unknowns, ``2 n`` residuals.

    The paper does not state g; this says which g its published vectors were computed with.
    Least squares (scipy ``least_squares``, TRF, tolerances :data:`FIT_TOLERANCE`, at most
    :data:`FIT_MAX_EVALUATIONS` evaluations) on the closed form :func:`vacuum_landing`; g is free
    (not held to the Earth range of ``data/ball.toml``), the height above the ball radius.

    Parameters
    ----------
    launch_velocities : array_like, (n, 3)
        m/s, n >= 3 (2 n > 4 unknowns, so that the fit has a residual and g an error).
    aim_points : array_like, (n, 2) or (n, 3)
        m (z, if given, must be 0).
    x0 : array_like, (4,), optional
        Start ``(x, y, z, g)`` (default :data:`FIT_START` and ``ball.g``).
    """
    ball = BallParams.from_data() if ball is None else ball
    V = as_finite_array("launch_velocities", launch_velocities)
    if V.ndim != 2 or len(V) < 3 or V.shape[1] != 3:
        raise InputError(f"launch_velocities must have shape (n, 3) with n >= 3, got {V.shape}")
    P = as_finite_array("aim_points", aim_points)
    if P.ndim != 2 or P.shape[0] != len(V) or P.shape[1] not in (2, 3) or (P.shape[1] == 3 and np.any(P[:, 2] != 0)):
        raise InputError(f"aim_points must have shape ({len(V)}, 2) or ({len(V)}, 3) with z = 0, got {P.shape}")
    x0 = np.array([*FIT_START, ball.g]) if x0 is None else as_finite_array("x0", x0, shape=(4,))
    lb = np.array([-np.inf, -np.inf, ball.radius + FIT_HEIGHT_MARGIN, 0.0])
    x0 = np.maximum(x0, lb + FIT_START_MARGIN)

    def res(p):
        return (vacuum_landing(p[:3], V, p[3]) - P[:, :2]).ravel()

    sol = least_squares(res, x0, bounds=(lb, np.inf), method="trf", xtol=FIT_TOLERANCE, ftol=FIT_TOLERANCE,
                        gtol=FIT_TOLERANCE, max_nfev=FIT_MAX_EVALUATIONS)
    if not sol.success:
        raise SolverError(f"gravity fit failed: {sol.message}")
    pol = polish_least_squares(res, sol.x, lb, np.inf)
    if pol is None:
        raise SolverError("gravity fit: the Gauss-Newton polish of the least-squares point did not converge")
    fun = res(pol.x)
    r = fun.reshape(-1, 2)
    dof = fun.size - 4
    s2 = float(fun @ fun) / dof
    try:
        cov = np.linalg.inv(pol.jacobian.T @ pol.jacobian) * s2
    except np.linalg.LinAlgError as exc:
        raise SolverError("gravity fit: the launches do not determine point and g (singular Jacobian)") from exc
    return GravityFit(point=pol.x[:3].copy(), g=float(pol.x[3]), g_std=float(math.sqrt(max(cov[3, 3], 0.0))),
                      residuals=r, rms=float(np.sqrt(np.mean(r ** 2))),
                      max_miss=float(np.max(np.hypot(r[:, 0], r[:, 1]))), nfev=int(sol.nfev),
                      gradient=pol.gradient, polish_iterations=pol.iterations)


# --------------------------------------------------------------------------------------------------
# Launches for the pipeline
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ServeLaunch:
    """The ball at the end of the racket contact, as one pipeline mode defines it.

    Attributes
    ----------
    serve, mode : str
        ``"flat" | "slice" | "kick"``; ``"paper"`` or ``"physics"``.
    model, at : str
        The coefficient model the launch is consistent with (``"vacuum"`` in paper mode, the default
        model in physics mode) and the landing convention of its aim.
    impact_point, launch_velocity, spin : ndarray, (3,)
        Launch point (m), velocity (m/s), spin (rad/s) in the court frame.
    speed : float
        ``|launch_velocity|`` (m/s).
    aim : ndarray, (3,)
        The court point it is aimed at (m).
    flight : Flight
        Reference flight of the launch in ``model``.
    judgement : ServeJudgement
        Legality of that flight (deuce side).
    impact_fit : ImpactPointFit or None
        Paper mode: the fit that gave ``impact_point``.
    aim_solution : AimSolution or None
        Physics mode: the solve that gave ``launch_velocity``.
    provenance : str
        One line saying how this launch was made.
    """

    serve: str
    mode: str
    model: str
    at: str
    impact_point: np.ndarray
    launch_velocity: np.ndarray
    spin: np.ndarray
    speed: float
    aim: np.ndarray
    flight: Flight
    judgement: ServeJudgement
    impact_fit: ImpactPointFit | None = None
    aim_solution: AimSolution | None = None
    provenance: str = ""


def paper_impact_fit(specs: dict | None = None, *, ball: BallParams | None = None,
                     aero: AeroParams | None = None) -> ImpactPointFit:
    """The impact point the paper's three published launch vectors imply (vacuum, centre at z = 0)."""
    aero = AeroParams.from_data() if aero is None else aero
    specs = {s: ServeSpec.from_data(s, aero) for s in SERVES} if specs is None else specs
    V = np.array([specs[s].published_launch_velocity for s in SERVES])
    P = np.array([specs[s].aim_point for s in SERVES])
    return fit_impact_point(V, P, model="vacuum", ball=ball, aero=aero)


def paper_gravity_fit(specs: dict | None = None, *, ball: BallParams | None = None,
                      aero: AeroParams | None = None) -> GravityFit:
    """The impact point and g the paper's three published launch vectors imply (vacuum, centre at
    z = 0; :func:`fit_gravity`)."""
    specs = {s: ServeSpec.from_data(s, aero) for s in SERVES} if specs is None else specs
    V = np.array([specs[s].published_launch_velocity for s in SERVES])
    P = np.array([specs[s].aim_point for s in SERVES])
    return fit_gravity(V, P, ball=ball)


def serve_launches(mode: str, serves=SERVES, *, ball: BallParams | None = None,
                   court: CourtParams | None = None, aero: AeroParams | None = None,
                   specs: dict | None = None) -> dict:
    """``{serve: ServeLaunch}`` for ``mode`` (the pipeline's ball stage).

    * ``"paper"``: the paper's published launch vectors, from the impact point they imply
      (:func:`paper_impact_fit`, always fitted on all three serves), flown in vacuum.
    * ``"physics"``: from ``physics.impact_point`` (``data/aero.toml``), the launch of the paper's
      speed and spin solved with the default model (robinson2018) to land (``physics.aim_at``) on the
      serve's nominal target (``physics.target_<serve>``).
    """
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    serves = tuple(serves)
    bad = [s for s in serves if s not in SERVES]
    if bad or not serves:
        raise InputError(f"serves must be a non-empty subset of {SERVES}, got {serves!r}")
    ball = BallParams.from_data() if ball is None else ball
    court = CourtParams.from_data() if court is None else court
    aero = AeroParams.from_data() if aero is None else aero
    specs = {s: ServeSpec.from_data(s, aero) for s in SERVES} if specs is None else specs
    out = {}
    if mode == "paper":
        fit = paper_impact_fit(specs, ball=ball, aero=aero)
        for s in serves:
            sp = specs[s]
            v = np.array(sp.published_launch_velocity, dtype=float)
            fl = fly(fit.point, v, sp.spin, "vacuum", ball=ball, court=court, aero=aero)
            out[s] = ServeLaunch(
                serve=s, mode=mode, model="vacuum", at="landing", impact_point=fit.point,
                launch_velocity=v, spin=np.array(sp.spin), speed=float(np.linalg.norm(v)),
                aim=np.array(sp.aim_point), flight=fl, judgement=judge_serve(fl, court), impact_fit=fit,
                provenance=("paper mode: published launch vector (Sec. 3) from the impact point its three "
                            f"vectors imply as vacuum parabolas, fitted to RMS {fit.rms * 1e3:.1f} mm"))
        return out
    model = aero.default_model
    r0 = np.array(aero.physics_impact_point)
    for s in serves:
        sp = specs[s]
        sol = solve_aim(r0, sp.speed, sp.spin, sp.target, model, at=aero.physics_aim_at, ball=ball, aero=aero)
        fl = fly(r0, sol.launch_velocity, sp.spin, model, ball=ball, court=court, aero=aero)
        out[s] = ServeLaunch(
            serve=s, mode=mode, model=model, at=sol.at, impact_point=r0, launch_velocity=sol.launch_velocity,
            spin=np.array(sp.spin), speed=sp.speed, aim=np.array(sp.target), flight=fl,
            judgement=judge_serve(fl, court), aim_solution=sol,
            provenance=(f"physics mode: {model} launch of the paper's speed and spin from the realistic "
                        f"impact point {r0.tolist()} m, solved to {sol.at} on the {sp.target_name} target"))
    return out


@dataclass(frozen=True)
class PaperRow:
    """One serve of :class:`PaperComparison` (m, m/s; angles in radians)."""

    serve: str
    published: np.ndarray
    vacuum_solution: AimSolution
    vacuum_error: np.ndarray
    aero_flight: Flight
    aero_miss: np.ndarray
    aero_judgement: ServeJudgement
    aero_solution: AimSolution | None
    aero_solution_error: str
    angle_to_published: float | None


@dataclass(frozen=True)
class PaperComparison:
    """Paper mode reproduced and the aerodynamic answer beside it (Sec. 3).

    ``fit``: impact point of the published vectors (vacuum). Per serve (``rows``): the vacuum aim
    solve from that point at the paper's speed vs the published vector (``vacuum_error``, m/s);
    the published vector flown with ``aero_model`` (its landing miss from the aim, net clearance,
    judgement); the ``aero_model`` aim solve from the same point and its angle to the published
    vector. ``aero_fit``: the best single point for the published vectors under ``aero_model``
    inside the plausible box of ``data/aero.toml`` (``paper_fit``).
    """

    fit: ImpactPointFit
    aero_model: str
    rows: dict
    aero_fit: ImpactPointFit | None = field(default=None)


def compare_with_paper(aero_model: str | None = None, *, ball: BallParams | None = None,
                       court: CourtParams | None = None, aero: AeroParams | None = None,
                       specs: dict | None = None, fit_aero: bool = True) -> PaperComparison:
    """Reproduce the paper's launch vectors (vacuum) and fly them with ``aero_model`` (default model)."""
    ball = BallParams.from_data() if ball is None else ball
    court = CourtParams.from_data() if court is None else court
    aero = AeroParams.from_data() if aero is None else aero
    aero_model = model_name(aero_model, aero)
    specs = {s: ServeSpec.from_data(s, aero) for s in SERVES} if specs is None else specs
    fit = paper_impact_fit(specs, ball=ball, aero=aero)
    rows = {}
    for s in SERVES:
        sp = specs[s]
        vac = solve_aim(fit.point, sp.speed, sp.spin, sp.aim_point, "vacuum", ball=ball, aero=aero)
        pub = np.array(sp.published_launch_velocity, dtype=float)
        fl = fly(fit.point, pub, sp.spin, aero_model, ball=ball, court=court, aero=aero)
        try:
            aer, err, ang = solve_aim(fit.point, sp.speed, sp.spin, sp.aim_point, aero_model,
                                      ball=ball, aero=aero), "", None
            c = aer.launch_velocity @ pub / (np.linalg.norm(aer.launch_velocity) * np.linalg.norm(pub))
            ang = float(np.arccos(min(1.0, max(-1.0, c))))
        except SolverError as exc:
            aer, err, ang = None, str(exc), None
        rows[s] = PaperRow(serve=s, published=pub, vacuum_solution=vac,
                           vacuum_error=vac.launch_velocity - pub, aero_flight=fl,
                           aero_miss=fl.landing_point[:2] - sp.aim_point[:2],
                           aero_judgement=judge_serve(fl, court), aero_solution=aer,
                           aero_solution_error=err, angle_to_published=ang)
    aero_fit = None
    if fit_aero:
        V = np.array([specs[s].published_launch_velocity for s in SERVES])
        P = np.array([specs[s].aim_point for s in SERVES])
        Wn = np.array([specs[s].spin for s in SERVES])
        try:
            aero_fit = fit_impact_point(V, P, aero_model, spins=Wn, ball=ball, aero=aero, x0=fit.point,
                                        bounds=(aero.plausible_lower, aero.plausible_upper))
        except SolverError:
            aero_fit = None
    return PaperComparison(fit=fit, aero_model=aero_model, rows=rows, aero_fit=aero_fit)
