"""A serve specification -> every stage's result (floor 4 of the layout).

One call per stage, data flowing one way (Sec. 3 -> Sec. 4 -> Sec. 5)::

    aero.serve_launches(mode)          ball at impact: impact point, launch velocity, spin
    ik.solve_serves(...)               impact model (racket velocity, face normal) + IK posture
    laws.plan(law, ...)                the swing of a trajectory law (default the paper's cubic,
                                       KKT closed form and cvxpy/OSQP, with its T sweep)
    dynamics.inverse_dynamics(_paper)  exact virtual power, and the paper's finite-difference recipe

:func:`run` returns a :class:`PipelineResult`; :func:`results_dict` turns it into the
``results.json`` object documented in ``paper/README.md``. Writing the artifacts from a result is
:mod:`servelib.artifacts` (floor 5), which reads results and never recomputes physics.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from servelib import aero, dynamics, hipdrive, ik, laws, trajectory
from servelib.errors import InputError, ServelibError
from servelib.kinematics import ChainModel, ChainState, forward_kinematics, head_jacobian, to_court
from servelib.params import load

SERVES = aero.SERVES
MODES = aero.MODES


@dataclass(frozen=True)
class PipelineConfig:
    """Sampling of the stages for the artifacts (``data/pipeline.toml``)."""

    samples: int
    snapshot_s: np.ndarray
    head_path_samples: int
    recipe_step: float
    replay_segment: float
    replay_step: float

    @classmethod
    def from_data(cls) -> "PipelineConfig":
        """Read ``data/pipeline.toml``: samples per swing, kinogram times ``s`` (6,), head-path
        samples, and the paper recipe's time step ``h`` (s, Sec. 5.1)."""
        d = load("pipeline")
        return cls(samples=d.integer("sampling.samples", "1", 3, 100_000),
                   snapshot_s=d.array("sampling.snapshot_s", "1", (6,), 0.0, 1.0),
                   head_path_samples=d.integer("sampling.head_path_samples", "1", 2, 100_000),
                   recipe_step=d.number("recipe.time_step", "s", 1e-6, 0.05),
                   replay_segment=d.number("replay.segment", "s", 1e-4, 1.0),
                   replay_step=d.number("replay.step", "s", 1e-6, 0.01))


@dataclass(frozen=True)
class ServeResult:
    """Every stage's output for one serve in one mode.

    ``t`` (N,) s from the start of the swing; ``s = t / T``; ``q, qd, qdd`` (N, 12) rad, rad/s,
    rad/s^2 (paper order); ``chain`` the FK of ``q`` (body frame of ``posture.model``); ``v_head``
    (N, 3) racket-head velocity, m/s; ``torques`` the exact path and ``torques_paper`` the paper's
    recipe (N m). ``law_result`` is the one swing of the serve, the
    :class:`~servelib.laws.LawResult` of the trajectory law of :mod:`servelib.laws` that gave ``q``
    (``law`` names it); for the paper's cubic its ``info`` holds the cubic's
    :class:`~servelib.trajectory.Trajectory` (KKT residual and multipliers, solver agreement), the
    rule's :class:`~servelib.trajectory.SwingTime` and the T sweep (:attr:`swing`,
    :attr:`swing_time`, :attr:`sweep` read them; ``None`` for another law).
    """

    serve: str
    mode: str
    launch: aero.ServeLaunch
    posture: ik.ServePosture
    t: np.ndarray
    s: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    chain: ChainState
    v_head: np.ndarray
    torques: dynamics.Torques
    torques_paper: dynamics.Torques
    body: dynamics.BodyParams
    law_result: laws.LawResult
    #: ``{law: LawComparison}`` of :mod:`servelib.laws.compare` (``run(compare=...)``), else None.
    laws: dict | None = None
    #: The multiple-shooting forward-dynamics replay of the swing (``servelib.replay.shooting_path``),
    #: or None when :func:`run` was called without ``replay=True``.
    replay: object = None
    #: The prescribed vertical hip drive of the swing (:mod:`servelib.hipdrive`) on a chain with
    #: legs, else None (the hip stands still at the IK's height).
    hip: object = None

    @property
    def law(self) -> str:
        """The name of the swing's law (:data:`servelib.laws.LAWS`)."""
        return self.law_result.law

    @property
    def T(self) -> float:
        """The swing's duration from theta^I to impact, s."""
        return float(self.law_result.T)

    @property
    def swing(self) -> trajectory.Trajectory | None:
        """The paper's cubic (its law's ``info["trajectory"]``), ``None`` for another law."""
        return self.law_result.info.get("trajectory")

    @property
    def swing_time(self) -> trajectory.SwingTime | None:
        """How the cubic's ``T`` was chosen (its law's ``info["swing_time"]``), ``None`` for another law."""
        return self.law_result.info.get("swing_time")

    @property
    def sweep(self) -> trajectory.TSweep | None:
        """The cubic's KKT residual over the T grid (its law's ``info["sweep"]``), ``None`` for another law."""
        return self.law_result.info.get("sweep")

    @property
    def model(self) -> ChainModel:
        """The chain with its hip at the height the IK chose."""
        return self.posture.model

    @property
    def recipe_error(self) -> float:
        """max |tau_paper - tau_exact| / max |tau_exact| (1)."""
        return float(np.max(np.abs(self.torques_paper.tau - self.torques.tau)) / np.max(np.abs(self.torques.tau)))


@dataclass(frozen=True)
class PipelineResult:
    """The serves of one mode, the paper comparison of Sec. 3, the ball launches of both modes
    (``{mode: {serve: ServeLaunch}}``, for side-by-side artifacts) and the stage timings (s)."""

    mode: str
    serves: dict
    comparison: aero.PaperComparison
    launches: dict
    model: ChainModel
    config: PipelineConfig
    timings: dict
    #: ``{mode: reason}`` for the other mode's launches when they could not be computed (then
    #: ``launches[mode]`` is None and the artifacts say "not available").
    unavailable: dict = dataclasses.field(default_factory=dict)
    law: str = laws.DEFAULT_LAW


def _stage(name: str, timings: dict, progress):
    class _Timer:
        def __enter__(self):
            self.t0 = time.perf_counter()
            if progress:
                progress(f"[servelib] {name} ...")
            return self

        def __exit__(self, *exc):
            timings[name] = time.perf_counter() - self.t0
            if progress and exc[0] is None:
                progress(f"[servelib] {name}: {timings[name]:.2f} s")
            return False

    return _Timer()


def run(mode: str = "paper", serves=SERVES, *, progress=None, law: str = laws.DEFAULT_LAW,
        compare=(), replay: bool = False, pool=None) -> PipelineResult:
    """Run the four stages for ``serves`` in ``mode`` (``"paper"`` or ``"physics"``).

    ``progress``: a callable taking one line (e.g. ``print``), called before and after each stage.
    ``law``: the trajectory law of :mod:`servelib.laws` whose swing (its own ``T``) is sampled and
    fed to the inverse dynamics; the default ``"paper"`` is the cubic of Sec. 4, unchanged.
    ``compare``: laws to set side by side (:mod:`servelib.laws.compare`, each its own ``T``, at the
    pipeline's samples) in ``ServeResult.laws``; default none.
    ``replay``: also run the forward-dynamics replay of each cubic swing by multiple shooting
    (``data/pipeline.toml`` ``[replay]``; about 1 s per serve) into ``ServeResult.replay`` (not for
    another ``law``'s swing).
    ``pool``: a :class:`servelib.parallel.Pool` that runs each serve's law comparisons and replay
    as separate jobs (default: one after another in this process; the results are the same).
    :func:`start` returns before those jobs end.
    """
    return start(mode, serves, progress=progress, law=law, compare=compare, replay=replay, pool=pool).result()


class PendingRun:
    """A run whose first four stages are done and whose law comparisons and replays are jobs of a
    :class:`servelib.parallel.Pool` (:func:`start`). ``early`` is the :class:`PipelineResult`
    without them (``laws`` and ``replay`` None); :meth:`result` waits for the jobs and returns the
    complete result (once; later calls return the same object)."""

    def __init__(self, early: PipelineResult, law_jobs: dict, replay_jobs: dict, compare: tuple, progress):
        self.early, self._laws, self._replays = early, law_jobs, replay_jobs
        self._compare, self._progress, self._done = compare, progress, None

    def result(self) -> PipelineResult:
        if self._done is not None:
            return self._done
        res, out = self.early, dict(self.early.serves)
        if self._laws:
            with _stage(f"trajectory laws {', '.join(self._compare)}", res.timings, self._progress):
                for s, jobs in self._laws.items():
                    out[s] = dataclasses.replace(out[s], laws={name: f.result() for name, f in jobs.items()})
        if self._replays:
            with _stage("forward-dynamics replay (multiple shooting)", res.timings, self._progress):
                for s, f in self._replays.items():
                    out[s] = dataclasses.replace(out[s], replay=f.result())
        self._done = dataclasses.replace(res, serves=out)
        return self._done


def start(mode: str = "paper", serves=SERVES, *, progress=None, law: str = laws.DEFAULT_LAW,
          compare=(), replay: bool = False, pool=None) -> PendingRun:
    """The stages of :func:`run` up to the inverse dynamics, then its law comparisons and replays
    submitted to ``pool`` (default :data:`servelib.parallel.INLINE`: run here, at once): a
    :class:`PendingRun`, so that a caller can draw what needs only the first stages meanwhile."""
    from servelib import parallel

    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    if law not in laws.LAWS:
        raise InputError(f"law must be one of {tuple(laws.LAWS)}, got {law!r}")
    serves = tuple(serves)
    if not serves or any(s not in SERVES for s in serves):
        raise InputError(f"serves must be a non-empty subset of {SERVES}, got {serves!r}")
    compare = tuple(compare)
    if any(c not in laws.LAWS for c in compare):
        raise InputError(f"compare must hold laws among {tuple(laws.LAWS)}, got {compare!r}")
    pool = parallel.INLINE if pool is None else pool
    cfg = PipelineConfig.from_data()
    timings: dict = {}
    model = ChainModel.from_data()
    with _stage("ball flight and aim (Sec. 3)", timings, progress):
        launches = aero.serve_launches(mode, serves)
        both, unavailable = {mode: launches}, {}
        for other in (m for m in MODES if m != mode):  # for side-by-side artifacts only: optional
            try:
                both[other] = aero.serve_launches(other, serves)
            except ServelibError as exc:
                both[other], unavailable[other] = None, str(exc).splitlines()[0]
                if progress:
                    progress(f"[servelib] {other}-mode launches not available ({unavailable[other]})")
        comparison = aero.compare_with_paper(fit_aero=False)
    with _stage("impact model and IK (Sec. 2, Table 1)", timings, progress):
        postures = ik.solve_serves(model, launches, ik.IKParams.from_data())
    tp = trajectory.TrajectoryParams.from_data()
    swings = {}
    with _stage("KKT trajectories (Sec. 4)", timings, progress):
        for s in serves:
            swings[s] = plan_serve_swing(postures[s], tp, law=law)
    out = {}
    with _stage("inverse dynamics (Sec. 5)", timings, progress):
        for s in serves:
            P = postures[s]
            out[s] = serve_result(launches[s], P, swings[s], dynamics.BodyParams.from_data(P.model), cfg)
    early = PipelineResult(mode=mode, serves=out, comparison=comparison, launches=both, model=model,
                           config=cfg, timings=timings, unavailable=unavailable, law=law)
    law_jobs = {}
    if compare:
        goals = lc_plausibility(tp)
        for s in serves:
            r = out[s]
            law_jobs[s] = {name: pool.submit(compare_law, r, name, tp, cfg.samples, goals) for name in compare}
    replay_jobs = {} if not replay else {s: pool.submit(replay_swing, r, cfg) for s, r in out.items()
                                         if r.swing is not None}
    return PendingRun(early, law_jobs, replay_jobs, compare, progress)


def lc_plausibility(tp: trajectory.TrajectoryParams):
    """The plausibility goals of the law comparison (:class:`servelib.laws.compare.Plausibility`)."""
    from servelib.laws import compare as lc

    return lc.Plausibility.from_data(tp)


def compare_law(r: ServeResult, name: str, tp: trajectory.TrajectoryParams, samples: int, goals):
    """One law's :class:`servelib.laws.compare.LawComparison` for the serve of ``r`` at ``samples``
    uniform times: the pipeline's own swing when ``name`` is ``r.law``, else the law planned between
    the same end states for ``r.body``."""
    from servelib.laws import compare as lc

    P = r.posture
    settings = laws.LawSettings.from_data(P.model, traj=tp)
    res = r.law_result if name == r.law else laws.plan(
        name, P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, traj=tp, body=r.body, settings=settings)
    return lc.law_comparison(P.model, r.body, res, samples, goals, settings.speed_cap)


def replay_swing(r: ServeResult, cfg: PipelineConfig):
    """The multiple-shooting forward-dynamics replay of the cubic swing of ``r``
    (:func:`servelib.replay.shooting_path`, ``data/pipeline.toml`` ``[replay]``)."""
    from servelib import replay as fwd

    return fwd.shooting_path(r.model, r.body, r.swing, cfg.replay_segment, cfg.replay_step)


def plan_serve_swing(posture: ik.ServePosture, tp: trajectory.TrajectoryParams, T: float | None = None,
                     law: str = laws.DEFAULT_LAW, body: dynamics.BodyParams | None = None, *,
                     cross_check: bool = True):
    """The trajectory stage of one serve (Sec. 4): the :class:`servelib.laws.LawResult` of ``law``
    (:func:`servelib.laws.plan`) from ``tp.q_initial`` to the posture's ``q^(F)`` with the impact
    model's racket-head velocity, for ``body`` (default: ``data/body.toml``'s subject on the
    posture's chain) and the chain's hip drive (:func:`servelib.hipdrive.drive_for`).

    ``T`` (s): the given duration, or ``None`` for the law's own choice (the paper's cubic: the rule
    of ``data/trajectory.toml``, :func:`servelib.trajectory.choose_T`). The cubic's ``info`` also
    holds its T sweep (the residual check over ``tp.sweep_T``) and, with a given ``T``, the rule's
    record with ``rule = "requested"``. ``cross_check``: solve the cubic's QP with OSQP too
    (:func:`servelib.trajectory.plan_swing`; ``servelib serve`` skips it unless asked).
    """
    P = posture
    options = {"cross_check": cross_check, "sweep": True} if law == laws.DEFAULT_LAW else {}
    return laws.plan(law, P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, T, traj=tp,
                     body=body if body is not None else dynamics.BodyParams.from_data(P.model),
                     hip=hipdrive.drive_for(P.model), **options)


def serve_result(launch: aero.ServeLaunch, posture: ik.ServePosture, law_result: laws.LawResult,
                 body: dynamics.BodyParams, cfg: PipelineConfig) -> ServeResult:
    """The inverse-dynamics stage of one serve (Sec. 5) on ``cfg.samples`` times over ``[0, T]``:
    the exact virtual-power torques and the paper's finite-difference recipe (step
    ``cfg.recipe_step``) for ``body`` on the posture's chain, along the swing ``law_result`` (a
    :class:`servelib.laws.LawResult`, :func:`plan_serve_swing`).

    On a chain with a hip drive (``law_result.hip``) the torques include the
    hip's prescribed acceleration, and the chain's points and the racket-head velocity are the
    world ones (the posture shifted by the hip's height and moving with its speed)."""
    P = posture
    path, T, drive = law_result.evaluate, law_result.T, law_result.hip
    t = np.linspace(0.0, T, cfg.samples)
    q, qd, qdd = path(t)
    a_root = None if drive is None else drive.a_root(t, T)
    chain = forward_kinematics(P.model, q)
    v_head = np.einsum("nij,nj->ni", head_jacobian(P.model, chain), qd)
    if drive is not None:
        v_head = v_head + drive.velocity(t, T)
        chain = hipdrive.shifted_state(chain, drive, t, T)
    tau = dynamics.inverse_dynamics(P.model, body, q, qd, qdd, a_root)
    tau_paper = dynamics.inverse_dynamics_paper(P.model, body, lambda tt: path(tt)[0], t, h=cfg.recipe_step,
                                                a_root=a_root)
    return ServeResult(serve=launch.serve, mode=launch.mode, launch=launch, posture=P, t=t, s=t / T, q=q,
                       qd=qd, qdd=qdd, chain=chain, v_head=v_head, torques=tau, torques_paper=tau_paper,
                       body=body, law_result=law_result, hip=drive)


def result_snapshots(r: ServeResult, s) -> trajectory.Snapshots:
    """Postures, world forward kinematics and racket-head velocities of the swing ``r`` was computed
    along (``r.law_result``) at normalised times ``s`` (1): the
    kinogram's and the head path's samples. With a hip drive the points move with the hip and the
    velocities include its speed, as ``r.chain`` and ``r.v_head`` do."""
    s = np.atleast_1d(np.asarray(s, dtype=float))
    T = r.T
    t = s * T
    q, qd, _ = r.law_result.evaluate(t)
    st = forward_kinematics(r.model, q)
    v = np.einsum("kij,kj->ki", head_jacobian(r.model, st), qd)
    if r.hip is not None:
        st, v = hipdrive.shifted_state(st, r.hip, t, T), v + r.hip.velocity(t, T)
    return trajectory.Snapshots(s, q, st, v)


def _list(a):
    return None if a is None else np.asarray(a, dtype=float).tolist()


def head_path_measures(chain: ChainState, model: ChainModel) -> dict:
    """Where the racket head travels relative to the body, per sample (Sec. 4.3, Figs. 2-4).

    Parameters
    ----------
    chain : ChainState
        Forward kinematics of the swing's samples, ``(N, ...)``, body frame of ``model``.
    model : ChainModel
        The chain the samples belong to (for the court-frame ``x``).

    Returns
    -------
    dict of (N,) lists, m
        ``torso_axis_distance``: distance of the racket-head centre (Eq. 10) from the torso axis,
        the line through the hip and the sternal notch (the spine of Sec. 2.3.1, the axis of the
        distributed twist theta_3); ``height_above_shoulder``: head height minus the glenohumeral
        joint's height (negative below the shoulder); ``lateral``: the head's court-frame ``x``
        (toward the server's dominant side, Sec. 2.1).
    """
    p = chain.points()
    hip, head = p["hip"], p["head"]
    axis = p["sternum"] - hip
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    d = head - hip
    off_axis = d - np.sum(d * axis, axis=-1, keepdims=True) * axis
    return {"torso_axis_distance": _list(np.linalg.norm(off_axis, axis=-1)),
            "height_above_shoulder": _list(head[:, 2] - p["shoulder"][:, 2]),
            "lateral": _list(to_court(model, head)[:, 0])}


def cubic_entry(law_result: laws.LawResult) -> dict:
    """The paper cubic's diagnostics of ``results.json`` (``T_rule``, ``kkt_residual``,
    ``kkt_multipliers``, ``kkt_residual_sweep``, ``solver_agreement``) read from its
    :class:`~servelib.laws.LawResult` ``info`` (:func:`servelib.laws.paper.plan`); ``{}`` for a law
    whose ``info`` has no cubic."""
    info = law_result.info
    sw, sweep, choice = info.get("trajectory"), info.get("sweep"), info.get("swing_time")
    if sw is None or sweep is None or choice is None:
        return {}
    return {"T_rule": choice.rule, "kkt_residual": float(sw.kkt.residual), "kkt_multipliers": _list(sw.kkt.multipliers),
            "kkt_residual_sweep": {"T": _list(sweep.T), "residual": _list(sweep.residual),
                                   "objective": _list(sweep.objective)},
            "solver_agreement": None if sw.agreement is None else float(sw.agreement)}


def serve_entry(r: ServeResult, launch_velocity: dict) -> dict:
    """One serve's entry of ``results.json`` (schema: ``paper/README.md``), JSON-ready.

    ``launch_velocity``: the ``{"paper", "physics", "physics_mode"}`` launch vectors (lists or
    None) beside the serve's own (``results_dict`` fills them from the paper comparison).
    """
    L, P = r.launch, r.posture
    net = L.flight.net
    return {
        "spin": _list(L.spin), "speed": float(L.speed), "aim_point": _list(L.aim),
        "impact_point": _list(L.impact_point),
        "launch_velocity": launch_velocity,
        "launch_model": L.model, "launch_provenance": L.provenance,
        # landing_point: centre at z = 0 (the paper's convention); bounce_point: first contact,
        # centre at z = R, where legality is judged; net_clearance: ball bottom over the cord (m)
        "landing_point": _list(L.flight.landing_point), "bounce_point": _list(L.flight.bounce_point),
        "legal": bool(L.judgement.legal), "judgement": L.judgement.message,
        "net_clearance": None if net is None else float(net.clearance),
        "racket_velocity": _list(P.racket.v_racket_W), "face_normal": _list(P.racket.n_face_W),
        "angle_normal_racket_deg": float(P.racket.angle_normal_racket_deg),
        "angle_normal_ball_deg": float(P.racket.angle_normal_ball_deg),
        "spin_unproducible": _list(P.racket.spin_unproducible_W),
        "q_final_deg": _list(np.rad2deg(P.ik.q)), "normal_dot": float(P.ik.dot),
        "head_position_error": float(P.ik.position_error), "hip_height": float(P.ik.hip_height),
        "ik_active_bounds": [b.as_dict() for b in P.ik.active_bounds],
        "T": r.T, **cubic_entry(r.law_result),
        "recipe_error": r.recipe_error,
        "tau_peak": {f"theta{j + 1}": float(np.max(np.abs(r.torques.tau[:, j]))) for j in range(r.torques.tau.shape[1])},
        "head_path": head_path_measures(r.chain, r.model),
        "t": _list(r.t), "q": _list(r.q), "tau": _list(r.torques.tau),
        "tau_in": _list(r.torques.tau_in), "tau_g": _list(r.torques.tau_g),
    } | ({} if r.hip is None else {"hip_drive": r.hip.as_dict(float(r.t[-1]))})


def results_dict(res: PipelineResult, provenance: dict | None = None) -> dict:
    """The ``results.json`` object (schema: ``paper/README.md``), JSON-ready (lists, floats)."""
    serves = {}
    for s, r in res.serves.items():
        row = res.comparison.rows[s]
        serves[s] = serve_entry(r, {
            "paper": _list(row.vacuum_solution.launch_velocity),
            "physics": None if row.aero_solution is None else _list(row.aero_solution.launch_velocity),
            "physics_mode": (None if res.launches.get("physics") is None
                             else _list(res.launches["physics"][s].launch_velocity))})
        if r.laws:
            serves[s]["laws"] = {name: c.as_dict() for name, c in r.laws.items()}
    out = {"mode": res.mode, "law": res.law, "serves": serves}
    compared = [name for name in laws.LAWS if any(r.laws and name in r.laws for r in res.serves.values())]
    if compared:
        out["laws_compared"] = compared
        first = next(r.laws[compared[0]] for r in res.serves.values() if r.laws)
        out["plausibility"] = first.goal_values()
    if res.unavailable:
        out["not_available"] = {f"{m}_mode_launches": why for m, why in res.unavailable.items()}
    if provenance is not None:
        out["provenance"] = provenance
    return out
