"""servelib.batch, the Sobol' study's pipeline of N samples: its swings against the conditions they
must meet, its restitution and arm-mass shortcuts against the library's direct evaluations, and its
IK start (the batched Newton) on targets of known optimum."""

import dataclasses

import numpy as np
import pytest

from servelib import batch, ik, sensitivity
from servelib.kinematics import forward_kinematics, head_jacobian, to_body

#: 4 (mode, law) cases x 17 samples x 3 serves = 204 serves.
CASES = [(m, law) for m in batch.MODES for law in batch.BATCH_LAWS]
PER_CASE = 17


def _samples(mode, n, seed):
    d = sensitivity.load_distributions(mode)
    U = np.random.default_rng(seed).random((n, len(d)))
    return sensitivity.to_inputs(U, d, mode)


def _ik_residuals(ctx, q, h, r_t, n_t):
    s = forward_kinematics(ctx.model, q)
    r = s.r_head_W + np.array([0.0, 0.0, h - ctx.model.r_hip_B[2]])
    return float(np.linalg.norm(r - r_t)), float(1.0 - s.n_rkt_W @ n_t)


def _impact_point(ctx, mode, X, i):
    if mode == "paper":
        return ctx.fit_point
    return np.array([ctx.aero.physics_impact_point[0], ctx.aero.physics_impact_point[1], X["contact_height"][i]])


@pytest.mark.parametrize("mode,law", CASES)
def test_batched_swings_meet_their_conditions(mode, law):
    """Every sample's swing, by conditions written out here: it starts at the sample's theta^I and
    ends on its impact posture (Eq. pos_constraint), the racket head then moves at the racket
    velocity (J(q^F) dq/dt(T) = v, Eq. 25), the posture puts the head on the impact point with the
    face normal within the IK tolerances; physics mode: each ball reaches its serve's target within
    the aim tolerance; the minimum-jerk swing starts from rest."""
    ctx = batch.context(mode, law)
    X = _samples(mode, PER_CASE, seed=hash((mode, law)) % 2**32)
    B = batch.run_batch(ctx, X)
    qI = np.broadcast_to(ctx.tp.q_initial, (PER_CASE, 12)).copy()
    qI[:, 2] += np.deg2rad(X["theta_I_3"])
    qI[:, 5] += np.deg2rad(X["theta_I_6"])
    p = ctx.ikp
    for s, o in B.items():
        assert np.allclose(o.q[:, 0], qI, rtol=0, atol=1e-12)
        assert np.allclose(o.q[:, -1], o.q_final, rtol=0, atol=1e-12)
        assert np.allclose(o.t[:, -1], X["T"], rtol=1e-15)
        st = forward_kinematics(ctx.model, o.q_final)
        v_T = np.einsum("nij,nj->ni", head_jacobian(ctx.model, st), o.qd[:, -1])
        assert np.max(np.abs(v_T - o.v_racket)) <= 1e-9 * np.max(np.abs(o.v_racket))
        for i in range(PER_CASE):
            pe, ne = _ik_residuals(ctx, o.q_final[i], o.hip_height[i],
                                   to_body(ctx.model, _impact_point(ctx, mode, X, i)), o.n_face[i])
            assert pe <= p.tol_position and ne <= p.tol_normal
        if law == "min_jerk":
            assert np.max(np.abs(o.qd[:, 0])) < 1e-12 and np.max(np.abs(o.qdd[:, 0])) < 1e-9
        if mode == "physics":
            hit = o.bounce_point if ctx.aero.physics_aim_at == "bounce" else o.landing_point
            target = np.asarray(ctx.specs[s].target, float)[:2]
            assert np.max(np.linalg.norm(hit[:, :2] - target, axis=1)) <= ctx.aero.aim_tolerance


def test_racket_velocity_at_each_sample_restitution():
    """The study's e_A correction against servelib.impact.racket_from_ball at each sample's e_A,
    for one sample and for several."""
    from servelib.impact import racket_from_ball

    ctx = batch.context("paper", "paper")
    rng = np.random.default_rng(4)
    v = np.asarray(ctx.specs["flat"].published_launch_velocity, float) + rng.normal(0.0, 1.0, (4, 3))
    w = np.asarray(ctx.specs["flat"].spin, float) * (1.0 + 0.1 * rng.random((4, 1)))
    e = ctx.impact.apparent_cor * np.array([0.8, 0.95, 1.05, 1.2])
    for k in (1, 4):
        _, V = batch.racket_velocities(ctx, v[:k], w[:k], e[:k])
        for i in range(k):
            ref = racket_from_ball(v[i], w[i], dataclasses.replace(ctx.impact, apparent_cor=float(e[i])))
            assert np.max(np.abs(V[i] - ref.v_racket_W)) <= 1e-12 * np.linalg.norm(ref.v_racket_W)


def test_arm_mass_scale_torques_equal_the_scaled_body():
    """The study's two-evaluation torques against servelib.dynamics.inverse_dynamics of the body
    with the arm's masses and inertias scaled (batch.scaled_body), sample by sample."""
    from servelib import dynamics

    ctx = batch.context("paper", "paper")
    rng = np.random.default_rng(8)
    q = ctx.nominal_q["flat"] + rng.normal(0.0, 0.2, (3, 5, 12))
    qd, qdd = rng.normal(0.0, 5.0, (3, 5, 12)), rng.normal(0.0, 50.0, (3, 5, 12))
    k = np.array([0.8, 1.0, 1.3])
    tin, tg = batch.arm_scaled_torques(ctx, q, qd, qdd, k)
    for i in range(3):
        ref = dynamics.inverse_dynamics(ctx.model, batch.scaled_body(ctx.body, float(k[i])), q[i], qd[i], qdd[i])
        scale = np.max(np.abs(ref.tau))
        assert np.max(np.abs(tin[i] - ref.tau_in)) <= 1e-11 * scale
        assert np.max(np.abs(tg[i] - ref.tau_g)) <= 1e-11 * scale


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
