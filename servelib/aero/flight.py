"""Ball flight from launch to the ground (Sec. 3): the reference and fast integrators, the net
crossing and the bounce.

Frame: the paper's court frame (see :mod:`servelib.court`): ``x`` toward the server's dominant side,
``x = 0`` on the centre service line, ``y`` toward the net from the server's baseline, ``z`` up.
SI units; spins in rad/s.

Equations of motion, state ``(r, v, w)`` (coefficient laws and the spin convention in
:mod:`servelib.aero.coefficients`)::

    m dv/dt = -m g e_z - 1/2 rho A C_D V v + 1/2 rho A C_L V^2 (w_perp x v) / |w_perp x v|
    dr/dt = v,    dw/dt = -w V / L_decay      (|w| decays with tau(V) = L_decay / V, axis kept)

with ``V = |v|``, ``A = pi R^2`` and ``w_perp = w - (w . v_hat) v_hat`` (only the spin across the
velocity makes a Magnus force; Robinson & Robinson 2013, Phys. Scr. 88:018101). So ``w_z > 0``
curves the ball toward ``-x`` and ``w_x < 0`` (topspin for a ball flying along +y) dips it.

Conventions of a :class:`Flight`:

* **landing** (``landing_point``): the ball CENTRE reaching ``z = 0``. The paper's vectors land on
  its aim points under this convention (to ~2 mm), so paper mode and the aim solver's default
  ``at="landing"`` use it. It lies about 0.15 m beyond the bounce for a serve.
* **bounce** (``bounce_point``): the first ground contact, ball centre at ``z = R``; the court
  point below the centre then. Legality (:func:`servelib.court.judge_serve`) and physics mode use it.
* **net crossing** (``net``): where the centre crosses the net plane ``y = net_y``; its
  ``clearance`` is the ball's bottom above the net cord (:meth:`CourtParams.net_clearance`).

Two integrators:

* the reference, :func:`fly` ``method="reference"``: scipy ``solve_ivp`` DOP853 on the full 9-state
  ODE with ``rtol``/``atol`` from ``data/aero.toml`` (1e-10 / 1e-12), event location, at most
  ``integrator.max_evaluations`` right-hand-side evaluations and ``integrator.t_max`` of flight;
* the fast path (``method="fast"``, and inside the aim solver and the impact-point fit):
  classical RK4 with the fixed step ``fast_step`` on the reduced state ``(r, v, |w|)`` (the axis of
  ``w`` is constant), at most ``ceil(t_max / fast_step)`` steps; landing / bounce / net crossing by
  cubic Hermite interpolation inside the step (safeguarded Newton, at most
  :data:`HERMITE_MAX_ITERATIONS`). One ball is integrated on Python floats: the time loop is
  sequential, and for the 1-3 trajectories an aim step needs, numpy's per-call overhead makes the
  array form several times slower. N balls at once (:func:`fly_batch`,
  :func:`fast_landing_batch`, the Sobol' study and :func:`servelib.aero.aim.solve_aim_batch`) take
  the same RK4 step (:func:`_rk4_step`, plain arithmetic on floats or arrays) and the same Hermite
  iteration on arrays, so every ball gets the nodes its scalar flight would. RK4 and the cubic
  Hermite are exact for a vacuum parabola; with air the fast landing agrees with the reference to a
  few um at the 40 ms step (``tests/test_aero.py``).

A non-finite state, more evaluations than allowed, or no landing within ``t_max`` raise
:class:`~servelib.errors.SolverError`; inputs outside the physically possible ranges raise
:class:`~servelib.errors.InputError` before any integration.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from servelib.aero.coefficients import (METHODS, AeroParams, BallParams, check_spin, check_velocity,
                                        coefficient_law, model_name)
from servelib.court import CourtParams
from servelib.errors import InputError, SolverError, as_finite_array, check_range

#: Newton/bisection iterations of an event inside one fast step (bisection alone halves the
#: bracket 50 times: below 1e-15 of the step).
HERMITE_MAX_ITERATIONS = 50


@dataclass(frozen=True)
class NetCrossing:
    """Where the ball centre crosses the net plane ``y = net_y``.

    Attributes
    ----------
    t : float
        Time after launch (s).
    x, z : float
        Lateral position and height of the ball CENTRE (m).
    net_height : float
        Net-cord height at that ``x`` (m).
    clearance : float
        The ball's bottom above the cord, ``z - R - net_height`` (m)
        (:meth:`servelib.court.CourtParams.net_clearance`); <= 0: the ball hits the net.
    """

    t: float
    x: float
    z: float
    net_height: float
    clearance: float


@dataclass(frozen=True)
class Flight:
    """A ball flight from launch to landing (see the module docstring for the conventions).

    Attributes
    ----------
    model, method : str
        Coefficient model; ``"reference"`` (DOP853) or ``"fast"`` (fixed-step RK4).
    t : ndarray, (n,)
        Sample times (s), from 0 to ``landing_time``.
    r, v, w : ndarray, (n, 3)
        Ball centre position (m), velocity (m/s), spin (rad/s) at ``t``.
    landing_point, landing_velocity : ndarray, (3,)
        Centre position (``z = 0``) and velocity when the centre reaches ``z = 0`` (m, m/s): the
        paper's landing convention, about 0.15 m past the bounce for a serve.
    landing_time : float
        Time of that (s); also :attr:`time_of_flight`.
    bounce_point : ndarray, (3,)
        The first ground contact: the court point (``z = 0``) below the centre when the centre is
        at ``z = R`` (m). Legality is judged here.
    bounce_velocity : ndarray, (3,)
        Velocity then (m/s).
    bounce_time : float
        Its time (s).
    net : NetCrossing or None
        The net-plane crossing, ``None`` if the centre reaches the ground before the net plane.
    ball_radius : float
        R (m).
    nfev : int
        Right-hand-side evaluations.
    """

    model: str
    method: str
    t: np.ndarray
    r: np.ndarray
    v: np.ndarray
    w: np.ndarray
    landing_point: np.ndarray
    landing_velocity: np.ndarray
    landing_time: float
    bounce_point: np.ndarray
    bounce_velocity: np.ndarray
    bounce_time: float
    net: NetCrossing | None
    ball_radius: float
    nfev: int

    @property
    def time_of_flight(self) -> float:
        """Launch to landing (centre at z = 0), s."""
        return self.landing_time

    @property
    def r0(self) -> np.ndarray:
        """Launch point (m)."""
        return self.r[0]

    @property
    def v0(self) -> np.ndarray:
        """Launch velocity (m/s)."""
        return self.v[0]


def check_r0(r0, ball: BallParams) -> np.ndarray:
    """The launch point (3,) m with its height above the ball radius, or :class:`InputError`."""
    r0 = as_finite_array("r0", r0, shape=(3,))
    if r0[2] <= ball.radius:
        raise InputError(f"r0 height z = {r0[2]:g} m must be above the ball radius {ball.radius:g} m")
    return r0


def check_launch(r0, v0, w0, ball: BallParams, aero: AeroParams):
    """``(r0, v0, w0)`` as float arrays, each checked (:func:`check_r0`, speed and spin limits)."""
    return check_r0(r0, ball), check_velocity("v0", v0, aero), check_spin("w0", w0, aero)


def _net_crossing(t, x, z, court: CourtParams, R: float) -> NetCrossing:
    return NetCrossing(t=float(t), x=float(x), z=float(z), net_height=float(court.net_height(x)),
                       clearance=float(court.net_clearance(x, z, R)))


def _nonfinite(where: str, t: float):
    return SolverError(f"{where} flight state became non-finite at t = {t:.4g} s: the launch (v0, w0) is outside "
                       "what the coefficient model can integrate")


# ---- reference path: DOP853 on (r, v, w) ---------------------------------------------------------
def reference_rhs(model: str, ball: BallParams, aero: AeroParams):
    """The 9-state ODE ``d(r, v, w)/dt`` of the module docstring, written on vectors."""
    law = coefficient_law(model, ball, aero)
    k, g, L = ball.k, ball.g, aero.spin_decay_length
    decay = model != "vacuum"

    def rhs(t, s):
        v, w = s[3:6], s[6:9]
        V = math.sqrt(v @ v)
        c = np.cross(w, v)          # = w_perp x v
        cn = math.sqrt(c @ c)       # = |w_perp| V
        cd, cl = law(V, cn / V)
        a = -k * cd * V * v
        if cn > 0.0:
            a = a + (k * cl * V * V / cn) * c
        a[2] -= g
        dw = -w * (V / L) if decay else 0.0 * w
        return np.concatenate([v, a, dw])
    return rhs


class _TooManyEvaluations(Exception):
    pass


def _fly_reference(r0, v0, w0, model, ball, court, aero, n_samples) -> Flight:
    rhs0 = reference_rhs(model, ball, aero)
    R = ball.radius
    count = [0]

    def rhs(t, s):
        count[0] += 1
        if count[0] > aero.max_evaluations:
            raise _TooManyEvaluations
        out = rhs0(t, s)
        if not np.all(np.isfinite(out)):
            raise _nonfinite("reference", t)
        return out

    def land(t, s):
        return s[2]
    land.terminal, land.direction = True, -1.0

    def touch(t, s):
        return s[2] - R
    touch.direction = -1.0

    def net(t, s):
        return s[1] - court.net_y
    net.direction = 1.0

    try:
        from scipy.integrate import solve_ivp  # imported here: scipy.integrate costs ~0.3 s at start-up

        sol = solve_ivp(rhs, (0.0, aero.t_max), np.concatenate([r0, v0, w0]), method="DOP853",
                        rtol=aero.rtol, atol=aero.atol, events=(land, touch, net), dense_output=True)
    except _TooManyEvaluations:
        raise SolverError(f"reference flight needed more than {aero.max_evaluations} evaluations (data/aero.toml "
                          "integrator.max_evaluations): the launch (v0, w0) makes the ODE too stiff to be a serve") from None
    if sol.status == -1:
        raise SolverError(f"reference flight integration failed: {sol.message}")
    if sol.status != 1 or len(sol.t_events[0]) == 0:
        raise SolverError(f"ball did not land within t_max = {aero.t_max:g} s (data/aero.toml "
                          "integrator.t_max); launch is not a serve")
    tl, sl = float(sol.t_events[0][0]), sol.y_events[0][0]
    tb, sb = float(sol.t_events[1][0]), sol.y_events[1][0]
    crossing = None
    if len(sol.t_events[2]):
        tn, sn = sol.t_events[2][0], sol.y_events[2][0]
        crossing = _net_crossing(tn, sn[0], sn[2], court, R)
    t = np.linspace(0.0, tl, int(n_samples))
    y = sol.sol(t).T
    y[0], y[-1] = np.concatenate([r0, v0, w0]), sl
    return Flight(model=model, method="reference", t=t, r=y[:, 0:3], v=y[:, 3:6], w=y[:, 6:9],
                  landing_point=np.array([sl[0], sl[1], 0.0]), landing_velocity=sl[3:6].copy(),
                  landing_time=tl, bounce_point=np.array([sb[0], sb[1], 0.0]), bounce_velocity=sb[3:6].copy(),
                  bounce_time=tb, net=crossing, ball_radius=R, nfev=int(sol.nfev))


# ---- fast path: scalar RK4 on (r, v, |w|) ---------------------------------------------------------
class NoLanding(Exception):
    """The fast path did not reach the ground within ``t_max`` (caught by the aim solver)."""


def fast_accel(model: str, ball: BallParams, aero: AeroParams, w0):
    """``f(vx, vy, vz, W) -> (ax, ay, az, dW/dt)`` for spin ``W u`` with the fixed axis
    ``u = w0/|w0|`` (floats only); the laws get ``W_perp = W |u x v| / V``."""
    k, g, L = ball.k, ball.g, aero.spin_decay_length
    if model == "vacuum":
        return lambda vx, vy, vz, W: (0.0, 0.0, -g, 0.0)
    law = coefficient_law(model, ball, aero)
    W0 = math.sqrt(w0[0] ** 2 + w0[1] ** 2 + w0[2] ** 2)
    ux, uy, uz = (w0[0] / W0, w0[1] / W0, w0[2] / W0) if W0 > 0 else (0.0, 0.0, 0.0)

    def f(vx, vy, vz, W):
        V = math.sqrt(vx * vx + vy * vy + vz * vz)
        cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx  # u x v
        cn = math.sqrt(cx * cx + cy * cy + cz * cz)                           # |u x v| = |u_perp| V
        cd, cl = law(V, W * cn / V)
        kd = -k * cd * V
        km = k * cl * V * V / cn if cn > 0.0 else 0.0
        return kd * vx + km * cx, kd * vy + km * cy, kd * vz + km * cz - g, -W * V / L
    return f


def _rk4_step(s, a, f, h):
    """One classical RK4 step of length ``h`` (s) from state ``s = (x, y, z, vx, vy, vz, W)`` with
    ``a = f(vx, vy, vz, W)``; plain arithmetic, so one ball (floats) or N balls (arrays)."""
    x, y, z, vx, vy, vz, W = s
    h2, h6 = 0.5 * h, h / 6.0
    vx2, vy2, vz2, W2 = vx + h2 * a[0], vy + h2 * a[1], vz + h2 * a[2], W + h2 * a[3]
    b = f(vx2, vy2, vz2, W2)
    vx3, vy3, vz3, W3 = vx + h2 * b[0], vy + h2 * b[1], vz + h2 * b[2], W + h2 * b[3]
    c = f(vx3, vy3, vz3, W3)
    vx4, vy4, vz4, W4 = vx + h * c[0], vy + h * c[1], vz + h * c[2], W + h * c[3]
    d = f(vx4, vy4, vz4, W4)
    return (x + h6 * (vx + 2.0 * (vx2 + vx3) + vx4), y + h6 * (vy + 2.0 * (vy2 + vy3) + vy4),
            z + h6 * (vz + 2.0 * (vz2 + vz3) + vz4), vx + h6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
            vy + h6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1]), vz + h6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
            W + h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3]))


def _rk4_flight(r0, v0, w0, f, dt, t_max, z_stop, keep_all):
    """Integrate with fixed-step RK4 until the centre height drops to ``z_stop``, at most
    ``ceil(t_max / dt)`` steps (else :class:`NoLanding`; a non-finite state is a SolverError).

    Returns the list of nodes ``(t, (x, y, z, vx, vy, vz, W), (ax, ay, az, dW))``: every node when
    ``keep_all``, else the last two (enough for the Hermite landing).
    """
    x, y, z = float(r0[0]), float(r0[1]), float(r0[2])
    vx, vy, vz = float(v0[0]), float(v0[1]), float(v0[2])
    W = math.sqrt(float(w0[0]) ** 2 + float(w0[1]) ** 2 + float(w0[2]) ** 2)
    a = f(vx, vy, vz, W)
    t = 0.0
    st = (x, y, z, vx, vy, vz, W)
    nodes = [(t, st, a)]
    n_max = int(math.ceil(t_max / dt))
    for _ in range(n_max):
        st = _rk4_step(st, a, f, dt)
        t += dt
        if not math.isfinite(sum(st)):
            raise _nonfinite("fast", t)
        a = f(*st[3:])
        node = (t, st, a)
        if keep_all:
            nodes.append(node)
        else:
            nodes = [nodes[-1], node]
        if st[2] <= z_stop:
            return nodes
    raise NoLanding(f"ball did not land within t_max = {t_max:g} s")


def hermite(p0, d0, p1, d1, th, dt):
    """Cubic Hermite value and derivative at ``th`` in [0, 1] of a step of length ``dt``
    (elementwise: scalars or arrays of steps, as :func:`fly_batch` uses it)."""
    t2, t3 = th * th, th * th * th
    val = (2 * t3 - 3 * t2 + 1) * p0 + (t3 - 2 * t2 + th) * dt * d0 + (-2 * t3 + 3 * t2) * p1 + (t3 - t2) * dt * d1
    der = ((6 * t2 - 6 * th) * p0 + (3 * t2 - 4 * th + 1) * dt * d0 + (-6 * t2 + 6 * th) * p1
           + (3 * t2 - 2 * th) * dt * d1) / dt
    return val, der


def _node_derivative(node):
    s, a = node[1], node[2]
    return (s[3], s[4], s[5], a[0], a[1], a[2], a[3])


def _hermite_crossing(n0, n1, comp, level):
    """State ``(t, state7)`` where component ``comp`` of the Hermite interpolant between nodes
    ``n0`` and ``n1`` equals ``level`` (it must be bracketed): Newton with bisection safeguard,
    at most :data:`HERMITE_MAX_ITERATIONS` iterations."""
    dt = n1[0] - n0[0]
    s0, s1 = n0[1], n1[1]
    d0, d1 = _node_derivative(n0), _node_derivative(n1)
    p0, p1 = s0[comp] - level, s1[comp] - level
    lo, hi = 0.0, 1.0
    th = p0 / (p0 - p1) if p0 != p1 else 0.5
    for _ in range(HERMITE_MAX_ITERATIONS):
        val, der = hermite(p0, d0[comp], p1, d1[comp], th, dt)
        if (val > 0) == (p0 > 0):
            lo = th
        else:
            hi = th
        step = val / (der * dt) if der != 0.0 else 0.0
        new = th - step
        if not lo <= new <= hi or step == 0.0:
            new = 0.5 * (lo + hi)
        if abs(new - th) < 1e-15:
            th = new
            break
        th = new
    state = tuple(hermite(s0[i], d0[i], s1[i], d1[i], th, dt)[0] for i in range(7))
    return n0[0] + th * dt, state


def fast_landing(r0, v0, w0, f, aero: AeroParams, z_plane: float):
    """``(x, y, t)`` where the centre reaches ``z_plane`` on the fast path (``f``:
    :func:`fast_accel`); raises :class:`NoLanding` past ``t_max``."""
    nodes = _rk4_flight(r0, v0, w0, f, aero.fast_step, aero.t_max, z_plane, keep_all=False)
    t, s = _hermite_crossing(nodes[0], nodes[1], 2, z_plane)
    return s[0], s[1], t


def _crossing_in(nodes, comp, level, rising):
    for n0, n1 in zip(nodes[:-1], nodes[1:]):
        a, b = n0[1][comp] - level, n1[1][comp] - level
        if (a < 0 <= b) if rising else (a > 0 >= b):
            return _hermite_crossing(n0, n1, comp, level)
    return None


def _fly_fast(r0, v0, w0, model, ball, court, aero) -> Flight:
    f = fast_accel(model, ball, aero, w0)
    try:
        nodes = _rk4_flight(r0, v0, w0, f, aero.fast_step, aero.t_max, 0.0, keep_all=True)
    except NoLanding as exc:
        raise SolverError(f"{exc} (data/aero.toml integrator.t_max); launch is not a serve") from exc
    tl, sl = _hermite_crossing(nodes[-2], nodes[-1], 2, 0.0)
    tb, sb = _crossing_in(nodes, 2, ball.radius, rising=False)
    net = _crossing_in(nodes, 1, court.net_y, rising=True)
    crossing = None
    if net is not None and net[0] <= tl:
        crossing = _net_crossing(net[0], net[1][0], net[1][2], court, ball.radius)
    W0 = float(np.linalg.norm(w0))
    u = w0 / W0 if W0 > 0 else np.zeros(3)
    S = np.array([n[1] for n in nodes[:-1]] + [sl])
    t = np.array([n[0] for n in nodes[:-1]] + [tl])
    return Flight(model=model, method="fast", t=t, r=S[:, 0:3], v=S[:, 3:6], w=S[:, 6:7] * u,
                  landing_point=np.array([sl[0], sl[1], 0.0]), landing_velocity=np.array(sl[3:6]),
                  landing_time=tl, bounce_point=np.array([sb[0], sb[1], 0.0]),
                  bounce_velocity=np.array(sb[3:6]), bounce_time=tb,
                  net=crossing, ball_radius=ball.radius, nfev=4 * (len(nodes) - 1) + 1)


# ---- fast path, batched: the same RK4 and Hermite events on N balls as arrays --------------------
@dataclass(frozen=True)
class Flights:
    """N fast-path flights (:func:`fly_batch`); rows of balls that did not land are NaN.

    Attributes
    ----------
    landing_point, bounce_point : ndarray, (N, 3)
        As :class:`Flight` (m).
    landing_time, bounce_time : ndarray, (N,)
        s.
    net_time, net_x, net_z : ndarray, (N,)
        The net-plane crossing of the centre (s, m, m); NaN where the ball reaches the ground first.
    landed : ndarray, (N,) bool
        False where a ball does not land within ``t_max`` or its state is not finite (the scalar
        :func:`fly` raises :class:`SolverError` for those).
    """

    landing_point: np.ndarray
    bounce_point: np.ndarray
    landing_time: np.ndarray
    bounce_time: np.ndarray
    net_time: np.ndarray
    net_x: np.ndarray
    net_z: np.ndarray
    landed: np.ndarray

    def net(self, i: int, court: CourtParams, R: float) -> NetCrossing | None:
        """Ball ``i``'s :class:`NetCrossing`, ``None`` if it reaches the ground before the net."""
        if not np.isfinite(self.net_time[i]):
            return None
        return _net_crossing(self.net_time[i], self.net_x[i], self.net_z[i], court, R)


def per_ball(aero: AeroParams, idx) -> AeroParams:
    """``aero`` with every per-ball coefficient (an array field, one value per ball) taken at ``idx``."""
    arrays = {k: v[idx] for k, v in vars(aero).items() if isinstance(v, np.ndarray) and v.ndim == 1}
    return dataclasses.replace(aero, **arrays) if arrays else aero


def fast_accel_batch(model: str, ball: BallParams, aero: AeroParams, w0):
    """:func:`fast_accel` for N balls of spins ``w0`` (N, 3): ``f(vx, vy, vz, W)`` on (N,) arrays,
    the same operations. A coefficient of ``aero`` may be an (N,) array (one value per ball, e.g. a
    sampled drag ``cd0``): the coefficient laws are plain arithmetic."""
    k, g, L = ball.k, ball.g, aero.spin_decay_length
    w0 = np.asarray(w0, float)
    if model == "vacuum":
        zero = np.zeros(w0.shape[0])
        return lambda vx, vy, vz, W: (zero, zero, zero - g, zero)
    law = coefficient_law(model, ball, aero)
    W0 = np.sqrt(w0[:, 0] ** 2 + w0[:, 1] ** 2 + w0[:, 2] ** 2)
    Wn = np.where(W0 > 0, W0, 1.0)
    ux, uy, uz = (np.where(W0 > 0, w0[:, i] / Wn, 0.0) for i in range(3))

    def f(vx, vy, vz, W):
        V = np.sqrt(vx * vx + vy * vy + vz * vz)
        cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        cn = np.sqrt(cx * cx + cy * cy + cz * cz)
        cd, cl = law(V, W * cn / V)
        kd = -k * cd * V
        km = np.where(cn > 0.0, k * cl * V * V / np.where(cn > 0.0, cn, 1.0), 0.0)
        return kd * vx + km * cx, kd * vy + km * cy, kd * vz + km * cz - g, -W * V / L
    return f


def _rk4_flights(r0, v0, w0, f, dt, t_max, z_stop, keep_all):
    """:func:`_rk4_flight` for N balls (``r0, v0, w0`` (N, 3)): ``(t (N, K), S (7, N, K),
    A (4, N, K), count (N,), ok (N,))``, the nodes of each ball up to the first with ``z <= z_stop``
    (``count`` of them; the last two when not ``keep_all``). A ball that stopped keeps its state
    while the others fly on; ``ok`` is False where a ball does not get there within ``t_max`` or its
    state is not finite."""
    n = r0.shape[0]
    st = (*(r0[:, i].astype(float) for i in range(3)), *(v0[:, i].astype(float) for i in range(3)),
          np.sqrt(w0[:, 0] ** 2 + w0[:, 1] ** 2 + w0[:, 2] ** 2))
    a = f(*st[3:])
    n_max = int(math.ceil(t_max / dt))
    K = n_max + 1 if keep_all else 2
    Tn, Sn, An = np.zeros((n, K)), np.zeros((7, n, K)), np.zeros((4, n, K))
    Sn[:, :, 0], An[:, :, 0] = st, a
    count = np.ones(n, int)
    ok = np.zeros(n, bool)
    live = np.ones(n, bool)
    t = 0.0
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        for step in range(1, n_max + 1):
            new = _rk4_step(st, a, f, dt)
            t += dt
            st = tuple(np.where(live, u, v) for u, v in zip(new, st))
            a = tuple(np.broadcast_to(u, (n,)) for u in f(*st[3:]))
            fin = np.isfinite(sum(st))
            j = np.flatnonzero(live)
            slot = step if keep_all else 1
            if not keep_all and step > 1:
                Tn[j, 0], Sn[:, j, 0], An[:, j, 0] = Tn[j, 1], Sn[:, j, 1], An[:, j, 1]
            Tn[j, slot] = t
            Sn[:, j, slot] = np.stack(st)[:, j]
            An[:, j, slot] = np.stack(a)[:, j]
            count[j] = slot + 1
            stop = live & ((st[2] <= z_stop) | ~fin)
            ok[stop] = fin[stop]
            live &= ~stop
            if not live.any():
                break
    return Tn, Sn, An, count, ok


def _hermite_crossings(t0, s0, a0, t1, s1, a1, comp, level, live):
    """:func:`_hermite_crossing` for N node pairs (``s`` (7, N), ``a`` (4, N)), the same iteration:
    ``(t (N,), state (7, N))`` where component ``comp`` of the interpolant equals ``level``; only the
    pairs where ``live`` are solved (the others are returned at ``theta = p0 / (p0 - p1)``)."""
    n = t0.shape[0]
    dt = np.where(live, t1 - t0, 1.0)
    d0 = np.stack([s0[3], s0[4], s0[5], a0[0], a0[1], a0[2], a0[3]])
    d1 = np.stack([s1[3], s1[4], s1[5], a1[0], a1[1], a1[2], a1[3]])
    p0, p1 = s0[comp] - level, s1[comp] - level
    lo, hi = np.zeros(n), np.ones(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        th = np.where(p0 != p1, p0 / np.where(p0 != p1, p0 - p1, 1.0), 0.5)
        live = live.copy()
        for _ in range(HERMITE_MAX_ITERATIONS):
            if not live.any():
                break
            val, der = hermite(p0, d0[comp], p1, d1[comp], th, dt)
            up = (val > 0) == (p0 > 0)
            lo = np.where(live & up, th, lo)
            hi = np.where(live & ~up, th, hi)
            step = np.where(der != 0.0, val / np.where(der != 0.0, der * dt, 1.0), 0.0)
            new = th - step
            bis = ~((lo <= new) & (new <= hi)) | (step == 0.0)
            new = np.where(bis, 0.5 * (lo + hi), new)
            conv = np.abs(new - th) < 1e-15
            th = np.where(live, new, th)
            live &= ~conv
    state = np.stack([hermite(s0[i], d0[i], s1[i], d1[i], th, dt)[0] for i in range(7)])
    return t0 + th * dt, state


def _pair(Tn, Sn, An, j):
    """Nodes ``j`` and ``j + 1`` (``j`` (N,)) of every ball."""
    r = np.arange(Tn.shape[0])
    return Tn[r, j], Sn[:, r, j], An[:, r, j], Tn[r, j + 1], Sn[:, r, j + 1], An[:, r, j + 1]


def _first_crossings(Sn, count, comp, level, rising):
    """Index ``j`` of every ball's first node pair bracketing ``level`` (as :func:`_crossing_in`),
    -1 where none."""
    v = Sn[comp] - level
    a_, b_ = v[:, :-1], v[:, 1:]
    br = (a_ < 0) & (0 <= b_) if rising else (a_ > 0) & (0 >= b_)
    br &= np.arange(v.shape[1] - 1)[None, :] < (count - 1)[:, None]
    return np.where(br.any(axis=1), np.argmax(br, axis=1), -1)


def _check_balls(r0, v0, w0, ball, aero):
    """``(r0, v0, w0)`` (N, 3) checked as :func:`check_launch` checks one ball."""
    r0 = as_finite_array("r0", r0)
    if r0.ndim != 2 or r0.shape[1] != 3:
        raise InputError(f"r0 must have shape (N, 3) (m), got {r0.shape}")
    n = r0.shape[0]
    v0 = np.broadcast_to(check_velocity("v0", v0, aero, last=True), (n, 3))
    w0 = np.broadcast_to(check_spin("w0", w0, aero, last=True), (n, 3))
    if np.any(r0[:, 2] <= ball.radius):
        raise InputError(f"r0 heights z = {r0[:, 2].min():g} m must be above the ball radius {ball.radius:g} m")
    return r0, v0, w0


def fast_landing_batch(r0, v0, w0, model: str, ball: BallParams, aero: AeroParams, z_plane: float):
    """:func:`fast_landing` for N balls (``r0, v0, w0`` (N, 3); ``aero`` may hold per-ball
    coefficients, :func:`fast_accel_batch`): ``(x, y, t, landed)`` (N,) where each centre reaches
    ``z_plane``; ``landed`` False where it does not within ``t_max``. No input checks (the aim solver's
    inner loop)."""
    f = fast_accel_batch(model, ball, aero, w0)
    Tn, Sn, An, count, ok = _rk4_flights(r0, v0, w0, f, aero.fast_step, aero.t_max, z_plane, keep_all=False)
    t, st = _hermite_crossings(*_pair(Tn, Sn, An, np.zeros(len(ok), int)), 2, z_plane, ok)
    return st[0], st[1], t, ok


def fly_batch(r0, v0, w0, model: str | None = None, *, ball: BallParams | None = None,
              court: CourtParams | None = None, aero: AeroParams | None = None) -> Flights:
    """N balls flown by the fast method of :func:`fly` at once: the same RK4 steps and Hermite
    events, evaluated on arrays (the nodes of every ball are those of ``fly(..., method="fast")``).

    Parameters
    ----------
    r0 : array (N, 3); v0, w0 : array (N, 3) or (3,)
        Launch states (m, m/s, rad/s), each checked as :func:`fly` checks one.
    model : str, optional
        Coefficient model (default ``data/aero.toml`` ``model.default``).
    aero : AeroParams, optional
        A coefficient may be an (N,) array: one value per ball.

    Returns
    -------
    Flights
        Landing, bounce and net crossing of every ball; ``landed`` False where a ball does not land.
    """
    ball = BallParams.from_data() if ball is None else ball
    court = CourtParams.from_data() if court is None else court
    aero = AeroParams.from_data() if aero is None else aero
    model = model_name(model, aero)
    r0, v0, w0 = _check_balls(r0, v0, w0, ball, aero)
    f = fast_accel_batch(model, ball, aero, w0)
    Tn, Sn, An, count, ok = _rk4_flights(r0, v0, w0, f, aero.fast_step, aero.t_max, 0.0, keep_all=True)
    n = len(ok)
    tl, sl = _hermite_crossings(*_pair(Tn, Sn, An, np.maximum(count - 2, 0)), 2, 0.0, ok)
    jb = _first_crossings(Sn, count, 2, ball.radius, rising=False)
    jn = _first_crossings(Sn, count, 1, court.net_y, rising=True)
    ok &= jb >= 0
    tb, sb = _hermite_crossings(*_pair(Tn, Sn, An, np.maximum(jb, 0)), 2, ball.radius, ok)
    has_net = ok & (jn >= 0)
    tn, sn = _hermite_crossings(*_pair(Tn, Sn, An, np.maximum(jn, 0)), 1, court.net_y, has_net)
    has_net &= tn <= tl
    nan = np.where(ok, 1.0, np.nan)
    z = np.zeros(n)
    return Flights(landing_point=np.stack([sl[0], sl[1], z], 1) * nan[:, None],
                   bounce_point=np.stack([sb[0], sb[1], z], 1) * nan[:, None], landing_time=tl * nan,
                   bounce_time=tb * nan, net_time=np.where(has_net, tn, np.nan),
                   net_x=np.where(has_net, sn[0], np.nan), net_z=np.where(has_net, sn[2], np.nan), landed=ok)


def fly(r0, v0, w0, model: str | None = None, *, ball: BallParams | None = None,
        court: CourtParams | None = None, aero: AeroParams | None = None,
        method: str = "reference", n_samples: int | None = None) -> Flight:
    """Fly a ball from ``r0`` (m) with velocity ``v0`` (m/s) and spin ``w0`` (rad/s) to landing.

    Parameters
    ----------
    r0, v0, w0 : array_like, (3,)
        Launch state in the court frame; ``r0`` above the ball radius, ``0 < |v0| <= speed_max``
        and ``|w0| <= spin_max`` (``data/aero.toml`` ``[limits]``).
    model : {"vacuum", "robinson2018", "constant"}, optional
        Coefficient model (default ``data/aero.toml`` ``model.default``, robinson2018).
    ball, court, aero : optional
        Parameters (``from_data()`` by default).
    method : {"reference", "fast"}
        ``"reference"``: DOP853 (rtol/atol from data) with events, ``n_samples`` uniform samples.
        ``"fast"``: fixed-step RK4 (``fast_step``), samples at the steps, Hermite events.
    n_samples : int, optional
        Reference samples (default ``integrator.n_samples``).

    Returns
    -------
    Flight
        With the landing (centre at z = 0), the bounce (centre at z = R) and the net crossing.
        Raises :class:`InputError` on bad input (non-finite, ball below its radius, zero or too
        large speed, too large spin, unknown model or method) and :class:`SolverError` if it does
        not land within ``t_max``, needs more than ``max_evaluations``, or its state blows up.
    """
    ball = BallParams.from_data() if ball is None else ball
    court = CourtParams.from_data() if court is None else court
    aero = AeroParams.from_data() if aero is None else aero
    model = model_name(model, aero)
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    r0, v0, w0 = check_launch(r0, v0, w0, ball, aero)
    if method == "reference":
        n = aero.n_samples if n_samples is None else int(check_range("n_samples", n_samples, 2, 1e6))
        return _fly_reference(r0, v0, w0, model, ball, court, aero, n)
    return _fly_fast(r0, v0, w0, model, ball, court, aero)
