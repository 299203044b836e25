"""Forward-dynamics replay: the composite-rigid-body mass matrix against Pinocchio and against
inverse dynamics, forward accelerations against the swing and MuJoCo, RK4 convergence order and
the energy balance of the replay."""

import numpy as np
import pinocchio as pin
import pytest

from servelib import dynamics as dy
from servelib import engines, pipeline, replay, trajectory, urdf
from servelib.errors import InputError

#: Replayed window (s): long enough for the swing's joints to turn by tenths of a radian, short
#: enough that the open loop's unstable modes (growth rates of a few hundred 1/s late in the
#: swing) leave the integration error at the level of the step.
WINDOW = 0.1


@pytest.fixture(scope="module", params=pipeline.MODES)
def run(request, pipeline_run):
    return pipeline_run(request.param)


def test_crba_equals_pinocchio_crba(run):
    """M(q) by the composite-rigid-body algorithm on servelib's frames = Pinocchio's crba on the
    URDF of the same chain (hip of the serve), 1e-12 of max |M|. Measured: below 2e-15."""
    for s, r in run.serves.items():
        pm = pin.buildModelFromXML(urdf.chain_to_urdf(r.model, r.body))
        pd = pm.createData()
        idx = np.array([pm.idx_qs[pm.getJointId(urdf.joint_name(n))] for n in range(1, 13)])
        q = r.q[::15]
        M = dy.mass_matrix(r.model, r.body, q)
        for i in range(len(q)):
            x = np.empty(pm.nq)
            x[idx] = q[i]
            Mp = pin.crba(pm, pd, x)
            Mp = np.triu(Mp) + np.triu(Mp, 1).T  # crba fills the upper triangle
            assert np.abs(Mp[np.ix_(idx, idx)] - M[i]).max() <= 1e-12 * np.abs(M[i]).max(), (run.mode, s, i)


def test_crba_columns_equal_inverse_dynamics_at_unit_accelerations(run):
    """Column j of M = tau(q, qd, e_j) - tau(q, qd, 0) (servelib's virtual-power inverse dynamics),
    1e-12 of max |M|. Measured: up to 1.2e-13 (the subtraction of h, ~1e3 N m, costs digits)."""
    r = run.serves["kick"]
    q, qd = r.q[::25], r.qd[::25]
    M = dy.mass_matrix(r.model, r.body, q)
    h = replay.bias(r.model, r.body, q, qd)
    for i in range(len(q)):
        tau = dy.inverse_dynamics(r.model, r.body, np.repeat(q[i:i + 1], 12, 0), np.repeat(qd[i:i + 1], 12, 0),
                                  np.eye(12)).tau
        assert np.abs((tau - h[i]).T - M[i]).max() <= 1e-12 * np.abs(M[i]).max()
        assert np.allclose(M[i], M[i].T, rtol=0, atol=0)
        assert np.linalg.eigvalsh(M[i])[0] > 0


def test_forward_acceleration_returns_the_swing_and_equals_mujoco(run):
    """qdd = M^-1 (tau - h) at each swing sample with servelib's tau gives the swing's qdd back,
    and equals MuJoCo's mj_forward qacc with qfrc_applied = tau; both 1e-9 of max |qdd|.
    Measured: about 4e-12 (M's condition number is up to 6e4 near the straight elbow)."""
    for s, r in run.serves.items():
        qdd = replay.forward_acceleration(r.model, r.body, r.q, r.qd, r.torques.tau)
        peak = np.abs(r.qdd).max()
        assert np.abs(qdd - r.qdd).max() <= 1e-9 * peak, (run.mode, s)
        qdd_mj = engines.mujoco_forward_acceleration(engines.mujoco_chain(r.model, r.body), r.q, r.qd, r.torques.tau)
        assert np.abs(qdd_mj - qdd).max() <= 1e-9 * peak, (run.mode, s)


@pytest.fixture(scope="module")
def replays(run):
    """The kick and the flat serve replayed over WINDOW at 2 ms and 1 ms RK4 steps."""
    return {s: (run.serves[s], replay.replay(run.serves[s].model, run.serves[s].body, run.serves[s].swing, 2e-3, WINDOW),
                replay.replay(run.serves[s].model, run.serves[s].body, run.serves[s].swing, 1e-3, WINDOW))
            for s in ("flat", "kick")}


def test_replay_recovers_the_swing_at_fourth_order(run, replays):
    """RK4 on M qdd = tau(t) - h from (q(0), qd(0)) returns the swing at the window's end: at 1 ms
    steps to <= 1e-6 rad and <= 1e-4 m/s of racket-head velocity, and halving the step divides
    the error by 2^4 = 16 (accepted 12..20). Measured: 9e-10 .. 4e-8 rad, ratios 15.7 .. 17.1."""
    for s, (r, coarse, fine) in replays.items():
        assert fine.dt == pytest.approx(WINDOW / 100, rel=1e-12)
        assert fine.q_error <= 1e-6 and fine.v_head_error <= 1e-4, (run.mode, s, fine.q_error, fine.v_head_error)
        ratio = coarse.q_error / fine.q_error
        assert 12.0 <= ratio <= 20.0, (run.mode, s, ratio)
        ratio_v = coarse.qd_error / fine.qd_error
        assert 12.0 <= ratio_v <= 20.0, (run.mode, s, ratio_v)


def test_replay_energy_balance(run, replays):
    """Change of kinetic + potential energy along the replay = the work int tau . qd dt integrated
    with it, to 1e-8 of int |tau . qd| dt at 1 ms steps (measured 4e-12 .. 3e-10), and the
    imbalance falls ~16x per halving of the step."""
    for s, (r, coarse, fine) in replays.items():
        assert fine.energy_error <= 1e-8 * fine.work_scale, (run.mode, s, fine.energy_error, fine.work_scale)
        assert coarse.energy_error / fine.energy_error >= 10.0
        # the work is not small: the swing's joints really are driven over the window
        assert fine.work_scale > 10.0


def test_replay_rejects_bad_steps(run):
    r = run.serves["flat"]
    with pytest.raises(InputError, match="step"):
        replay.replay(r.model, r.body, r.swing, 0.0)
    with pytest.raises(InputError, match="step"):
        replay.replay(r.model, r.body, r.swing, r.swing.T)
    with pytest.raises(InputError, match="horizon"):
        replay.replay(r.model, r.body, r.swing, 1e-3, 2 * r.swing.T)
    with pytest.raises(InputError, match="Trajectory"):
        replay.replay(r.model, r.body, None)
    assert isinstance(r.swing, trajectory.Trajectory)


def test_multiple_shooting_recovers_every_segment_of_the_swing(run):
    """The whole swing in 10 ms segments, each replayed from the swing's state at its start at
    1 ms RK4 steps: every segment ends within 1e-5 rad and 1e-4 m/s (racket head) of the swing.
    Measured: up to 6e-7 rad / 2e-6 m/s, 3.4e-6 rad in the last 10 ms of the physics-mode kick."""
    r = run.serves["kick"]
    segs = replay.multiple_shooting(r.model, r.body, r.swing, 0.01, 1e-3)
    assert segs[0].t[0] == 0.0 and segs[-1].t[-1] == pytest.approx(r.swing.T, rel=1e-14)
    assert all(a.t[-1] == pytest.approx(b.t[0], abs=1e-15) for a, b in zip(segs, segs[1:]))
    assert max(x.q_error for x in segs) <= 1e-5, run.mode
    assert max(x.v_head_error for x in segs) <= 1e-4, run.mode


def test_growth_predicts_the_replays_sensitivity(pipeline_run):
    """The state-transition matrix of the linearisation (growth) predicts how a small deviation of
    the initial state grows in the replay itself: the most amplified unit deviation v, scaled by
    1e-7, comes out of WINDOW amplified by sigma, in the direction Phi v (both within 1 %).
    Measured: sigma = 240 for the paper-mode flat serve, agreement 2e-4."""
    r = pipeline_run("paper", ("flat",)).serves["flat"]
    sigma, v, Phi = replay.growth(r.model, r.body, r.swing, 0.0, WINDOW, intervals=100)
    assert sigma > 10.0  # the open loop does amplify: that is what limits whole-swing replays
    d = 1e-7
    base = replay.replay(r.model, r.body, r.swing, 1e-3, WINDOW)
    q0, qd0 = base.q[0] + d * v[:12], base.qd[0] + d * v[12:]
    pert = replay.replay(r.model, r.body, r.swing, 1e-3, WINDOW, initial=(q0, qd0))
    dy_ = np.concatenate([pert.q[-1] - base.q[-1], pert.qd[-1] - base.qd[-1]]) / d
    assert np.linalg.norm(dy_) == pytest.approx(sigma, rel=0.01)
    assert np.linalg.norm(dy_ - Phi @ v) <= 0.01 * sigma


def test_mujoco_accelerations_at_the_replays_states(run, replays):
    """At the replay's own states (off the swing by the integration error) MuJoCo's mj_forward
    with qfrc_applied = tau(t) gives the accelerations servelib's forward dynamics gives, 1e-9 of
    max |qdd|. (MuJoCo's own RK4, mj_step, holds qfrc_applied fixed over a step's stages, so it
    would integrate a different, piecewise-constant torque.)"""
    for s, (r, _, fine) in replays.items():
        q, qd, qdd = trajectory.evaluate(r.swing, fine.t)
        tau = dy.inverse_dynamics(r.model, r.body, q, qd, qdd).tau
        ours = replay.forward_acceleration(r.model, r.body, fine.q, fine.qd, tau)
        mj = engines.mujoco_forward_acceleration(engines.mujoco_chain(r.model, r.body), fine.q, fine.qd, tau)
        assert np.abs(mj - ours).max() <= 1e-9 * np.abs(qdd).max(), (run.mode, s)


def test_shooting_path_restarts_on_the_swing_and_stays_on_it():
    """The joined multiple-shooting path (the recordings' ghost), paper-mode flat serve with the
    data's restart interval: at every restart time the state is the swing's own (a restart, so
    exactly), times strictly increasing from 0 to T without duplicates, and between restarts the
    replayed angles stay within 1e-6 rad of the swing's (measured 6e-7 rad)."""
    res = pipeline.run("paper", ("flat",), replay=True)
    r = res.serves["flat"]
    g = r.replay
    assert isinstance(g, replay.ShootingPath)
    assert g.t[0] == 0.0 and g.t[-1] == pytest.approx(r.swing.T, rel=1e-14) and np.all(np.diff(g.t) > 0)
    cfg = pipeline.PipelineConfig.from_data()
    np.testing.assert_allclose(np.diff(g.restarts), cfg.replay_segment, rtol=1e-9)
    at = np.searchsorted(g.t, g.restarts)
    np.testing.assert_array_equal(g.t[at], g.restarts)
    q_sw = trajectory.evaluate(r.swing, g.t)[0]
    np.testing.assert_allclose(g.q[at], q_sw[at], rtol=0, atol=1e-12)
    err = np.abs(g.q - q_sw).max()
    assert 0 < err <= 1e-6 and g.q_error <= 1e-6
