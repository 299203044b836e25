"""servelib.laws: every law against references outside its own solver (forward kinematics by
central differences, dense sampling of the limits, the textbook quintic, Clarabel, Pinocchio's
mass matrix, knot insertion) on the six serve x mode cases of the pipeline."""

import numpy as np
import pytest

from servelib import aero, dynamics, ik, laws, trajectory
from servelib.errors import InputError
from servelib.kinematics import ChainModel, forward_kinematics
from servelib.laws import common, min_jerk
from servelib.params import load

#: Duration of the fixed-T checks, s (inside the data/laws.toml window).
T_TEST = 0.30
#: Dense evaluation grid of the limit checks (the brief: 2,000 points).
N_DENSE = 2000
CASES = [(m, s) for m in aero.MODES for s in aero.SERVES]


@pytest.fixture(scope="module")
def tp():
    return trajectory.TrajectoryParams.from_data()


@pytest.fixture(scope="module")
def serves():
    """theta^f and v_racket from the pipeline's own stages, once per mode."""
    model = ChainModel.from_data()
    out = {}
    for mode in aero.MODES:
        for s, P in ik.solve_serves(model, aero.serve_launches(mode), ik.IKParams.from_data()).items():
            out[(mode, s)] = (P.model, P.ik.q, P.racket.v_racket_W, dynamics.BodyParams.from_data(P.model))
    return out


@pytest.fixture(scope="module")
def results(serves, tp):
    """Every law at T_TEST on every case (effort with its Clarabel cross-check)."""
    out = {}
    for key, (model, qF, v, body) in serves.items():
        # coarser Gauss-Newton stopping than data/laws.toml (the data defaults are the benchmark's):
        # convergence, the limits and the lower torque integral hold already at these
        S = laws.LawSettings.from_data(model, traj=tp, cost_rtol=1e-4, step_tol=1e-2)
        for law in laws.LAWS:
            opts = {"cross_check": True} if law == "effort" else {}
            out[key + (law,)] = laws.plan(law, model, tp.q_initial, qF, v, T_TEST, settings=S, traj=tp, body=body,
                                          **opts)
    return out


def _head_velocity_fd(model, res, h=2.5e-5):
    """Racket-head velocity at T by the 4th-order central difference of FK along res.evaluate.

    Truncation ~ h^4 |r^(5)| / 30: measured on the paper-mode kick's effort swing 1.7e-8 m/s at
    h = 1e-4 s, falling 16x per halving to 1e-10 at 2.5e-5; rounding ~ eps |r| / h ~ 2e-11 m/s."""
    t = res.T + np.array([-2 * h, -h, h, 2 * h])
    r = forward_kinematics(model, res.evaluate(t)[0]).r_head_W
    return (r[0] - 8 * r[1] + 8 * r[2] - r[3]) / (12 * h)


# ------------------------------------------------------------------------------------ every law
@pytest.mark.parametrize("law", list(laws.LAWS))
@pytest.mark.parametrize("case", CASES)
def test_boundary_postures_and_impact_velocity_by_fk_differences(serves, results, tp, case, law):
    model, qF, v, _ = serves[case]
    res = results[case + (law,)]
    q = res.evaluate(np.array([0.0, res.T]))[0]
    assert np.max(np.abs(q[0] - tp.q_initial)) < 1e-10
    assert np.max(np.abs(q[1] - qF)) < 1e-10
    assert np.max(np.abs(_head_velocity_fd(model, res) - v)) < 1e-8          # m/s, not the solver's residual
    assert res.law == law and res.T == T_TEST


def test_unknown_law_lists_the_choices(serves, tp):
    model, qF, v, _ = serves[("paper", "flat")]
    with pytest.raises(InputError, match="law must be one of .*'paper'.*'torque'"):
        laws.plan("fastest", model, tp.q_initial, qF, v, T_TEST)


@pytest.mark.parametrize("case", CASES[:3])
def test_paper_law_is_plan_swing_bit_for_bit(serves, tp, case):
    """Default T: the same calls as pipeline.run (choose_T, then plan_swing)."""
    model, qF, v, _ = serves[case]
    res = laws.plan("paper", model, tp.q_initial, qF, v, traj=tp)
    ch = trajectory.choose_T(model, tp.q_initial, qF, v, tp)
    sw = trajectory.plan_swing(model, tp.q_initial, qF, v, ch.T, tp)
    t = np.linspace(0.0, sw.T, 301)
    for a, b in zip(res.evaluate(t), trajectory.evaluate(sw, t)):
        assert np.array_equal(a, b)
    assert res.T == ch.T


# ------------------------------------------------------------------------------------ limits
@pytest.mark.parametrize("law", ["effort", "torque"])
@pytest.mark.parametrize("case", CASES)
def test_ranges_speed_caps_and_rest_start_at_dense_points(serves, results, case, law):
    model, _, _, _ = serves[case]
    res = results[case + (law,)]
    S = laws.LawSettings.from_data(model)
    q, qd, _ = res.evaluate(np.linspace(0.0, res.T, N_DENSE))
    free = res.q_initial != res.q_final
    tol = common.LIMIT_ATOL
    assert np.all(q[:, free] >= S.lower[free] - tol) and np.all(q[:, free] <= S.upper[free] + tol)
    assert np.all(np.abs(qd[:, free]) <= S.speed_cap[free] * (1 + 1e-9) + tol)
    assert np.max(np.abs(res.evaluate(0.0)[1])) < 1e-10                   # from rest


def test_posture_outside_a_range_names_joint_and_bound(serves, tp):
    model, qF, v, _ = serves[("paper", "flat")]
    S = laws.LawSettings.from_data(model)
    upper = S.upper.copy()
    upper[6] = qF[6] - 0.1                                                  # theta7 below its final value
    bad = laws.LawSettings.from_data(model, upper=upper)
    with pytest.raises(InputError, match=r"theta\^f puts theta7 .* outside its upper bound"):
        laws.plan("effort", model, tp.q_initial, qF, v, T_TEST, settings=bad)


def test_speed_caps_without_impact_velocity_name_the_binding_caps(serves, tp):
    """Caps at 1.5 x Fleisig's means (instead of data/laws.toml's cap_factor): the paper-mode kick
    ends with theta10 on its upper (radial) bound and cannot reach v_racket; the error names the
    capped joints and the joint on its bound."""
    model, qF, v, _ = serves[("paper", "kick")]
    S = laws.LawSettings.from_data(model)
    cap = S.speed_cap.copy()
    fleisig = np.isin(np.arange(12), [0, 1, 2, 5, 6, 7, 8, 9])
    cap[fleisig] *= 1.5 / load("laws").number("limits.cap_factor", "1")
    bad = laws.LawSettings.from_data(model, speed_cap=cap)
    with pytest.raises(InputError, match=r"reaches 0\.9\d+ of v_racket.*binding speed bounds: theta\d+ [<>]= "
                                         r".*theta10 ends on its upper bound 20\.00 deg"):
        laws.plan("torque", model, tp.q_initial, qF, v, T_TEST, settings=bad)


# ------------------------------------------------------------------------------------ solvers
@pytest.mark.parametrize("case", CASES)
def test_effort_qp_agrees_with_clarabel(results, case):
    """Relative difference in the cost's metric |L'(x_daqp - x_clarabel)| / |L' x_clarabel| (P = L L')."""
    info = results[case + ("effort",)].info
    assert info["agreement"] < 1e-6
    assert abs(info["clarabel_cost"] - results[case + ("effort",)].cost) < 1e-6 * results[case + ("effort",)].cost


def test_effort_cost_is_the_inertia_weighted_integral_by_simpson(serves, results, tp):
    """The QP's assembled cost (Kronecker product with the spline's Gram matrix) against a direct
    2001-point Simpson rule of qdd' M(q_ref) qdd (the integrand is a piecewise polynomial; Simpson's
    error ~ h^4 f'''' is ~1e-9 relative here)."""
    case = ("paper", "flat")
    model, qF, v, body = serves[case]
    res = results[case + ("effort",)]
    M = dynamics.mass_matrix(model, body, 0.5 * (tp.q_initial + qF))
    t = np.linspace(0.0, res.T, 2001)
    qdd = res.evaluate(t)[2]
    f = np.einsum("ni,ij,nj->n", qdd, M, qdd)
    h = t[1] - t[0]
    simpson = h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())
    assert abs(simpson - res.cost) < 1e-6 * res.cost


def test_effort_refined_knots_never_cost_more(serves, tp):
    """Knot insertion keeps every control point (and derivative control point) a convex combination
    of the coarse ones, so the 2x-refined feasible set contains the coarse one: cost(2n) <= cost(n)."""
    model, qF, v, body = serves[("paper", "slice")]
    S = laws.LawSettings.from_data(model)
    a = laws.plan("effort", model, tp.q_initial, qF, v, T_TEST, settings=S, body=body, segments=8)
    b = laws.plan("effort", model, tp.q_initial, qF, v, T_TEST, settings=S, body=body, segments=16)
    assert b.cost <= a.cost * (1 + 1e-9)


# ------------------------------------------------------------------------------------ min jerk
def test_min_jerk_one_joint_rest_to_rest_is_the_textbook_quintic():
    """J = [1], v = 0 and zero final acceleration: q = Delta (10 s^3 - 15 s^4 + 6 s^5) (Flash & Hogan 1985)."""
    b, _, cost = min_jerk.quintic_kkt([0.7], 0.4, [[1.0]], [0.0])
    assert np.max(np.abs(b[0] - 0.7 * np.array([10.0, -15.0, 6.0]))) < 1e-12
    # int_0^T q'''^2 dt = 720 Delta^2 / T^5 for the textbook quintic
    assert abs(cost - 720 * 0.7**2 / 0.4**5) < 1e-9 * cost


# ------------------------------------------------------------------------------------ torque law
@pytest.mark.parametrize("case", CASES)
def test_torque_law_converges_and_beats_effort_and_paper(serves, results, case):
    model, _, _, body = serves[case]
    S = laws.LawSettings.from_data(model, cost_rtol=1e-4, step_tol=1e-2)
    tq = results[case + ("torque",)]
    assert tq.status == "converged" and tq.iterations <= S.max_iter
    assert tq.info["stop"].startswith("model stationary") or tq.info["final_step"] < S.step_tol
    c = {law: laws.torque_integral(model, body, results[case + (law,)], S.W)[0] for law in ("torque", "effort", "paper")}
    assert c["torque"] < c["effort"] and c["torque"] < c["paper"], c


# ------------------------------------------------------------------------------------ pipeline
def test_pipeline_runs_a_law_and_records_it(tp):
    """pipeline.run(law=...) samples that law's swing: it starts at theta^I from rest, its torques
    are dynamics' on that swing, and results_dict names the law (default: the paper's cubic)."""
    from servelib import pipeline

    res = pipeline.run("physics", ("flat",), law="effort")
    r = res.serves["flat"]
    assert r.law == "effort" and r.law_result is not None
    assert np.max(np.abs(r.q[0] - tp.q_initial)) < 1e-10 and np.max(np.abs(r.qd[0])) < 1e-10
    assert r.t[-1] == r.law_result.T
    tau = dynamics.inverse_dynamics(r.model, r.body, r.q, r.qd, r.qdd).tau
    assert np.array_equal(tau, r.torques.tau)
    d = pipeline.results_dict(res)
    assert d["law"] == "effort" and d["serves"]["flat"]["T"] == r.law_result.T
    with pytest.raises(InputError, match="law must be one of"):
        pipeline.run("physics", ("flat",), law="fastest")


def test_paper_law_info_holds_the_cubic_diagnostics(serves, tp):
    """With ``sweep=True`` the cubic's LawResult carries the T sweep over ``tp.sweep_T`` (each
    entry the fixed-T cubic's own KKT residual and objective) and, at a given T, the rule's record
    marked "requested" with the kinetic effort Q0/T + Q1 + Q2 T of its coefficients."""
    model, qF, v, _ = serves[("paper", "flat")]
    T = 0.31
    r = laws.plan("paper", model, tp.q_initial, qF, v, T, traj=tp, sweep=True, cross_check=False)
    sw, ch, grid = r.info["trajectory"], r.info["swing_time"], r.info["sweep"]
    assert r.T == T and sw.T == T and r.info["agreement"] is None and sw.osqp is None
    Q0, Q1, Q2 = ch.effort_coefficients
    assert ch.rule == "requested" and ch.T == T and ch.effort == pytest.approx(Q0 / T + Q1 + Q2 * T, rel=1e-14)
    np.testing.assert_array_equal(grid.T, tp.sweep_T)
    for k in (0, len(grid.T) // 2, len(grid.T) - 1):
        one = trajectory.plan_swing(model, tp.q_initial, qF, v, float(grid.T[k]), tp, cross_check=False)
        assert grid.residual[k] == pytest.approx(one.kkt.residual, rel=1e-6, abs=1e-12)
        assert grid.objective[k] == pytest.approx(one.kkt.objective, rel=1e-9)
    plain = laws.plan("paper", model, tp.q_initial, qF, v, T, traj=tp)
    assert plain.info["sweep"] is None and plain.info["swing_time"] is None


def test_pipeline_on_another_law_has_no_cubic_fields():
    """A result holds one swing: on another law results.json has no cubic diagnostics."""
    from servelib import pipeline

    res = pipeline.run("paper", ("flat",), law="min_jerk")
    r = res.serves["flat"]
    assert r.swing is None and r.sweep is None and r.swing_time is None and r.T == r.law_result.T
    entry = pipeline.results_dict(res)["serves"]["flat"]
    assert not {"T_rule", "kkt_residual", "kkt_multipliers", "kkt_residual_sweep", "solver_agreement"} & set(entry)
