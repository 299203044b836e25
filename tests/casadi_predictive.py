"""The predictive law (servelib.laws.predictive) on arm14, a 1.85 m man's flat serve, on a coarse mesh:
its solution checked by servelib.dynamics (and the generators' closed form), by forward kinematics
and against its own constraints; the Hill factor against its closed form."""

from __future__ import annotations

import numpy as np
import pytest

from servelib import actuators, body, dynamics, hipdrive, laws, serve, trajectory
from servelib.errors import InputError
from servelib.kinematics import forward_kinematics, head_jacobian
from servelib.laws.predictive import PredictiveSettings

COARSE = dict(swing_nodes=8, follow_nodes=2)


@pytest.fixture(scope="module")
def design():
    req = serve.ServeRequest.from_dict({"ball": {"speed": 40.0}, "player": {"height": 1.85, "sex": "male"},
                                        "model": {"chain": "arm14", "law": "predictive"}})
    model, side = serve.chain_for(req)
    launch = serve.solve_ball(req, model, side)
    P = serve.solve_posture(req, model, launch, serve.ik_params_for(req.player, model))
    pb = body.player_body(req.player, P.model)
    tp = trajectory.TrajectoryParams.for_model(P.model, sex="male")
    return P, pb, tp, hipdrive.drive_for(P.model)


@pytest.fixture(scope="module")
def solved(design):
    P, pb, tp, hip = design
    ps = PredictiveSettings.from_data(**COARSE)
    r = laws.plan("predictive", P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, traj=tp, body=pb, hip=hip,
                  predictive=ps)
    return r, ps


def test_velocity_factor_closed_form():
    k, e = 0.25, 1.5
    f = actuators.velocity_factor
    assert f(np.array(0.0), k, e) == pytest.approx(1.0)
    assert f(np.array(1.0), k, e) == pytest.approx(0.0, abs=1e-15)
    assert f(np.array(2.0), k, e) == 0.0                          # beyond w_max: no concentric torque
    assert f(np.array(0.5), k, e) == pytest.approx(0.5 / (1 + 2.0))
    assert f(np.array(-1e6), k, e) == pytest.approx(e, rel=1e-6)  # the eccentric plateau
    h = 1e-6                                                       # the two branches meet with one slope
    left = (f(np.array(0.0), k, e) - f(np.array(-h), k, e)) / h
    right = (f(np.array(h), k, e) - f(np.array(0.0), k, e)) / h
    assert left == pytest.approx(-(1 + 1 / k), rel=1e-4) and right == pytest.approx(-(1 + 1 / k), rel=1e-4)


def test_solver_status_defects_and_residuals(solved):
    r, ps = solved
    assert r.status == "Solve_Succeeded"
    assert r.info["max_defect"] <= ps.defect_atol
    assert r.info["dynamics_residual"] <= ps.defect_atol
    assert np.abs(r.residual_q0).max() <= 1e-9 and np.abs(r.residual_qT).max() <= 1e-8
    assert np.abs(r.residual_v).max() <= 1e-6


def test_generator_torques_equal_servelib_inverse_dynamics_at_the_nodes(solved, design):
    P, pb, _, hip = design
    r, _ = solved
    i = r.info
    N1 = i["nodes"][0]
    t = i["t"]
    a_root = np.zeros((t.size, 3))
    a_root[:N1 + 1] = hip.a_root(t[:N1 + 1], r.T)      # the hip drive up to impact, still after
    tau = dynamics.inverse_dynamics(P.model, pb, i["q"], i["qd"], i["qdd"], a_root).tau
    act = i["actuators"]
    for a_, j in enumerate(i["free"]):
        gen = actuators.generator_torque(act, int(j), i["a_pos"][:, a_], i["a_neg"][:, a_], i["qd"][:, j])
        scale = max(act.positive[j], act.negative[j])
        assert np.abs(tau[:, j] - gen).max() <= 1e-5 * scale, j + 1


def test_start_at_rest_and_impact_by_forward_kinematics(solved, design):
    P, _, tp, _ = design
    r, _ = solved
    q, qd, _ = r.evaluate(np.array([0.0, r.T]))
    assert np.abs(qd[0]).max() <= 1e-9
    st = forward_kinematics(P.model, q[1])
    v = head_jacobian(P.model, st) @ qd[1]
    assert np.abs(v - P.racket.v_racket_W).max() <= 1e-6
    assert np.abs(st.r_head_W - forward_kinematics(P.model, P.ik.q).r_head_W).max() <= 1e-8


def test_bounds_at_every_node(solved, design):
    P, _, tp, _ = design
    r, ps = solved
    i = r.info
    s = laws.LawSettings.from_data(P.model, traj=tp)
    idx = i["free"]
    assert np.all(i["q"][:, idx] >= s.lower[idx] - 1e-7) and np.all(i["q"][:, idx] <= s.upper[idx] + 1e-7)
    N1 = i["nodes"][0]
    qm = r.evaluate(0.5 * (i["t"][:N1] + i["t"][1:N1 + 1]))[0]      # the interpolant between the nodes
    assert np.all(qm[:, idx] >= s.lower[idx] - 1e-7) and np.all(qm[:, idx] <= s.upper[idx] + 1e-7)
    for a in (i["a_pos"], i["a_neg"]):
        assert a.min() >= -1e-7 and a.max() <= 1 + 1e-7
    assert s.T_min - 1e-7 <= r.T <= s.T_max + 1e-7
    assert ps.follow_min - 1e-7 <= i["T_follow"] <= ps.follow_max + 1e-7
    st = forward_kinematics(P.model, i["q"][-1])
    v_end = head_jacobian(P.model, st) @ i["qd"][-1]
    assert np.linalg.norm(v_end) <= ps.end_speed_fraction * np.linalg.norm(P.racket.v_racket_W) * (1 + 1e-6)


def test_evaluate_reproduces_the_nodes(solved):
    r, _ = solved
    i = r.info
    N1 = i["nodes"][0]
    q, qd, qdd = r.evaluate(i["t"][:N1 + 1])
    assert np.abs(q - i["q"][:N1 + 1]).max() <= 1e-12
    assert np.abs(qd - i["qd"][:N1 + 1]).max() <= 1e-10
    assert np.abs(qdd - i["qdd"][:N1 + 1]).max() <= 1e-8


def test_a_duration_outside_the_window_is_refused(design):
    P, pb, tp, _ = design
    with pytest.raises(InputError, match="window"):
        laws.plan("predictive", P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, 1.0, traj=tp, body=pb,
                  predictive=PredictiveSettings.from_data(**COARSE))
