"""servelib.batch against the per-serve functions of the library on random samples of the study's
input space (both modes, both closed-form laws), and its IK against the multistart SLSQP."""

import dataclasses

import numpy as np
import pytest

from servelib import batch, ik, sensitivity
from servelib.kinematics import forward_kinematics, to_body

#: 4 (mode, law) cases x 17 samples x 3 serves = 204 serves.
CASES = [(m, law) for m in batch.MODES for law in batch.BATCH_LAWS]
PER_CASE = 17
#: Same local optimum: impact postures within this of each other (rad); SLSQP (ftol 1e-12) is
#: accurate to ~1e-7 rad in q, the batched Newton iteration to rounding.
SAME_OPTIMUM = 1e-5
#: Tolerance of "equal": |a - b| <= TOL * max(1, max|b|) per output.
TOL = 1e-9
#: Physics mode: the per-serve aim is Newton-polished onto the root of the landing residual, the
#: batched one stops within data/aero.toml aim.tolerance (1e-7 m) of the target; at a ~20 m landing
#: distance that is 5e-9 of the scale, so outputs downstream of the aim agree to 1e-8 (2x margin).
TOL_AIM = 1e-8
BALL_FIELDS = ("launch_velocity", "spin", "landing_point", "bounce_point", "legal", "v_racket", "n_face",
               "angle_normal_racket_deg", "angle_normal_ball_deg")
LATER_FIELDS = ("T", "t", "q", "qd", "qdd", "tau", "tau_in", "tau_g", "normal_dot", "q_final", "hip_height")


def _samples(mode, n, seed):
    d = sensitivity.load_distributions(mode)
    U = np.random.default_rng(seed).random((n, len(d)))
    return sensitivity.to_inputs(U, d, mode)


def _close(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return np.inf
    scale = max(1.0, float(np.nanmax(np.abs(b))) if b.size else 1.0)
    return float(np.nanmax(np.abs(a - b)) / scale) if a.size else 0.0


def _ik_cost_and_residual(ctx, W, q, h, r_t, n_t):
    p = ctx.ikp
    free = p.free
    cost = float(np.sum(W[free] * (q - p.q_ref)[free] ** 2))
    s = forward_kinematics(ctx.model, q)
    r = s.r_head_W + np.array([0.0, 0.0, h - ctx.model.r_hip_B[2]])
    return cost, float(np.linalg.norm(r - r_t)), float(1.0 - s.n_rkt_W @ n_t)


@pytest.mark.parametrize("mode,law", CASES)
def test_batched_equals_per_serve(mode, law):
    ctx = batch.context(mode, law)
    X = _samples(mode, PER_CASE, seed=hash((mode, law)) % 2**32)
    B = batch.run_batch(ctx, X)
    same = other = 0
    tol = TOL_AIM if mode == "physics" else TOL
    for i in range(PER_CASE):
        x = {k: X[k][i] for k in batch.INPUTS}
        ref = batch.run_one(ctx, x)                       # every stage per serve, IK by SLSQP
        post = {s: (B[s].q_final[i], B[s].hip_height[i]) for s in batch.SERVES}
        ref_later = batch.run_one(ctx, x, postures=post)  # later stages per serve on the batched posture
        for s in batch.SERVES:
            b, o, o2 = B[s], ref[s], ref_later[s]
            for f in BALL_FIELDS:  # ball and impact stages: identical inputs, so equal to 1e-9 (the aim's tolerance)
                assert _close(getattr(b, f)[i], getattr(o, f)[0]) <= tol, (mode, law, i, s, f)
            for f in LATER_FIELDS:  # law and dynamics on one posture: equal to 1e-9 (the aim's tolerance)
                assert _close(getattr(b, f)[i], getattr(o2, f)[0]) <= tol, (mode, law, i, s, f)
            dq = float(np.max(np.abs(b.q_final[i] - o.q_final[0])))
            if dq <= SAME_OPTIMUM:
                same += 1
                # the same optimum: the batched posture is feasible to the tolerances and no costlier
                W = batch._weights(ctx, [x["ik_torso_weight_log10"]])[0]
                r_t = to_body(ctx.model, _impact_point(ctx, mode, x))
                cb, pb, nb = _ik_cost_and_residual(ctx, W, b.q_final[i], b.hip_height[i], r_t, o.n_face[0])
                cs, _, _ = _ik_cost_and_residual(ctx, W, o.q_final[0], o.hip_height[0], r_t, o.n_face[0])
                assert pb <= ctx.ikp.tol_position and nb <= ctx.ikp.tol_normal
                assert cb <= cs + 1e-9 * max(1.0, cs)
            else:
                other += 1
    # most samples share the optimum of the SLSQP multistart (the rest: another local optimum)
    assert same >= 0.8 * (same + other), (same, other)


def _impact_point(ctx, mode, x):
    if mode == "paper":
        return ctx.fit_point
    return np.array([ctx.aero.physics_impact_point[0], ctx.aero.physics_impact_point[1], x["contact_height"]])


def test_batched_ik_recovers_reference_posture():
    """A target made by FK of a posture strictly inside the ranges, with the reference cost weights
    and that posture as q_ref: the unique optimum is the posture itself (cost 0)."""
    ctx = batch.context("paper", "paper")
    p = ctx.ikp
    rng = np.random.default_rng(3)
    q = np.clip(ctx.nominal_q["flat"] + rng.normal(0, 0.05, (20, 12)), p.lower + 0.1, p.upper - 0.1)
    q[:, 10:] = p.q_ref[10:]  # the fixed grip angles
    s = forward_kinematics(ctx.model, q)
    h0 = float(ctx.model.r_hip_B[2])
    res = []
    for i in range(20):
        pi = dataclasses.replace(p, q_ref=q[i])
        b = ik.solve_impact_postures(ctx.model, s.r_head_W[i:i + 1], s.n_rkt_W[i:i + 1], pi,
                                     ctx.nominal_q["flat"], h0, fallback=False)
        res.append((b.converged[0], float(np.max(np.abs(b.q[0] - q[i]))), abs(b.hip_height[0] - h0)))
    assert all(c for c, _, _ in res)
    assert max(d for _, d, _ in res) < 1e-9 and max(h for _, _, h in res) < 1e-9


def test_bad_samples_raise():
    ctx = batch.context("paper", "paper")
    X = _samples("paper", 2, 0)
    del X["T"]
    with pytest.raises(ValueError, match="missing"):
        batch.run_batch(ctx, X)
    with pytest.raises(ValueError, match="law"):
        batch.context("paper", "effort")


def test_head_paths_do_not_depend_on_the_hip_height():
    """The study's head-path measures (one FK at the standing hip) equal those of the pipeline's
    FK on the chain with the solved hip height (servelib.pipeline.head_path_measures)."""
    from servelib.pipeline import head_path_measures

    ctx = batch.context("physics", "paper")
    X = _samples("physics", 4, 5)
    out = batch.run_batch(ctx, X)
    P = batch.head_paths(ctx, out)
    for i in range(4):
        for s, o in out.items():
            m = ik.model_at_hip(ctx.model, float(o.hip_height[i]))
            ref = head_path_measures(forward_kinematics(m, o.q[i]), m)
            for k, v in ref.items():
                assert np.max(np.abs(np.asarray(v) - P[s][k][i])) < 1e-12, (s, k)


def test_ik_fallback_is_the_per_serve_solver(monkeypatch):
    """Samples the Newton iteration does not finish go to ik.solve_impact_posture: with no Newton
    iteration allowed, every posture is the per-serve solver's, flagged as a fallback."""
    ctx = batch.context("physics", "paper")
    X = _samples("physics", 3, 9)
    monkeypatch.setattr(ik, "NEWTON_MAX_ITERATIONS", 0)
    B = batch.run_batch(ctx, X)
    for i in range(3):
        ref = batch.run_one(ctx, {k: X[k][i] for k in batch.INPUTS})
        for s in batch.SERVES:
            assert B[s].ik_fallback[i]
            # the same solver on launches equal to the aim's tolerance (TOL_AIM): the same posture
            assert _close(B[s].q_final[i], ref[s].q_final[0]) <= TOL_AIM
