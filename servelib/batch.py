"""N perturbations of the three serves through ball -> impact -> IK -> trajectory -> dynamics as arrays.

A *sample* is one value of every uncertain input of ``data/uncertainty.toml`` (drag, lift, contact
height, spin, e_A, mu, T, theta^(I), arm mass, IK trunk weight), applied to the flat, slice and kick
serves of one mode. :func:`run_batch` evaluates N samples (N = 1 for one) with arrays on the leading
axis, each stage by the library's batched function (the tests check those against independent
references), and returns :class:`ServeOutputs` per serve.

Stages of the batched path:

* ball (Sec. 3): paper mode flies the published launch vectors in vacuum from the impact point they
  imply (the same for every sample: computed once); physics mode solves the aims of all samples with
  :func:`servelib.aero.aim.solve_aim_batch` (the aim's iteration per sample, every round's flights
  integrated together) and flies them with :func:`servelib.aero.flight.fly_batch` (the fast
  method); a sample whose aim does not converge or whose ball does not land is redone by the
  scalar :func:`~servelib.aero.aim.solve_aim` and ``fly(method="fast")``;
* impact: :func:`servelib.impact.racket_from_ball` on all samples at once (it broadcasts); e_A enters
  linearly through ``v_n = v0.n + lambda / (1 + e_A)``, so one call at the nominal e_A is corrected
  per sample;
* impact-posture IK (Sec. 4, Table 1): :func:`servelib.ik.solve_impact_postures`, Newton's method
  on the KKT conditions with the joint ranges as an active set, started from the nominal posture;
  samples that do not converge go to :func:`servelib.ik.solve_impact_posture`;
* law: the closed-form laws ``paper`` (cubic KKT, Eq. 22, Sec. 4.3,
  :func:`servelib.trajectory.kkt_coefficients`) and ``min_jerk`` (quintic KKT,
  :func:`servelib.laws.min_jerk.quintic_kkt`), one batched ``numpy.linalg.solve`` per serve;
* inverse dynamics (Sec. 5): :func:`servelib.dynamics.inverse_dynamics` over all samples and times;
  the torques are linear in the arm's mass scale (masses and inertias scaled together, centres of
  mass kept), so two evaluations (scale 1 and 2) give every sample's torques exactly.

Angles in rad inside (degree offsets only in the data file), SI units, court frame C and body frame B
as :mod:`servelib.kinematics`.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from servelib import aero, dynamics, ik, laws, trajectory
from servelib.aero.aim import solve_aim, solve_aim_batch
from servelib.aero.coefficients import AeroParams, BallParams
from servelib.aero.flight import Flights, fly, fly_batch
from servelib.aero.paper import ServeSpec, paper_impact_fit
from servelib.court import CourtParams, judge_serve
from servelib.errors import InputError, ServelibError, SolverError
from servelib.impact import ImpactParams, racket_from_ball
from servelib.kinematics import N_JOINTS, ChainModel, forward_kinematics, head_jacobian, to_body
from servelib.laws.min_jerk import quintic_kkt, quintic_values
from servelib.params import data_dir, load

SERVES = aero.SERVES
MODES = aero.MODES
#: Laws with a closed form, batched here.
BATCH_LAWS = ("paper", "min_jerk")
#: Every uncertain input, in the order of ``data/uncertainty.toml``.
INPUTS = ("cd0", "lift_scale", "contact_height", "spin_scale", "e_A", "mu", "T", "theta_I_3", "theta_I_6",
          "arm_mass_scale", "ik_torso_weight_log10")
#: Bodies (``servelib.kinematics.BODIES`` order) whose mass and inertia ``arm_mass_scale`` scales.
ARM_BODIES = (1, 2, 3)
#: Trunk joints whose IK weight is ``10**ik_torso_weight_log10`` (paper numbers 1-3).
TRUNK_JOINTS = (0, 1, 2)

@dataclass(frozen=True)
class Context:
    """Everything a sample's evaluation reads from the data files, built once per (mode, law)."""

    mode: str
    law: str
    model: ChainModel
    ikp: ik.IKParams
    tp: trajectory.TrajectoryParams
    settings: object
    body: dynamics.BodyParams
    body2: dynamics.BodyParams
    impact: ImpactParams
    aero: AeroParams
    ball: BallParams
    court: CourtParams
    specs: dict
    fit_point: np.ndarray
    nominal_q: dict
    nominal_h: dict
    table1: dict
    samples: int


def scaled_body(body: dynamics.BodyParams, scale: float) -> dynamics.BodyParams:
    """``body`` with the masses and inertias of :data:`ARM_BODIES` times ``scale`` (centres kept)."""
    m, inertia = np.array(body.masses), np.array(body.inertia_local)
    for k in ARM_BODIES:
        m[k] *= scale
        inertia[k] *= scale
    return dynamics.BodyParams(masses=m, com_local=body.com_local, inertia_local=inertia, g=body.g,
                               subject=body.subject)


def nominal_inputs() -> dict:
    """The value every input has in the other data files (what the ledger's single run uses)."""
    a = AeroParams.from_data()
    ip = ImpactParams.from_data()
    w = ik.IKParams.from_data().weights
    return {"cd0": a.cd0, "lift_scale": 1.0, "contact_height": a.physics_impact_point[2], "spin_scale": 1.0,
            "e_A": ip.apparent_cor, "mu": ip.mu, "T": 0.3, "theta_I_3": 0.0, "theta_I_6": 0.0,
            "arm_mass_scale": 1.0, "ik_torso_weight_log10": float(np.log10(w[0]))}


def context(mode: str, law: str) -> Context:
    """The :class:`Context` of ``mode`` and ``law`` (nominal IK postures by the per-serve solver),
    cached per data folder and its files' state (``SERVELIB_DATA`` or an edited file gives a new one)."""
    folder = data_dir()
    state = tuple((str(p.relative_to(folder)), p.stat().st_mtime_ns, p.stat().st_size)
                  for p in sorted(folder.glob("**/*.toml")))
    # built with one BLAS thread, as in a Dask worker: the nominal postures (and so every sample)
    # have the same bits in any process
    with threadpool_limits(limits=1, user_api="blas"):
        return _context(mode, law, str(folder), state)


@functools.lru_cache(maxsize=8)
def _context(mode: str, law: str, folder: str, state: tuple) -> Context:
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if law not in BATCH_LAWS:
        raise InputError(f"law must be one of the closed-form laws {BATCH_LAWS}, got {law!r}")
    model = ChainModel.from_data()
    ikp = ik.IKParams.from_data()
    tp = trajectory.TrajectoryParams.from_data()
    body = dynamics.BodyParams.from_data(model)
    a, b, c = AeroParams.from_data(), BallParams.from_data(), CourtParams.from_data()
    specs = {s: ServeSpec.from_data(s, a) for s in SERVES}
    fit = paper_impact_fit(specs, ball=b, aero=a).point
    nom = nominal_inputs()
    ip = ImpactParams.from_data()
    nq, nh = {}, {}
    for s in SERVES:
        r0, v, w, _ = _launch_one(mode, s, nom, a, b, specs, fit)
        rk = racket_from_ball(v, w, ip)
        res = ik.solve_impact_posture(model, to_body(model, r0), rk.n_face_W, ikp)
        nq[s], nh[s] = res.q, res.hip_height
    d = load("paper")
    t1 = {s: d.array(f"serve.{s}.q_final", "deg", (N_JOINTS,), -360, 360) for s in SERVES}
    n = load("uncertainty").integer("study.samples_per_serve", "1", 3, 100_000)
    return Context(mode=mode, law=law, model=model, ikp=ikp, tp=tp,
                   settings=laws.LawSettings.from_data(model, traj=tp), body=body, body2=scaled_body(body, 2.0),
                   impact=ip, aero=a, ball=b, court=c, specs=specs, fit_point=np.asarray(fit), nominal_q=nq,
                   nominal_h=nh, table1=t1, samples=n)


# --------------------------------------------------------------------------------------------------
# Ball (Sec. 3)
# --------------------------------------------------------------------------------------------------
def sample_aero(a: AeroParams, x: dict) -> AeroParams:
    """``a`` with the sample's drag ``cd0`` and lift factor (robinson2018 law, data/aero.toml)."""
    return dataclasses.replace(a, cd0=float(x["cd0"]), cl_w=a.cl_w * float(x["lift_scale"]),
                               cl_vw=a.cl_vw * float(x["lift_scale"]))


def _launch_one(mode, serve, x, a, b, specs, fit):
    """``(r0, v, w, aero)`` of one serve of one sample (court frame; m, m/s, rad/s)."""
    sp = specs[serve]
    w = np.asarray(sp.spin, float) * float(x["spin_scale"])
    if mode == "paper":
        return np.asarray(fit, float), np.asarray(sp.published_launch_velocity, float), w, a
    aa = sample_aero(a, x)
    r0 = np.array([a.physics_impact_point[0], a.physics_impact_point[1], float(x["contact_height"])])
    sol = solve_aim(r0, sp.speed, w, sp.target, aa.default_model, at=aa.physics_aim_at, ball=b, aero=aa)
    return r0, sol.launch_velocity, w, aa


def _flight_one(ctx, r0, v, w, aa):
    model = "vacuum" if ctx.mode == "paper" else aa.default_model
    fl = fly(r0, v, w, model, ball=ctx.ball, court=ctx.court, aero=aa, method="fast")
    return fl, judge_serve(fl, ctx.court)


def _sample_aero_batch(a: AeroParams, X: dict) -> AeroParams:
    """``a`` with one drag ``cd0`` and lift factor per sample ((N,) coefficient arrays, as
    :func:`servelib.aero.flight.fly_batch` takes them)."""
    ls = np.asarray(X["lift_scale"], float)
    return dataclasses.replace(a, cd0=np.asarray(X["cd0"], float), cl_w=a.cl_w * ls, cl_vw=a.cl_vw * ls)


def _judge_batch(ctx: Context, fb: Flights):
    """``(net clearance (N,) m, NaN before the net; legal (N,))`` of N flights
    (:func:`servelib.court.judge_serve` on each)."""
    from types import SimpleNamespace

    n = len(fb.landed)
    clear, legal = np.full(n, np.nan), np.zeros(n, bool)
    for i in np.flatnonzero(fb.landed):
        net = fb.net(i, ctx.court, ctx.ball.radius)
        legal[i] = judge_serve(SimpleNamespace(bounce_point=fb.bounce_point[i], net=net), ctx.court).legal
        clear[i] = np.nan if net is None else net.clearance
    return clear, legal


# --------------------------------------------------------------------------------------------------
# Closed-form laws (Sec. 4.3)
# --------------------------------------------------------------------------------------------------
def law_coefficients(law, J, delta, v, T, free):
    """Coefficients of N closed-form swings: the cubic's ``(c1, c2, c3)`` (N, 12) each
    (:func:`servelib.trajectory.kkt_coefficients`) or the minimum-jerk ``b`` (N, 12, 3)
    (:func:`servelib.laws.min_jerk.quintic_kkt`, zero final acceleration; 0 on frozen joints)."""
    if law == "paper":
        return trajectory.kkt_coefficients(J, delta, v, T, free)[:3]
    idx = np.flatnonzero(free)
    b = np.zeros(delta.shape + (3,))
    b[:, idx, :] = quintic_kkt(delta[:, idx], T, J[:, :, idx], v, "zero")[0]
    return b


def evaluate_law(law, qI, coeffs, T, s):
    """``q, qd, qdd`` (N, M, 12) at normalised times ``s`` (M,) of N closed-form swings
    (:func:`servelib.trajectory.cubic_values`, :func:`servelib.laws.min_jerk.quintic_values`)."""
    if law == "paper":
        return trajectory.cubic_values(qI, *coeffs, T, s)
    return quintic_values(qI, coeffs, T, s)


# --------------------------------------------------------------------------------------------------
# N samples
# --------------------------------------------------------------------------------------------------
@dataclass
class ServeOutputs:
    """One serve's outputs for N samples (leading axis N; one sample: N = 1).

    ``launch_velocity``, ``spin`` (N, 3); ``landing_point``, ``bounce_point`` (N, 3) m; ``legal`` (N,);
    ``net_clearance`` (N,) m (NaN if the ball does not reach the net); ``v_racket``, ``n_face`` (N, 3);
    ``angle_normal_racket_deg``, ``angle_normal_ball_deg`` (N,); ``q_final`` (N, 12) rad;
    ``hip_height`` (N,) m; ``normal_dot`` (N,); ``ik_fallback`` (N,) bool; ``T`` (N,) s; ``t`` (N, M)
    s; ``q``, ``qd``, ``qdd`` (N, M, 12); ``tau``, ``tau_in``, ``tau_g`` (N, M, 12) N m.
    """

    launch_velocity: np.ndarray
    spin: np.ndarray
    landing_point: np.ndarray
    bounce_point: np.ndarray
    legal: np.ndarray
    net_clearance: np.ndarray
    v_racket: np.ndarray
    n_face: np.ndarray
    angle_normal_racket_deg: np.ndarray
    angle_normal_ball_deg: np.ndarray
    q_final: np.ndarray
    hip_height: np.ndarray
    normal_dot: np.ndarray
    ik_fallback: np.ndarray
    T: np.ndarray
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    tau_in: np.ndarray
    tau_g: np.ndarray


def _check_samples(X: dict) -> tuple[dict, int]:
    missing = [k for k in INPUTS if k not in X]
    if missing:
        raise InputError(f"samples must give every input of data/uncertainty.toml; missing {missing}")
    arrs = {k: np.atleast_1d(np.asarray(X[k], dtype=float)) for k in INPUTS}
    n = {a.shape for a in arrs.values()}
    if len(n) != 1 or len(next(iter(n))) != 1:
        raise InputError(f"every input must be a 1-D array of the same length, got shapes {sorted(n)}")
    for k, a in arrs.items():
        if not np.all(np.isfinite(a)):
            raise InputError(f"input {k} must be finite")
    if np.any(arrs["T"] <= 0):
        raise InputError("input T must be > 0 s")
    if np.any(arrs["arm_mass_scale"] <= 0):
        raise InputError("input arm_mass_scale must be > 0")
    return arrs, next(iter(n))[0]


def _q_initial(ctx, x3, x6):
    qI = np.broadcast_to(np.asarray(ctx.tp.q_initial, float), (np.size(x3), N_JOINTS)).copy()
    qI[:, 2] += np.deg2rad(x3)
    qI[:, 5] += np.deg2rad(x6)
    return qI


def _weights(ctx, lw):
    W = np.broadcast_to(ctx.ikp.weights, (np.size(lw), N_JOINTS)).copy()
    W[:, list(TRUNK_JOINTS)] = (10.0 ** np.asarray(lw, float))[:, None]
    return W


def _ball_batch(ctx, X, n):
    """Launches, flights and judgements of N samples for every serve (court frame)."""
    out = {}
    for s in SERVES:
        r0 = np.empty((n, 3))
        v = np.empty((n, 3))
        land, bounce, clear = np.empty((n, 3)), np.empty((n, 3)), np.full(n, np.nan)
        legal = np.zeros(n, bool)
        w = np.asarray(ctx.specs[s].spin, float)[None, :] * X["spin_scale"][:, None]
        if ctx.mode == "paper":  # the launch and its vacuum flight do not depend on the sample
            x0 = {k: X[k][0] for k in INPUTS}
            r, vv, ww, aa = _launch_one("paper", s, x0, ctx.aero, ctx.ball, ctx.specs, ctx.fit_point)
            fl, jd = _flight_one(ctx, r, vv, ww, aa)
            r0[:], v[:], land[:], bounce[:], legal[:] = r, vv, fl.landing_point, fl.bounce_point, jd.legal
            clear[:] = np.nan if fl.net is None else fl.net.clearance
        else:
            a, sp = ctx.aero, ctx.specs[s]
            aa = _sample_aero_batch(a, X)
            r0[:] = a.physics_impact_point
            r0[:, 2] = X["contact_height"]
            v[:], _, conv = solve_aim_batch(r0, sp.speed, w, sp.target, a.default_model, at=a.physics_aim_at,
                                            ball=ctx.ball, aero=aa)
            fb = fly_batch(r0, v, w, a.default_model, ball=ctx.ball, court=ctx.court, aero=aa)
            conv &= fb.landed
            land[:], bounce[:] = fb.landing_point, fb.bounce_point
            clear[:], legal[:] = _judge_batch(ctx, fb)
            for i in np.flatnonzero(~conv):
                xi = {k: X[k][i] for k in INPUTS}
                # not converged or not landed (the scalar solver says why), or another coefficient model
                r, vv, ww, aa = _launch_one("physics", s, xi, ctx.aero, ctx.ball, ctx.specs, ctx.fit_point)
                fl, jd = _flight_one(ctx, r, vv, ww, aa)
                r0[i], v[i], land[i], bounce[i], legal[i] = r, vv, fl.landing_point, fl.bounce_point, jd.legal
                clear[i] = np.nan if fl.net is None else fl.net.clearance
        out[s] = (r0, v, w, land, bounce, legal, clear)
    return out


def run_batch(ctx: Context, X: dict, *, ik_fallback: bool = True) -> dict:
    """N samples (``X``: ``{input: (N,)}``) through every stage as arrays: ``{serve: ServeOutputs}``."""
    X, n = _check_samples(X)
    ball = _ball_batch(ctx, X, n)
    ikp = ctx.ikp
    W = _weights(ctx, X["ik_torso_weight_log10"])
    qI = _q_initial(ctx, X["theta_I_3"], X["theta_I_6"])
    s_grid = np.linspace(0.0, 1.0, ctx.samples)
    mscale = X["arm_mass_scale"]
    out = {}
    for s in SERVES:
        r0, v, w, land, bounce, legal, clear = ball[s]
        rk, V = racket_velocities(ctx, v, w, X["e_A"])
        nf = rk.n_face_W
        r_B = to_body(ctx.model, r0)
        sol = ik.solve_impact_postures(ctx.model, r_B, nf, ikp, ctx.nominal_q[s], ctx.nominal_h[s], weights=W,
                                       fallback=ik_fallback)
        st = forward_kinematics(ctx.model, sol.q)
        J = head_jacobian(ctx.model, st)
        T = X["T"]
        delta = sol.q - qI
        coeffs = law_coefficients(ctx.law, J, delta, V, T, ctx.tp.free)
        q, qd, qdd = evaluate_law(ctx.law, qI, coeffs, T, s_grid)
        tin, tg = arm_scaled_torques(ctx, q, qd, qdd, mscale)
        out[s] = ServeOutputs(
            launch_velocity=v, spin=w, landing_point=land, bounce_point=bounce, legal=legal, net_clearance=clear,
            v_racket=V, n_face=nf, angle_normal_racket_deg=np.degrees(_angle(nf, V)),
            angle_normal_ball_deg=np.asarray(rk.angle_normal_ball_deg), q_final=sol.q, hip_height=sol.hip_height,
            normal_dot=np.sum(st.n_rkt_W * nf, -1), ik_fallback=sol.fallback, T=T.copy(),
            t=T[:, None] * s_grid[None, :], q=q, qd=qd, qdd=qdd, tau=tin + tg, tau_in=tin, tau_g=tg)
    return out


def racket_velocities(ctx: Context, v, w, e_A):
    """``(racket, V)``: :func:`servelib.impact.racket_from_ball` of N launches ``v``, ``w`` (N, 3) at
    the nominal e_A, and the racket velocities (N, 3) m/s at each sample's ``e_A`` (N,). The impulse
    ``lambda`` does not depend on e_A and ``v_n = v0.n + lambda / (1 + e_A)`` (Sec. 3), so the
    sample's velocity is the nominal one moved along the face normal."""
    rk = racket_from_ball(v, w, ctx.impact)
    e0 = ctx.impact.apparent_cor
    lam = (rk.v_normal - np.sum(ctx.impact.v_in_W * rk.n_face_W, -1)) * (1.0 + e0)
    V = rk.v_racket_W + ((lam / (1.0 + np.asarray(e_A, float)) - lam / (1.0 + e0)))[:, None] * rk.n_face_W
    return rk, V


def arm_scaled_torques(ctx: Context, q, qd, qdd, mass_scale):
    """``(tau_in, tau_g)`` (N, M, 12) N m of N swings ``q, qd, qdd`` (N, M, 12) with the masses and
    inertias of :data:`ARM_BODIES` times each sample's ``mass_scale`` (N,). Both parts are linear in
    those masses and inertias (centres of mass kept), so :func:`servelib.dynamics.inverse_dynamics`
    at scale 1 and 2 gives every scale: ``tau(k) = tau(1) + (k - 1) (tau(2) - tau(1))``."""
    n, M = q.shape[:2]
    q2, qd2, qdd2 = (np.asarray(a, float).reshape(n * M, N_JOINTS) for a in (q, qd, qdd))
    t1 = dynamics.inverse_dynamics(ctx.model, ctx.body, q2, qd2, qdd2)
    t2 = dynamics.inverse_dynamics(ctx.model, ctx.body2, q2, qd2, qdd2)
    k = np.repeat(np.asarray(mass_scale, float) - 1.0, M)[:, None]
    tin = t1.tau_in + k * (t2.tau_in - t1.tau_in)
    tg = t1.tau_g + k * (t2.tau_g - t1.tau_g)
    return tin.reshape(n, M, N_JOINTS), tg.reshape(n, M, N_JOINTS)


def _angle(a, b):
    c = np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    return np.arccos(np.clip(c, -1.0, 1.0))


def head_paths(ctx: Context, out: dict) -> dict:
    """``{serve: {measure: (N, M)}}``: :func:`servelib.pipeline.head_path_measures` of every sample's
    swing, with one FK over all samples (the measures do not depend on the hip height: distances
    from the hip-sternum axis, heights above the shoulder, the court ``x``)."""
    from servelib.pipeline import head_path_measures

    res = {}
    for s, o in out.items():
        n, M = o.q.shape[:2]
        chain = forward_kinematics(ctx.model, o.q.reshape(n * M, N_JOINTS))
        res[s] = {k: np.asarray(v).reshape(n, M) for k, v in head_path_measures(chain, ctx.model).items()}
    return res


def results_for_ledger(ctx: Context, out: dict, i: int, paths: dict | None = None) -> dict:
    """The results.json-like dict of sample ``i`` (the keys :func:`servelib.ledger.evaluate_claims`
    reads; keys the study does not compute are absent, so their claims read 'not reproducible').
    ``paths``: :func:`head_paths` of ``out`` (computed here if omitted)."""
    if paths is None:
        paths, j = head_paths(ctx, {s: _row(o, i) for s, o in out.items()}), 0
    else:
        j = i
    serves = {}
    for s, o in out.items():
        v = o.launch_velocity[i].tolist()
        serves[s] = {
            "spin": o.spin[i].tolist(), "speed": float(np.linalg.norm(o.launch_velocity[i])),
            "launch_velocity": {"paper": v if ctx.mode == "paper" else None,
                                "physics": v if ctx.mode == "physics" else None},
            "landing_point": o.landing_point[i].tolist(), "bounce_point": o.bounce_point[i].tolist(),
            "legal": bool(o.legal[i]), "racket_velocity": o.v_racket[i].tolist(), "face_normal": o.n_face[i].tolist(),
            "angle_normal_racket_deg": float(o.angle_normal_racket_deg[i]),
            "angle_normal_ball_deg": float(o.angle_normal_ball_deg[i]),
            "q_final_deg": np.rad2deg(o.q_final[i]).tolist(), "normal_dot": float(o.normal_dot[i]),
            "hip_height": float(o.hip_height[i]), "T": float(o.T[i]),
            "head_path": {k: a[j] for k, a in paths[s].items()},
            "t": o.t[i], "q": o.q[i], "tau": o.tau[i], "tau_in": o.tau_in[i], "tau_g": o.tau_g[i],
        }
    return {"mode": ctx.mode, "law": ctx.law, "serves": serves}


def _row(o: ServeOutputs, i: int) -> ServeOutputs:
    return ServeOutputs(**{f.name: getattr(o, f.name)[i:i + 1] for f in dataclasses.fields(o)})


def table1_rms(ctx: Context, out: dict) -> dict:
    """``{serve: (N,)}`` RMS over theta_1..theta_10 of the impact posture minus Table 1 (deg)."""
    return {s: np.sqrt(np.mean((np.rad2deg(o.q_final[:, :10]) - ctx.table1[s][:10]) ** 2, axis=1))
            for s, o in out.items()}


__all__ = ["BATCH_LAWS", "INPUTS", "Context", "context", "nominal_inputs", "run_batch", "racket_velocities", "arm_scaled_torques",
           "law_coefficients", "evaluate_law", "results_for_ledger",
           "table1_rms", "ServeOutputs", "ServelibError", "SolverError"]
