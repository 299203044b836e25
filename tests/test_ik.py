"""Impact-posture IK: constraints met (checked by an independent FK call), bounds respected, the
small-step limit against the closed-form weighted minimum-norm step, failures named."""

import dataclasses

import numpy as np
import pytest

from servelib.errors import InputError, SolverError
from servelib.ik import IKParams, model_at_hip, solve_impact_posture
from servelib.kinematics import ChainModel, forward_kinematics, head_jacobian, to_body

D = np.pi / 180.0
BIG = np.full(12, 2 * np.pi)


@pytest.fixture(scope="module")
def model():
    return ChainModel.from_data("candidate")


@pytest.fixture(scope="module")
def params():
    return IKParams.from_data("candidate")


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# A stand-in target: the paper-mode impact point (3.00, 0.00, 2.30) m in the court frame and the
# flat serve's launch direction (the impact model's normal is within ~3 deg of it).
N_FLAT = _unit([-13.66, 49.97, -4.49])


def _check(model, r, r_t, n_t, p):
    s = forward_kinematics(model_at_hip(model, r.hip_height), r.q)   # independent re-evaluation
    assert np.linalg.norm(s.r_head_W - r_t) <= p.tol_position
    assert 1.0 - s.n_rkt_W @ n_t <= p.tol_normal
    assert np.all(r.q >= p.lower - 1e-12) and np.all(r.q <= p.upper + 1e-12)
    np.testing.assert_array_equal(r.q[[10, 11]], p.q_ref[[10, 11]])
    if p.hip_mode == "free":
        assert p.hip_lower - 1e-12 <= r.hip_height <= p.hip_upper + 1e-12
    else:
        assert r.hip_height == model.r_hip_B[2]


@pytest.mark.parametrize("start", [None, "zero", "table"])
def test_constraints_met_from_several_starts(model, params, start):
    r_t = to_body(model, [3.0, 0.0, 2.30])
    q0 = {None: None, "zero": np.r_[np.zeros(6), np.pi / 2, np.zeros(5)],
          "table": D * np.array([-25.35, 8.42, 30.0, 22.84, 13.18, 77.96, 180.0, -27.97, -49.8, 10.01,
                                 50.0, 30.0])}[start]
    r = solve_impact_posture(model, r_t, N_FLAT, params, q0=q0)
    _check(model, r, r_t, N_FLAT, params)
    assert r.status == 0 and r.position_error <= 1e-6 and r.normal_error <= 1e-9  # data/ik.toml [tolerance]
    assert all(s.feasible for s in r.starts)
    # every feasible start reaches the same optimum here (the kept one is the cheapest); SLSQP's
    # ftol 1e-12 on the cost (~1 rad^2): measured spread 4e-13
    costs = [s.cost for s in r.starts]
    assert r.starts[r.start].cost == min(costs) and max(costs) - min(costs) < 1e-10
    # the kept start polished onto the KKT point (feasible to round-off): the same cost to 1e-10
    assert abs(r.cost - min(costs)) < 1e-10


def test_active_limits_reported_and_respected(model, params):
    # The Figure-1 theta_10 = 35 deg lies above the radial-deviation limit 20 deg: the solution
    # must sit on that bound and report it.
    r = solve_impact_posture(model, to_body(model, [3.0, 0.0, 2.30]), N_FLAT, params)
    assert (10, "upper") in r.active_limits
    assert r.q[9] == pytest.approx(params.upper[9], abs=1e-9)
    for j, side in r.active_limits:
        if j > 0:
            b = params.lower if side == "lower" else params.upper
            assert abs(r.q[j - 1] - b[j - 1]) <= params.tol_active


# ------------------------------------------------------------------ active bounds and multipliers
def _fd_constraint_rows(model, q):
    """The 5 linearised IK constraints at q by central differences of forward_kinematics (not the
    IK's analytic Jacobian): head position (3 rows) and the normal's two tangent components; the
    hip moves the head along e_z (last column)."""
    n = forward_kinematics(model, q).n_rkt_W
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    eps, cols = 1e-6, []
    for j in range(10):
        d = np.zeros(12)
        d[j] = eps
        a, b = forward_kinematics(model, q + d), forward_kinematics(model, q - d)
        dn = (a.n_rkt_W - b.n_rkt_W) / (2 * eps)
        cols.append(np.r_[(a.r_head_W - b.r_head_W) / (2 * eps), e1 @ dn, e2 @ dn])
    return np.hstack([np.array(cols).T, [[0.0], [0.0], [1.0], [0.0], [0.0]]])


def _equality_qp(A, W, rows, rhs):
    """min x^T W x s.t. A x = 0, rows x = rhs, by its KKT system [[2W, B^T], [B, 0]]; returns x, the
    multipliers of ``rows`` and the optimal cost. With L = x^T W x + lam^T (B x - b), d f*/d b = -lam."""
    B = np.vstack([A, rows])
    b = np.r_[np.zeros(len(A)), rhs]
    n, m = W.shape[0], len(b)
    sol = np.linalg.solve(np.block([[2 * W, B.T], [B, np.zeros((m, m))]]), np.r_[np.zeros(n), b])
    x = sol[:n]
    return x, sol[n + len(A):], float(x @ W @ x)


@pytest.mark.parametrize("step", [1.0, 2.0])
def test_active_set_and_multipliers_of_a_constructed_case(model, step):
    """Targets = FK of q_ref at the model's hip: without bounds the optimum is q_ref itself (cost 0).
    An upper bound on theta_7 a small delta below q_ref_7 and a hip ceiling a small dh below h_0 cut
    that optimum off, so both must bind (theta_7 and the hip are the only finite bounds). Derived
    independently: the small-step QP min dq^T W dq s.t. the finite-difference linearised constraints
    and the two bounds as equalities has positive multipliers for both (KKT sign condition), so the
    active set is exactly {theta_7 upper, hip upper}, and those multipliers equal the solver's to
    first order in the step."""
    d7, dh = -0.25 * D * step, -0.005 * step
    wide = IKParams.from_data("candidate", lower=-BIG, upper=BIG, hip_lower=0.0, hip_upper=3.0, n_starts=1)
    q, h0 = wide.q_ref, float(model.r_hip_B[2])
    s = forward_kinematics(model, q)
    upper = BIG.copy()
    upper[6] = q[6] + d7
    p = IKParams.from_data("candidate", lower=-BIG, upper=upper, hip_lower=0.0, hip_upper=h0 + dh, n_starts=1)
    r = solve_impact_posture(model, s.r_head_W, s.n_rkt_W, p)
    # the independent linearised problem (variables theta_1..10 and the hip)
    A = _fd_constraint_rows(model, q)
    W = np.diag(np.r_[p.weights[:10], 0.0])
    E = np.zeros((2, 11))
    E[0, 6] = E[1, 10] = 1.0
    _, lam, f_lin = _equality_qp(A, W, E, [d7, dh])
    nu_lin = lam            # upper bounds: nu = -d f*/d u = lam
    assert np.all(nu_lin > 0)
    assert [(b.variable, b.side) for b in r.active_bounds] == [("theta_7", "upper"), ("hip_height", "upper")]
    assert r.active_limits == ((7, "upper"), (0, "upper"))
    b7, bh = r.active_bounds
    assert (b7.bound, b7.unit, bh.bound, bh.unit) == (upper[6], "rad", h0 + dh, "m")
    assert b7.as_dict() == {"variable": "theta_7", "side": "upper", "bound": pytest.approx(np.degrees(upper[6])),
                            "unit": "deg"}
    assert abs(b7.value - b7.bound) <= p.tol_active and abs(bh.value - bh.bound) <= p.tol_active_hip
    nu = np.array([b7.multiplier, bh.multiplier])
    # first order: the relative gap grows linearly with the step (measured 1.1e-2, 7.9e-3 at step 1;
    # 2.2e-2, 1.6e-2 at step 2), so the discrepancy is the linearisation, not the multipliers
    np.testing.assert_allclose(nu, nu_lin, rtol=0.015 * step)
    assert r.cost == pytest.approx(f_lin, rel=0.01 * step)
    # and the multipliers explain the solution: the stationarity residual is small against the cost
    # gradient (SLSQP stops on ftol 1e-12 in the cost; measured 7e-5 and 3e-6 of |grad f|)
    grad = 2.0 * p.weights[:10] * (r.q - q)[:10]
    assert r.stationarity < 1e-3 * np.linalg.norm(grad)


def test_multiplier_is_the_cost_sensitivity_to_the_bound(model, params, paper_postures):
    """Paper-mode flat serve with the data's limits. Without joint limits the optimum has theta_10
    = 33 deg, beyond its 20 deg upper limit and inside every other limit, so theta_10 upper is the
    bound expected to bind; the solver's active set is exactly that, and its multiplier equals the
    envelope-theorem derivative -d cost*/d upper_10 by central differences of re-solved IKs."""
    P = paper_postures["flat"]
    r_t, n_t = P.impact_point_B, P.racket.n_face_W
    wide = solve_impact_posture(model, r_t, n_t, IKParams.from_data("candidate", lower=-BIG, upper=BIG))
    violated = [(j + 1, "upper" if wide.q[j] > params.upper[j] else "lower") for j in range(12)
                if not params.lower[j] <= wide.q[j] <= params.upper[j]]
    assert violated == [(10, "upper")] and wide.active_bounds == ()
    assert params.hip_lower < wide.hip_height < params.hip_upper  # the hip is inside its range too
    r = P.ik
    assert r.active_limits == ((10, "upper"),)
    (b,) = r.active_bounds
    assert b.name == "wrist radial/ulnar deviation" and b.as_dict() == {
        "variable": "theta_10", "side": "upper", "bound": pytest.approx(20.0), "unit": "deg"}
    eps = 0.25 * D
    cost = []
    for sign in (1, -1):
        up = params.upper.copy()
        up[9] += sign * eps
        cost.append(solve_impact_posture(model, r_t, n_t, IKParams.from_data("candidate", upper=up)).cost)
    nu_fd = -(cost[0] - cost[1]) / (2 * eps)
    # central difference O(eps^2): measured relative 9e-6 at 0.25 deg (3.6e-5 at 0.5, 1.5e-6 at 0.1)
    assert b.multiplier > 0.1
    assert b.multiplier == pytest.approx(nu_fd, rel=1e-4)


def test_no_bound_binds_inside_the_ranges(model, params):
    """A reference posture strictly inside every limit and the hip range, targets a small step from
    it: the unbounded optimum is to first order that step (the weighted minimum-norm step), whose
    every coordinate stays > 4 deg from its limits, so no bound may be reported, and the equality
    multipliers alone must make the gradient vanish."""
    q_ref = np.clip(params.q_ref, params.lower + 5 * D, params.upper - 5 * D)
    q_ref[10:] = params.q_ref[10:]
    delta = np.r_[np.random.default_rng(3).normal(0, 1, 10), 0, 0] * 0.5 * D
    s = forward_kinematics(model, q_ref + delta)
    r = solve_impact_posture(model, s.r_head_W, s.n_rkt_W, params, q_ref=q_ref)
    assert np.all(np.minimum(r.q - params.lower, params.upper - r.q)[:10] > 4 * D)
    assert params.hip_lower + 0.2 < r.hip_height < params.hip_upper - 0.2
    assert r.active_bounds == () and r.active_limits == ()
    grad = 2.0 * params.weights[:10] * (r.q - q_ref)[:10]
    # measured: smallest margin 5.6 deg, |grad f| 0.14, stationarity 1.3e-7 (9e-7 of |grad f|)
    assert r.cost > 1e-6 and r.stationarity < 1e-3 * np.linalg.norm(grad)


def test_reference_reproduces_itself(model, params):
    # Limit case: targets computed from q_ref itself -> q_ref (the unique zero-cost point), zero cost,
    # hip unchanged, reached from one start 0.15 rad away (not from q_ref itself, where it starts).
    p = IKParams.from_data("candidate", lower=-BIG, upper=BIG, n_starts=1)
    s = forward_kinematics(model, p.q_ref)
    q0 = p.q_ref + np.r_[np.random.default_rng(9).normal(0, 0.15, 10), 0, 0]
    r = solve_impact_posture(model, s.r_head_W, s.n_rkt_W, p, q0=q0)
    # SLSQP stops when the cost changes by < ftol 1e-12 rad^2 (|dq| ~ 1e-6 rad at worst); this seeded
    # start measures 3e-8 rad, cost 3e-15, hip 7e-9 m: the earlier 1e-7 bounds hold
    assert np.abs(r.q - p.q_ref).max() < 1e-7
    assert r.cost < 1e-12 and r.hip_height == pytest.approx(model.r_hip_B[2], abs=1e-7)


def test_small_step_equals_weighted_minimum_norm_step(model):
    # For a target a small step delta away from q_ref (hip fixed, no limits), the optimum is to first
    # order the closed-form weighted minimum-norm step dq = W^-1 A^T (A W^-1 A^T)^-1 A delta, with A
    # the 5 constraint rows (head J_v, and the normal's two tangent components (n_i x n).e_k).
    p = IKParams.from_data("candidate", lower=-BIG, upper=BIG, hip_mode="fixed")
    rng = np.random.default_rng(4)
    delta = np.r_[rng.normal(0, 1, 10), 0, 0] * 1e-3
    s0 = forward_kinematics(model, p.q_ref)
    s1 = forward_kinematics(model, p.q_ref + delta)
    r = solve_impact_posture(model, s1.r_head_W, s1.n_rkt_W, p)
    n = s0.n_rkt_W
    e1 = np.cross(n, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    Jn = np.cross(s0.axis_W, n).T
    A = np.vstack([head_jacobian(model, s0), e1 @ Jn, e2 @ Jn])[:, :10]
    Winv = np.diag(1.0 / p.weights[:10])
    dq = Winv @ A.T @ np.linalg.solve(A @ Winv @ A.T, A @ delta[:10])
    err = np.abs(r.q[:10] - p.q_ref[:10] - dq).max()
    assert err < 20 * np.linalg.norm(delta) ** 2     # second order in the step
    assert np.abs(dq).max() > 1e-4                   # and the step itself is not negligible


def test_hip_free_takes_up_the_height(model, params):
    # Zero hip cost: raising the target by 0.1 m moves only the hip (the joints stay put).
    r1 = solve_impact_posture(model, to_body(model, [3.0, 0.0, 2.30]), N_FLAT, params)
    p2 = IKParams.from_data("candidate", hip_lower=0.5)
    a = solve_impact_posture(model, to_body(model, [3.0, 0.0, 2.40]), N_FLAT, p2)
    b = solve_impact_posture(model, to_body(model, [3.0, 0.0, 2.50]), N_FLAT, p2)
    # the same problem shifted in height: the joints agree to the solver's tolerance (measured 2e-15)
    assert np.abs(a.q - b.q).max() < 1e-9
    assert b.hip_height - a.hip_height == pytest.approx(0.10, abs=1e-9)
    assert r1.hip_height >= params.hip_lower


def test_hip_fixed_keeps_the_model_height(model):
    p = IKParams.from_data("candidate", hip_mode="fixed")
    r_t = to_body(model, [3.0, 0.0, 2.50])
    r = solve_impact_posture(model, r_t, N_FLAT, p)
    _check(model, r, r_t, N_FLAT, p)


def test_unreachable_position_names_the_constraint(model, params):
    with pytest.raises(SolverError, match="position constraint infeasible.*beyond the chain's reach"):
        solve_impact_posture(model, [0.0, 5.0, 2.3], N_FLAT, params)


def test_infeasible_within_reach_names_the_failing_constraints(model, params):
    # Within reach but too far for the joint limits.
    with pytest.raises(SolverError, match=r"position \|r_head - r_target\| = .* m > 1e-06 m"):
        solve_impact_posture(model, [0.0, 1.3, 2.0], N_FLAT, params)


def test_unreachable_normal_names_the_normal(model):
    # All joints frozen by zero-width bounds: the hip can still reach the head height, the normal
    # cannot turn.
    q = IKParams.from_data("candidate").q_ref
    q = np.clip(q, *[IKParams.from_data("candidate").lower, IKParams.from_data("candidate").upper])
    p = IKParams.from_data("candidate", lower=q, upper=q, n_starts=1)
    s = forward_kinematics(model, q)
    with pytest.raises(SolverError, match="normal 1 - n_rkt.n_target = .* > 1e-09") as e:
        solve_impact_posture(model, s.r_head_W - [0, 0, 0.1], _unit([0, 1.0, 0.2]), p)
    assert "position" not in str(e.value)


@pytest.mark.parametrize("r_t,n_t,match", [
    ([0, 0], N_FLAT, "r_head_target_B must have shape"),
    ([0, 0, np.nan], N_FLAT, "r_head_target_B must be finite"),
    ([0, 0, 2.3], [0, 2.0, 0], "n_target_W must be a unit vector"),
    ([0, 0, 2.3], [0, 1.0], "n_target_W must have shape"),
])
def test_bad_targets(model, params, r_t, n_t, match):
    with pytest.raises(InputError, match=match):
        solve_impact_posture(model, r_t, n_t, params)


def test_bad_params_and_mismatch(model, params):
    with pytest.raises(InputError, match="convention"):
        solve_impact_posture(ChainModel.from_data("palm_up"), [0, 0, 2.3], N_FLAT, params)
    with pytest.raises(InputError, match="hip_mode must be one of"):
        IKParams.from_data("candidate", hip_mode="floating")
    with pytest.raises(InputError, match="weights must be >= 0"):
        IKParams.from_data("candidate", weights=-np.ones(12))
    with pytest.raises(InputError, match="convention must be one of"):
        IKParams.from_data("nonesuch")
    with pytest.raises(InputError, match="q_ref must have shape"):
        solve_impact_posture(model, [0, 0, 2.3], N_FLAT, params, q_ref=np.zeros((2, 12)))
    with pytest.raises(InputError, match="q0 must"):
        solve_impact_posture(model, [0, 0, 2.3], N_FLAT, params, q0=np.zeros(11))
    with pytest.raises(InputError, match=r"hip_height = -1 m is outside the allowed range \[0.0, inf\] m"):
        model_at_hip(model, -1.0)


# ------------------------------------------------------------------ Table 1, audit, figures
@pytest.fixture(scope="module")
def paper_postures(model, params):
    from servelib.aero import serve_launches
    from servelib.ik import solve_serves
    return solve_serves(model, serve_launches("paper"), params)


def test_serve_postures_meet_their_targets(model, paper_postures, params):
    for s, p in paper_postures.items():
        _check(model, p.ik, p.impact_point_B, p.racket.n_face_W, params)
        np.testing.assert_allclose(p.impact_point_B, p.impact_point_C - model.server_position_C, atol=1e-15)
        # the model handed downstream has the solved hip: its FK reproduces the head directly
        np.testing.assert_allclose(forward_kinematics(p.model, p.ik.q).r_head_W, p.impact_point_B, atol=1e-6)


def test_write_table1_files(tmp_path, paper_postures):
    import pandas as pd

    from servelib.params import load
    from servelib.precision import Precision
    from servelib.tables import write_table1
    paths = write_table1(paper_postures, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table1.csv", "table1.md", "table1.tex"]  # no temp files
    df = pd.read_csv(paths[0], comment="#").set_index("quantity")
    ref = load("paper")
    for s, p in paper_postures.items():
        paper_q = ref.array(f"serve.{s}.q_final", "deg", (12,))
        ours = np.array([float(df.loc[f"theta_{j}", f"{s}_ours"]) for j in range(1, 13)])
        # written at the posture family's digits (data/replication.toml): within half a unit of the last
        half = 0.5 * 10.0 ** (1 - Precision.from_data().family("table1.theta_1").digits)
        np.testing.assert_allclose(ours, np.degrees(p.ik.q), rtol=half, atol=1e-12)
        np.testing.assert_allclose([float(df.loc[f"theta_{j}", f"{s}_paper"]) for j in range(1, 13)], paper_q)
        # diff = written ours - paper, at the decimal place of ours: the printed cells add up
        np.testing.assert_allclose([float(df.loc[f"theta_{j}", f"{s}_diff"]) for j in range(1, 13)],
                                   ours - paper_q, atol=1e-9)
        assert float(df.loc["dot_target", f"{s}_ours"]) == pytest.approx(p.ik.dot, abs=1e-15)
        assert df.loc["mode", f"{s}_ours"] == "paper"
    for p in paths:
        assert "paper mode" in p.read_text() or "mode=paper" in p.read_text()
    assert r"\begin{tabular}" in paths[1].read_text()


def test_write_table1_rejects_mixed_modes(tmp_path, paper_postures):
    import dataclasses

    from servelib.tables import write_table1
    rows = dict(paper_postures)
    rows["kick"] = dataclasses.replace(rows["kick"], mode="physics")
    with pytest.raises(InputError, match="one mode"):
        write_table1(rows, tmp_path)
    with pytest.raises(InputError, match="rows keys"):
        write_table1({"lob": rows["flat"]}, tmp_path)


def test_audit_against_hand_checks(model, params):
    from servelib.ik import audit_paper_postures
    # A posture built to sit on theta_7's upper limit (180) and 5 deg inside theta_3's (45 - 5):
    q = np.degrees(np.clip(params.q_ref, params.lower, params.upper))
    q[6], q[2] = 180.0, 40.0
    s = forward_kinematics(model, np.deg2rad(q))
    df = audit_paper_postures({"candidate": model}, {"x": q}, {"x": s.n_rkt_W * 3.0},
                              impact_point_B=s.r_head_W - [0, 0, 0.2], params_by_convention={"candidate": params})
    r = df.iloc[0]
    assert r.t7_on_limit and r.t7_margin_deg == pytest.approx(0.0, abs=1e-12)
    assert not r.t3_on_limit and r.t3_margin_deg == pytest.approx(5.0)
    assert r.dot_ball == pytest.approx(1.0) and r.violations == ""
    assert r.hip_for_impact == pytest.approx(model.r_hip_B[2] - 0.2) and r.head_miss_xy == pytest.approx(0.0)


def test_figure_face_lies_in_the_face_plane(model, params):
    from servelib.figures.body import RacketFace, face_outline, sample
    S = forward_kinematics(model, np.stack([params.q_ref, params.q_ref + 0.1]))
    s = sample(S, 1)
    f = RacketFace.from_data()
    E = face_outline(s, f)
    d = E - s.r_head_W
    assert np.abs(d @ s.n_rkt_W).max() < 1e-12                       # in the plane normal to n_rkt
    assert np.abs(d @ s.v_rkt_W).max() == pytest.approx(f.half_length)  # long axis along the heading
    with pytest.raises(InputError, match="index must address"):
        sample(S, (0, 1))


def test_figures_render(tmp_path, model, paper_postures):
    from servelib.figures.body import make_body_figure1, make_impact_postures
    for p in make_body_figure1(tmp_path, model) + make_impact_postures(tmp_path, paper_postures):
        assert p.stat().st_size > 1000


def test_constraint_and_cost_gradients_vs_central_differences(model, params):
    from servelib.ik import _Problem
    r_t = to_body(model, [3.0, 0.0, 2.30])
    pr = _Problem(model, r_t, N_FLAT, params, params.q_ref)
    x = np.append(params.q_ref[params.free] + 0.05, 0.9)
    eps = 1e-6
    for f, jac in ((pr.eq, pr.eq_jac), (pr.ineq, pr.ineq_jac), (lambda x: np.atleast_1d(pr.cost(x)),
                                                                 lambda x: pr.cost_grad(x)[None, :])):
        J = jac(x)
        Jfd = np.stack([(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(len(x))], -1)
        # central differences at 1e-6: truncation ~1e-13, rounding eps_mach |f| / eps ~ 1e-10
        assert np.abs(J - Jfd).max() < 1e-8


def _reach_target(model, params, direction, margin):
    """A body-frame target ``max_reach + margin`` from the nearest hip position along ``direction``
    (unit, body frame): horizontally from the hip at mid height, vertically from the highest or
    lowest hip the IK may use."""
    from servelib.ik import max_reach

    hip = np.asarray(model.r_hip_B, float).copy()
    d = np.asarray(direction, float)
    if d[2] > 0:
        hip[2] = params.hip_upper if params.hip_mode == "free" else hip[2]
    elif d[2] < 0:
        hip[2] = params.hip_lower if params.hip_mode == "free" else hip[2]
    else:
        hip[2] = 0.5 * (params.hip_lower + params.hip_upper) if params.hip_mode == "free" else hip[2]
    return hip + (max_reach(model) + margin) * d


DIRECTIONS = {"+x": [1, 0, 0], "-x": [-1, 0, 0], "+y": [0, 1, 0], "-y": [0, -1, 0], "up": [0, 0, 1], "down": [0, 0, -1]}


@pytest.mark.parametrize("hip_mode", ["free", "fixed"])
@pytest.mark.parametrize("direction", list(DIRECTIONS))
def test_target_out_of_reach_in_each_direction(model, hip_mode, direction):
    """1 cm beyond the reach (sum of the segment lengths) from the nearest admissible hip, in each
    of the six directions and both hip modes: the reach check names the constraint and the gap."""
    p = IKParams.from_data("candidate", hip_mode=hip_mode, n_starts=1)
    r_t = _reach_target(model, p, DIRECTIONS[direction], 0.01)
    with pytest.raises(SolverError, match=r"position constraint infeasible: .* 0.010 m beyond the chain's reach"):
        solve_impact_posture(model, r_t, N_FLAT, p)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_free_hip_extends_the_vertical_reach(model, direction):
    """1 cm inside the reach of the highest (lowest) hip, which the fixed hip cannot reach: not a
    reach error with the free hip (whatever else fails), a reach error with the fixed hip."""
    from servelib.ik import max_reach

    free = IKParams.from_data("candidate", hip_mode="free", n_starts=1)
    r_t = _reach_target(model, free, DIRECTIONS[direction], -0.01)
    assert abs(r_t[2] - model.r_hip_B[2]) > max_reach(model)
    try:
        solve_impact_posture(model, r_t, N_FLAT, free)
    except SolverError as e:
        assert "beyond the chain's reach" not in str(e)
    fixed = IKParams.from_data("candidate", hip_mode="fixed", n_starts=1)
    with pytest.raises(SolverError, match="beyond the chain's reach"):
        solve_impact_posture(model, r_t, N_FLAT, fixed)


@pytest.mark.parametrize("field,lo,hi,lo_open", [
    ("hip_weight", 0.0, None, False), ("tol_normal", 0.0, 1.0, True), ("tol_position", 0.0, 1.0, True),
    ("ftol", 0.0, 1.0, True), ("tol_active", 0.0, None, True), ("tol_active_hip", 0.0, None, True),
    ("start_spread", 0.0, np.pi, False)])
def test_params_ranges_on_both_sides(params, field, lo, hi, lo_open):
    from dataclasses import replace

    with pytest.raises(InputError, match=rf"^{field} = "):
        replace(params, **{field: lo - 0.1})
    if lo_open:
        with pytest.raises(InputError, match=rf"^{field} = 0 .*outside the allowed range \(0.0"):
            replace(params, **{field: lo})
    else:
        assert getattr(replace(params, **{field: lo}), field) == lo
    if hi is not None:
        assert getattr(replace(params, **{field: hi}), field) == hi
        with pytest.raises(InputError, match=rf"^{field} = "):
            replace(params, **{field: hi * 1.01})


def test_params_fixed_joints_and_hip_range(params):
    from dataclasses import replace

    q1 = params.q_ref.copy()
    q1[0] = 0.5 * (params.lower[0] + params.upper[0])
    assert replace(params, q_ref=q1, fixed=(1,)).fixed == (1,)
    q12 = q1.copy()
    q12[11] = 0.5 * (params.lower[11] + params.upper[11])
    assert replace(params, q_ref=q12, fixed=(12,)).fixed == (12,)
    for bad in ((0,), (13,)):
        with pytest.raises(InputError, match=r"fixed joints must be joint numbers in \[1, 12\]"):
            replace(params, fixed=bad)
    assert replace(params, hip_lower=0.0).hip_lower == 0.0
    with pytest.raises(InputError, match="hip_lower"):
        replace(params, hip_lower=-0.01)
    assert replace(params, hip_upper=params.hip_lower).hip_upper == params.hip_lower
    with pytest.raises(InputError, match="hip_upper"):
        replace(params, hip_upper=params.hip_lower - 0.01)


@pytest.mark.parametrize("key,good,bad", [("count", "1000", "1001"), ("count", "1", "0"),
                                          ("seed", "4294967295", "4294967296"), ("seed", "0", "-1")])
def test_data_file_start_ranges(data_copy, key, good, bad):
    import re

    path = data_copy / "ik.toml"
    text = path.read_text()
    pat = re.compile(rf"(?ms)(^\[starts\].*?^{key} = \{{ value = )[^,]+")
    assert pat.search(text)
    path.write_text(pat.sub(rf"\g<1>{good}", text))
    p = IKParams.from_data("candidate")
    assert (p.n_starts if key == "count" else p.seed) == int(good)
    path.write_text(pat.sub(rf"\g<1>{bad}", text))
    from servelib.errors import DataFileError

    with pytest.raises(DataFileError, match=rf"starts.{key}"):
        IKParams.from_data("candidate")


def test_joint_limits_and_reference_posture_ranges_in_the_data_files(data_copy):
    """Limits and the reference posture beyond +-360 deg are DataFileErrors; +-360 itself is allowed."""
    import re

    from servelib.errors import DataFileError

    path = data_copy / "paper.toml"
    text = path.read_text()
    pat = re.compile(r"(?ms)(^\[figure1\].*?^q = \{ value = \[)([^,\]]+)")
    assert pat.search(text)
    for v, ok in (("360.0", True), ("-360.0", True), ("360.5", False), ("-360.5", False)):
        path.write_text(pat.sub(rf"\g<1>{v}", text))
        if ok:
            IKParams.from_data("candidate", lower=np.full(12, -7.0), upper=np.full(12, 7.0))
        else:
            with pytest.raises(DataFileError, match="figure1.q"):
                IKParams.from_data("candidate")
    path.write_text(text)
    ik = data_copy / "ik.toml"
    t = ik.read_text()
    lim = re.compile(r"(?m)^(lower = \{ value = \[)([^,\]]+)")
    assert lim.search(t)
    for v in ("-360.5", "400.0"):
        ik.write_text(lim.sub(rf"\g<1>{v}", t, count=1))
        with pytest.raises(DataFileError, match="lower"):
            IKParams.from_data("candidate")


def test_audit_target_normal_and_margins(model, params):
    from servelib.ik import ON_LIMIT_DEG, audit_paper_postures

    assert ON_LIMIT_DEG == 0.005

    lo, hi = np.degrees(params.lower), np.degrees(params.upper)
    q = np.degrees(np.clip(params.q_ref, params.lower, params.upper))
    q[:10] = 0.5 * (lo[:10] + hi[:10])
    q[4] = lo[4] + 1.0   # the second smallest margin, theta_5
    q[2] = hi[2] - 0.5 * ON_LIMIT_DEG  # within the on-limit tolerance of theta_3's upper limit
    s = forward_kinematics(model, np.deg2rad(q))
    t = _unit([0.3, 1.0, -0.2])
    r = audit_paper_postures({"candidate": model}, {"x": q}, {}, target_normals={"x": t * 2.0},
                             params_by_convention={"candidate": params}).iloc[0]
    assert r.dot_target == pytest.approx(float(s.n_rkt_W @ t), abs=1e-12)
    assert r.angle_target_deg == pytest.approx(np.degrees(np.arccos(s.n_rkt_W @ t)), abs=1e-9)
    assert r.min_margin_joint == 3 and r.min_margin_deg == pytest.approx(0.5 * ON_LIMIT_DEG, abs=1e-9)
    assert r.t3_on_limit and not r.t7_on_limit


def test_solve_serves_keeps_the_launch_mode(model):
    from servelib import aero
    from servelib.ik import solve_serves

    for mode in ("paper", "physics"):
        launches = aero.serve_launches(mode, ("flat",))
        P = solve_serves(model, launches, IKParams.from_data("candidate"))["flat"]
        assert P.mode == mode and P.serve == "flat"
        np.testing.assert_array_equal(P.launch_velocity_W, launches["flat"].launch_velocity)


def fd_kkt_residual(model, r, p):
    """KKT stationarity of an IK result from finite differences of the cost and constraints
    (forward kinematics only, none of the solver's analytic Jacobians), with its active bounds:
    ``min |grad f + J^T lambda + sum_A s_i nu_i e_i|`` over the multipliers, and ``|grad f|``."""
    free = p.free
    hip = p.hip_mode == "free"
    h0 = float(model.r_hip_B[2])
    q_ref = p.q_ref
    # any orthonormal pair spanning the plane orthogonal to the target normal
    e = np.linalg.svd(r.n_target_W[None, :])[2][1:]

    def unpack(x):
        q = q_ref.copy()
        q[free] = x[:len(free)]
        return q, (x[-1] if hip else h0)

    def f(x):
        q, h = unpack(x)
        return np.sum(p.weights * (q - q_ref) ** 2) + p.hip_weight * (h - h0) ** 2

    def c(x):
        q, h = unpack(x)
        s = forward_kinematics(model, q)
        return np.concatenate([s.r_head_W + [0.0, 0.0, h - h0] - r.r_target_B, e @ s.n_rkt_W])

    x = np.append(r.q[free], r.hip_height) if hip else r.q[free].copy()
    step = 1e-6
    g, J = np.zeros(x.size), np.zeros((5, x.size))
    for j in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[j] += step
        xm[j] -= step
        g[j] = (f(xp) - f(xm)) / (2 * step)
        J[:, j] = (c(xp) - c(xm)) / (2 * step)
    cols = [J.T]
    for b in r.active_bounds:
        k = len(x) - 1 if b.joint == 0 else int(np.flatnonzero(free == b.joint - 1)[0])
        ek = np.zeros((x.size, 1))
        ek[k] = 1.0 if b.side == "upper" else -1.0
        cols.append(ek)
    M = np.hstack(cols)
    sol = np.linalg.lstsq(M, -g, rcond=None)[0]
    return float(np.linalg.norm(M @ sol + g)), float(np.linalg.norm(g)), float(np.linalg.norm(c(x)))


@pytest.mark.parametrize("start", [None, "table"])
def test_polished_posture_is_a_kkt_point_by_finite_differences(model, params, start):
    # SLSQP alone leaves |grad L| ~ 3e-7 here (its ftol on a flat cost); the Newton-KKT polish
    # brings it to round-off, which central differences (error ~1e-10) see as < 1e-8
    q0 = None if start is None else D * np.array([-25.35, 8.42, 30.0, 22.84, 13.18, 77.96, 180.0, -27.97,
                                                  -49.8, 10.01, 50.0, 30.0])
    r_t = to_body(model, [3.0, 0.0, 2.30])
    r = solve_impact_posture(model, r_t, N_FLAT, params, q0=q0)
    assert r.polish is not None and r.polish.iterations <= 5
    res, gnorm, cons = fd_kkt_residual(model, r, params)
    assert gnorm > 0.1 and res < 1e-8, (res, gnorm)
    assert cons < 1e-12
    assert r.polish.stationarity < 1e-12 and r.polish.constraint < 1e-12 and r.stationarity < 1e-12


def test_polished_posture_does_not_depend_on_the_start(model, params):
    # two start sets that SLSQP ends ~1e-8 rad apart: after the polish the same point to 1e-12
    r_t = to_body(model, [3.0, 0.0, 2.30])
    a = solve_impact_posture(model, r_t, N_FLAT, params)
    b = solve_impact_posture(model, r_t, N_FLAT, dataclasses.replace(params, n_starts=1, seed=1),
                             q0=params.q_ref + 0.05)
    sa, sb = a.starts[a.start], b.starts[b.start]
    assert sa.q0 is not sb.q0
    np.testing.assert_allclose(b.q, a.q, rtol=0, atol=1e-12)
    assert abs(b.hip_height - a.hip_height) < 1e-12


def test_polish_is_chain_generic_arm14():
    # the 14-joint anatomical chain (its own limits, fixed joints and hip bounds): same KKT check
    from servelib import aero, ik
    arm14 = ChainModel.from_data(chain="arm14")
    p = IKParams.for_model(arm14)
    launches = aero.serve_launches("physics", ("flat",))
    r = ik.solve_serves(arm14, launches, p)["flat"].ik
    assert r.q.shape == (14,) and r.polish is not None
    res, gnorm, cons = fd_kkt_residual(arm14, r, p)
    assert res < 1e-8 * max(1.0, gnorm) and cons < 1e-12, (res, gnorm, cons)
    assert r.polish.stationarity < 1e-12
