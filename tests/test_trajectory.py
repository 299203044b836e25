"""servelib.trajectory: the cubic law and the KKT problem of Sec. 4, checked against independent
references (minimum-norm least squares, finite differences of the kinematics, closed-form
polynomial calculus, cvxpy/OSQP) and bad inputs."""

import numpy as np
import pytest

from servelib.errors import InputError, SolverError
from servelib.kinematics import ChainModel, forward_kinematics, head_jacobian
from servelib.params import load
from servelib.trajectory import (AGREEMENT_RTOL, TrajectoryParams, choose_T, evaluate, kkt_system,
                                 peak_joint_speeds, physiology_check, plan_swing, snapshots,
                                 solve_kkt, solve_kkt_osqp, sweep_T)

SERVES = ("flat", "slice", "kick")


@pytest.fixture(scope="module")
def model():
    return ChainModel.from_data()


@pytest.fixture(scope="module")
def params():
    return TrajectoryParams.from_data()


def _v_target(serve):
    """Racket-head velocity at impact: servelib.impact if present, else the scratch stand-in."""
    p = load("paper")
    vb = p.array(f"serve.{serve}.launch_velocity", "m/s", (3,))
    try:
        from servelib.impact import ImpactParams, racket_from_ball
    except ImportError:  # pragma: no cover - development fallback of the brief
        return vb / 1.4
    return racket_from_ball(vb, p.array(f"serve.{serve}.spin", "rad/s", (3,)),
                            ImpactParams.from_data()).v_racket_W


def _q_final(serve):
    """Paper-mode final posture: Table 1 (data/paper.toml), rad."""
    return np.deg2rad(load("paper").array(f"serve.{serve}.q_final", "deg", (12,)))


@pytest.fixture(scope="module")
def swings(model, params):
    out = {}
    for s in SERVES:
        qF, v = _q_final(s), _v_target(s)
        out[s] = plan_swing(model, params.q_initial, qF, v, choose_T(model, params.q_initial, qF, v, params).T,
                            params)
    return out


# ------------------------------------------------------------------ the Jacobian the paper takes by FD
@pytest.mark.parametrize("serve", SERVES)
def test_head_jacobian_matches_central_differences_of_fk(model, serve):
    qF = _q_final(serve)
    J = head_jacobian(model, forward_kinematics(model, qF))
    h = 1e-6
    E = np.eye(12) * h
    r = forward_kinematics(model, np.vstack([qF + E, qF - E])).r_head_W
    J_fd = (r[:12] - r[12:]).T / (2 * h)
    # central-difference truncation ~ h^2 |r'''| ~ 1e-12, rounding ~ eps/h ~ 1e-10 (m/rad)
    assert np.max(np.abs(J - J_fd)) < 1e-8


# ------------------------------------------------------------------ two solvers agree
@pytest.mark.parametrize("serve", SERVES)
def test_closed_form_and_osqp_agree_to_1e6_relative(model, params, serve):
    qF, v = _q_final(serve), _v_target(serve)
    J = head_jacobian(model, forward_kinematics(model, qF))
    d = qF - params.q_initial
    a = solve_kkt(J, d, v, 0.30, free=params.free)
    b = solve_kkt_osqp(J, d, v, 0.30, free=params.free, params=params)
    assert b.status == "optimal"
    rel = np.linalg.norm(a.x - b.x) / np.linalg.norm(a.x)
    assert rel < 1e-6                       # the brief's bar; measured ~1e-15 with polishing
    assert np.allclose(a.multipliers, b.multipliers, rtol=1e-6, atol=1e-9 * np.abs(a.multipliers).max())
    assert a.residual < 1e-12 and b.residual < 1e-8   # m/s
    assert abs(a.objective - b.objective) < 1e-6 * a.objective


def test_plan_swing_records_both_solvers(model, swings):
    """The recorded agreement is |x_closed - x_osqp| / |x_closed| and the recorded condition number is
    numpy's 2-norm cond of the KKT matrix [[2I, A^T], [A, 0]] built here from the head Jacobian."""
    for tr in swings.values():
        assert tr.kkt.solver == "closed_form" and tr.osqp.status == "optimal"
        rel = np.linalg.norm(tr.kkt.x - tr.osqp.x) / np.linalg.norm(tr.kkt.x)
        assert tr.agreement == pytest.approx(rel, rel=1e-12, abs=1e-15) and tr.agreement < AGREEMENT_RTOL
        f = tr.free
        J = head_jacobian(model, forward_kinematics(model, tr.q_F))[:, f]
        A = np.hstack([-2 * J / tr.T, -J / tr.T])
        n = A.shape[1]
        K = np.block([[2 * np.eye(n), A.T], [A, np.zeros((3, 3))]])
        # cond from two SVDs of the same small matrix: rounding, 1e-9 relative
        assert tr.kkt.cond == pytest.approx(np.linalg.cond(K), rel=1e-9)


# ------------------------------------------------------------------ optimality, independently
@pytest.mark.parametrize("serve", SERVES)
def test_kkt_solution_is_the_minimum_norm_solution(model, params, serve):
    """numpy.linalg.lstsq of the eliminated system A x = b returns its minimum-norm solution:
    the same optimum reached without the KKT matrix. And the gradient 2x lies in the row space of A."""
    qF, v = _q_final(serve), _v_target(serve)
    J = head_jacobian(model, forward_kinematics(model, qF))
    d = qF - params.q_initial
    T = 0.28
    sol = solve_kkt(J, d, v, T, free=params.free)
    f = params.free
    # A written out independently from J dq/dt(T) = v with dq/dt(T) = (3d - 2c1 - c2)/T
    A = np.hstack([-2 * J[:, f] / T, -J[:, f] / T])
    b = v - 3 * J[:, f] @ d[f] / T
    x_ref = np.linalg.lstsq(A, b, rcond=None)[0]
    x = np.concatenate([sol.c1[f], sol.c2[f]])
    assert np.linalg.norm(x - x_ref) < 1e-12 * np.linalg.norm(x_ref)
    g = 2 * x
    proj = A.T @ np.linalg.lstsq(A.T, g, rcond=None)[0]
    assert np.linalg.norm(g - proj) < 1e-12 * np.linalg.norm(g)
    # stationarity with the reported multipliers: 2x + A^T lambda = 0
    assert np.linalg.norm(g + A.T @ sol.multipliers) < 1e-12 * np.linalg.norm(g)
    A2, b2, K = kkt_system(J[:, f], d[f], v, T)
    assert np.allclose(A2, A, rtol=0, atol=1e-15) and np.allclose(b2, b, rtol=1e-15)


def test_random_feasible_points_have_larger_objective(model, params):
    """Any other solution x + N z (N a null-space basis of A) has a larger objective."""
    qF, v = _q_final("flat"), _v_target("flat")
    J = head_jacobian(model, forward_kinematics(model, qF))
    d = qF - params.q_initial
    sol = solve_kkt(J, d, v, 0.3, free=params.free)
    A, b, _ = kkt_system(J[:, params.free], d[params.free], v, 0.3)
    N = np.linalg.svd(A)[2][3:].T
    x = np.concatenate([sol.c1[params.free], sol.c2[params.free]])
    z = np.random.default_rng(0).normal(scale=0.05, size=(N.shape[1], 200))
    others = x[:, None] + N @ z
    assert np.allclose(A @ others, b[:, None], atol=1e-10)
    assert np.all(np.sum(others**2, axis=0) > x @ x)


# ------------------------------------------------------------------ the polynomial reproduces the BCs
@pytest.mark.parametrize("serve", SERVES)
def test_polynomial_reaches_final_posture_and_impact_velocity(model, swings, serve):
    tr = swings[serve]
    q, qd, _ = evaluate(tr, [0.0, tr.T])
    assert np.max(np.abs(q[0] - tr.q_I)) < 1e-14
    assert np.max(np.abs(q[1] - _q_final(serve))) < 1e-12
    st = forward_kinematics(model, q[1])
    v = head_jacobian(model, st) @ qd[1]
    assert np.linalg.norm(v - _v_target(serve)) < 1e-9 * np.linalg.norm(_v_target(serve))
    # independent of the Jacobian: central difference of the racket-head position along the swing
    h = 1e-6
    r = forward_kinematics(model, evaluate(tr, [tr.T - h, tr.T + h])[0]).r_head_W
    v_fd = (r[1] - r[0]) / (2 * h)
    # truncation h^2 |d3r/dt3| ~ 1e-9, rounding eps |r| / h ~ 1e-9 m/s against |v| ~ 35 m/s: measured
    # 3.7e-10 relative
    assert np.linalg.norm(v_fd - _v_target(serve)) < 3e-9 * np.linalg.norm(_v_target(serve))
    assert np.all(tr.c1[~tr.free] == 0) and np.all(tr.c2[~tr.free] == 0) and np.all(tr.c3[~tr.free] == 0)


def test_evaluate_derivatives_match_finite_differences(swings):
    tr = swings["kick"]
    h = 1e-5
    t = np.linspace(0.0, tr.T, 7)
    q, qd, qdd = evaluate(tr, t)
    qp, qdp, _ = evaluate(tr, t + h)
    qm, qdm, _ = evaluate(tr, t - h)  # the ends use the margin beyond [0, T]
    assert np.max(np.abs((qp - qm) / (2 * h) - qd)) < 1e-7 * np.abs(qd).max()
    assert np.max(np.abs((qdp - qdm) / (2 * h) - qdd)) < 1e-7 * np.abs(qdd).max()
    assert q.shape == qd.shape == qdd.shape == (7, 12)


def test_peak_joint_speeds_match_a_dense_sampling(swings, params):
    tr = swings["slice"]
    _, qd, _ = evaluate(tr, np.linspace(0, tr.T, 20001))
    dense = np.abs(qd).max(0)
    exact = peak_joint_speeds(tr)
    # a maximum sampled 1/20000 of T from the peak misses it by ~(dt)^2 |qddd| / 2: 1e-6 relative
    assert np.all(exact >= dense - 1e-12) and np.allclose(exact, dense, rtol=1e-6)
    rows = physiology_check(tr, params)
    assert {r.name for r in rows} >= {"shoulder_internal_rotation", "elbow_extension", "wrist_flexion"}


# ------------------------------------------------------------------ T: flat residual, the rule
@pytest.mark.parametrize("serve", SERVES)
def test_residual_is_flat_in_T_and_sweep_matches_single_solves(model, params, serve):
    """Over the sweep 0.20-0.40 s, the residual is flat (Sec. 4.3) and each T's objective is that of the
    minimum-norm solution numpy.linalg.lstsq finds for A x = b written out here."""
    qF, v = _q_final(serve), _v_target(serve)
    sw = sweep_T(model, params.q_initial, qF, v, params.sweep_T, free=params.free)
    assert params.sweep_T[0] == pytest.approx(0.20) and params.sweep_T[-1] == pytest.approx(0.40)
    assert np.all(sw.residual < 1e-9)       # m/s, over 0.20-0.40 s (Sec. 4.3: 'essentially flat')
    f = params.free
    J = head_jacobian(model, forward_kinematics(model, qF))[:, f]
    d = (qF - params.q_initial)[f]
    for k, T in enumerate(sw.T):
        A, b = np.hstack([-2 * J / T, -J / T]), v - 3 * J @ d / T
        x = np.linalg.lstsq(A, b, rcond=None)[0]
        assert np.linalg.norm(A @ x - b) < 1e-12 * np.linalg.norm(b)  # the system is consistent
        # two minimum-norm solutions of the same 3-row system: rounding, 1e-12 relative
        assert sw.objective[k] == pytest.approx(x @ x, rel=1e-12)


@pytest.mark.parametrize("serve", SERVES)
def test_chosen_T_minimises_kinetic_effort_on_a_dense_grid(model, params, serve):
    """The closed-form T* = sqrt(Q0/Q2) against brute force: E(T) = int |qd|^2 dt by Simpson on the
    evaluated polynomial, for planned swings on a grid."""
    qF, v = _q_final(serve), _v_target(serve)
    ch = choose_T(model, params.q_initial, qF, v, params)
    assert params.T_min <= ch.T <= params.T_max
    Ts = np.linspace(params.T_min, params.T_max, 21)
    E = []
    for T in Ts:
        J = head_jacobian(model, forward_kinematics(model, qF))
        s = solve_kkt(J, qF - params.q_initial, v, T, free=params.free)
        ss = np.linspace(0, 1, 201)[:, None]
        qd = (s.c1 + 2 * s.c2 * ss + 3 * s.c3 * ss**2) / T
        f = np.sum(qd**2, axis=1)
        E.append(T / 200 / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum()))
    E = np.array(E)
    assert abs(Ts[np.argmin(E)] - ch.T) <= (Ts[1] - Ts[0]) / 2 + 1e-12
    # linear interpolation of the convex E(T) on a 10 ms grid (Simpson's own error is ~1e-9): 1e-3
    assert ch.effort == pytest.approx(np.interp(ch.T, Ts, E), rel=1e-3)
    assert ch.at_bound == (not (params.T_min < ch.T_unconstrained < params.T_max))


# ------------------------------------------------------------------ the preparation posture
def _prep():
    return load("trajectory")


def test_preparation_posture_is_a_racket_drop_by_fk(model, params):
    q = params.q_initial
    p = forward_kinematics(model, q).points()
    assert p["head"][2] < p["wrist"][2] - 0.3          # racket head well below the hand
    assert p["head"][1] < p["shoulder"][1] - 0.2       # and behind the shoulder (y toward the net)
    assert p["wrist"][2] > p["shoulder"][2]            # hand above the shoulder (arm raised)
    assert np.rad2deg(q[6]) < 150                      # elbow angle flexed (180 = straight)
    assert 0.5 < p["head"][2] < p["shoulder"][2]       # head above the ground, below the shoulder
    qF = _q_final("flat")
    assert np.allclose(q[10:], qF[10:])                # grip angles equal the final ones (frozen)


def test_preparation_posture_keeps_its_documented_margins(model, params):
    """The design margins of data/trajectory.toml [preparation.design] hold by FK (rounding to whole
    degrees may cost at most 5 mm; the margins are 0.1 m beyond the checks above)."""
    d, q = _prep(), params.q_initial
    p = forward_kinematics(model, q).points()
    tol = 0.005  # m, rounding of the derived angles to whole degrees
    assert p["wrist"][2] - p["head"][2] > d.number("preparation.design.head_below_wrist", "m") - tol
    assert p["shoulder"][1] - p["head"][1] > d.number("preparation.design.head_behind_shoulder", "m") - tol
    assert p["wrist"][2] - p["shoulder"][2] > d.number("preparation.design.wrist_above_shoulder", "m") - tol
    assert np.rad2deg(q[6]) <= d.number("preparation.design.elbow_max", "deg")


def test_preparation_posture_lies_within_the_ik_joint_limits(params):
    """Every angle of theta^I inside the literature ranges of motion the IK uses (data/ik.toml, the
    convention of the default chain), by at least the documented margin."""
    conv = load("kinematics").string("default.convention")
    lim = load("ik")
    lo = lim.array(f"limits.{conv}.lower", "deg", (12,))
    hi = lim.array(f"limits.{conv}.upper", "deg", (12,))
    q = np.rad2deg(params.q_initial)
    margin = _prep().number("preparation.design.limit_margin", "deg", 0.0, 30.0)
    assert np.all(q >= lo + margin - 1e-9), (q - lo).round(1)
    assert np.all(q <= hi - margin + 1e-9), (hi - q).round(1)
    # the two wrist angles the old posture broke: radial deviation <= 20, extension <= 70 (AAOS)
    assert -70.0 <= q[8] and q[9] <= 20.0


def test_preparation_posture_is_the_concatenation_of_its_documented_parts(params):
    d = _prep()
    parts = [d.array(f"preparation.{k}", "deg", (n,)) for k, n in
             (("torso", 3), ("clavicle", 2), ("arm", 3), ("wrist", 2), ("grip", 2))]
    assert np.array_equal(np.concatenate(parts), d.array("preparation.q_initial", "deg", (12,)))
    assert np.allclose(np.deg2rad(np.concatenate(parts)), params.q_initial, rtol=0, atol=1e-15)


def test_preparation_wrist_is_near_the_impact_wrists(params):
    """Sec. 5: theta_9, theta_10 'remain almost unchanged from the preparation phase up to the instant
    of ball impact'. Our racket drop needs some wrist extension, so not 'almost unchanged', but within
    the spread of the paper's own impact wrists (Table 1): theta_9 in [-60, -40], |theta_10 - Table 1|
    no larger than Table 1's own spread (25 deg)."""
    q = np.rad2deg(params.q_initial)
    t9 = [np.rad2deg(_q_final(s)[8]) for s in SERVES]
    t10 = [np.rad2deg(_q_final(s)[9]) for s in SERVES]
    assert min(t9) - 1e-9 <= q[8] <= max(t9) + 1e-9
    assert max(abs(q[9] - x) for x in t10) <= max(t10) - min(t10)


def test_torso_signs_by_fk(model, params):
    """The trunk angles do what data/trajectory.toml says: theta_1 > 0 lowers the dominant (+x) shoulder
    relative to the sternal notch, theta_2 > 0 tilts the torso top away from the net (-y), theta_3 < 0
    turns the dominant shoulder away from the net (-y), each alone from the zero posture."""
    def pts(i, deg):
        q = np.zeros(12)
        q[i] = np.deg2rad(deg)
        return forward_kinematics(model, q).points()
    p = pts(0, 10.0)
    assert p["shoulder"][2] < p["sternum"][2] - 1e-3
    p = pts(1, 10.0)
    assert p["sternum"][1] < -1e-3
    p = pts(2, -10.0)
    assert p["shoulder"][1] < -1e-3
    assert np.rad2deg(params.q_initial[0]) > 0 and np.rad2deg(params.q_initial[1]) > 0
    assert np.rad2deg(params.q_initial[2]) < 0


# ------------------------------------------------------------------ bad inputs
def _flat_problem(model, params):
    qF = _q_final("flat")
    return head_jacobian(model, forward_kinematics(model, qF)), qF - params.q_initial, _v_target("flat")


@pytest.mark.parametrize("T", [0.0, -0.1, np.nan, np.inf])
def test_bad_T_is_an_input_error(model, params, T):
    J, d, v = _flat_problem(model, params)
    match = "T must be finite" if not np.isfinite(T) else r"T = .* s is outside the allowed range \(0.0, inf\] s"
    with pytest.raises(InputError, match=match):
        solve_kkt(J, d, v, T, free=params.free)


@pytest.mark.parametrize("bad", [[np.nan, 30.0, 0.0], [0.0, np.inf, 0.0]])
def test_non_finite_target_is_an_input_error(model, params, bad):
    J, d, v = _flat_problem(model, params)
    for f in (solve_kkt, solve_kkt_osqp):
        with pytest.raises(InputError, match="v_target must be finite"):
            f(J, d, bad, 0.3, free=params.free)


def test_rank_deficient_jacobian_is_a_solver_error(model, params):
    J, d, v = _flat_problem(model, params)
    J2 = J.copy()
    J2[2] = 0.7 * J2[0] - 0.2 * J2[1]       # the head cannot move off a plane: rank 2
    for f in (solve_kkt, solve_kkt_osqp):
        with pytest.raises(SolverError, match="rank 2 < 3"):
            f(J2, d, v, 0.3, free=params.free)
    # a real posture with only two free joints: the head moves in a 2-D set of directions
    free = np.zeros(12, bool)
    free[[2, 6]] = True
    d2 = np.where(free, d, 0.0)
    with pytest.raises(SolverError, match="rank 2 < 3"):
        solve_kkt(J, d2, v, 0.3, free=free)


def test_moving_a_frozen_grip_joint_is_an_input_error(model, params):
    qF = _q_final("flat").copy()
    qF[10] += np.deg2rad(5.0)
    with pytest.raises(InputError, match="frozen"):
        plan_swing(model, params.q_initial, qF, _v_target("flat"), 0.3, params)


def test_osqp_non_optimal_status_is_a_solver_error(model, params):
    J, d, v = _flat_problem(model, params)
    with pytest.warns(UserWarning), pytest.raises(SolverError, match="OSQP status"):
        solve_kkt_osqp(J, d, v, 0.3, free=params.free, eps_abs=1e-14, eps_rel=1e-14, max_iter=1)


def test_evaluate_outside_the_margin_is_an_input_error(swings):
    tr = swings["flat"]
    evaluate(tr, [-tr.extrapolation, tr.T + tr.extrapolation])
    with pytest.raises(InputError, match="t must lie in"):
        evaluate(tr, [tr.T + 2 * tr.extrapolation])


def test_snapshots_velocity_is_the_head_path_derivative(model, swings):
    """v_head at each snapshot = central difference of the FK head position along the swing; at s = 1
    it is the impact target."""
    tr = swings["flat"]
    s = np.array([0.0, 0.5, 1.0])
    sn = snapshots(model, tr, s)
    np.testing.assert_allclose(sn.q, evaluate(tr, s * tr.T)[0], rtol=0, atol=1e-15)
    h = 1e-6  # s: truncation h^2 |d3r/dt3| ~ 1e-9, rounding eps |r| / h ~ 1e-9 m/s
    rp = forward_kinematics(model, evaluate(tr, s * tr.T + h)[0]).r_head_W
    rm = forward_kinematics(model, evaluate(tr, s * tr.T - h)[0]).r_head_W
    np.testing.assert_allclose(sn.v_head, (rp - rm) / (2 * h), rtol=0, atol=1e-7)
    np.testing.assert_allclose(sn.v_head[-1], tr.v_target, rtol=0, atol=1e-9)  # the KKT residual


def test_minimum_norm_structure_c1_equals_twice_c2(model, swings):
    """x = -A^T lambda / 2 with A = -(1/T)[2J_f, J_f] gives c1 = J_f^T lambda / T = 2 c2 on every free
    joint (closed form of the paper's objective); OSQP's solution has the same structure."""
    for tr in swings.values():
        for sol in (tr.kkt, tr.osqp):
            f = tr.free
            assert np.allclose(sol.c1[f], 2 * sol.c2[f], rtol=0, atol=1e-9 * np.abs(sol.c1).max())
        J = head_jacobian(model, forward_kinematics(model, tr.q_F))
        assert np.allclose(tr.c1[tr.free], (J[:, tr.free].T @ tr.kkt.multipliers) / tr.T, atol=1e-12)


@pytest.mark.parametrize("override, match", [
    (dict(T_min=0.3, T_max=0.2), "T_max"),
    (dict(T_min=0.0), "T_min"),
    (dict(rule="fastest"), "rule must be one of"),
    (dict(q_initial=np.zeros(11)), "q_initial"),
    (dict(extrapolation=-0.01), "extrapolation"),
])
def test_bad_parameters_are_input_errors(override, match):
    with pytest.raises(InputError, match=match):
        TrajectoryParams.from_data(**override)


# ------------------------------------------------------------------ other cubics on the same boundary conditions
def _alt_problem(model, params, serve):
    qF, v = _q_final(serve), _v_target(serve)
    J = head_jacobian(model, forward_kinematics(model, qF))
    return qF, v, J, qF - params.q_initial


@pytest.mark.parametrize("serve", SERVES)
def test_alternative_cubics_meet_the_boundary_conditions_by_finite_differences(model, params, serve):
    """Each alternative ends at theta^F with J qd(T) = v (the head velocity by central differences of
    the forward kinematics, no Jacobian) and meets its own extra condition (qd(0) = 0 or qdd(T) = 0,
    by differences of the sampled polynomial)."""
    from servelib.trajectory import ALTERNATIVE_CUBICS, alternative_cubics, evaluate_cubic

    qF, v, J, d = _alt_problem(model, params, serve)
    T, h = 0.3, 1e-6
    alts = alternative_cubics(J, d, v, T, free=params.free)
    assert tuple(alts) == ALTERNATIVE_CUBICS
    for name, (c1, c2, c3) in alts.items():
        q, qd, qdd = evaluate_cubic(params.q_initial, c1, c2, c3, T, [0.0, T])
        assert np.abs(q[1] - qF).max() < 1e-12, name
        assert np.all(c1[~params.free] == 0) and np.all(c3[~params.free] == 0), name
        qm, qp = evaluate_cubic(params.q_initial, c1, c2, c3, T, [T - h, T + h])[0]
        v_fd = (forward_kinematics(model, qp).r_head_W - forward_kinematics(model, qm).r_head_W) / (2 * h)
        assert np.linalg.norm(v_fd - v) < 1e-6 * np.linalg.norm(v), name
        qd_fd = (qp - qm) / (2 * h)
        assert np.abs(qd_fd - qd[1]).max() < 1e-6 * max(1.0, np.abs(qd).max()), name
        if name == "from_rest":
            q0 = evaluate_cubic(params.q_initial, c1, c2, c3, T, [-h, h])[0]
            assert np.abs((q0[1] - q0[0]) / (2 * h)).max() < 1e-6, name
        if name == "zero_end_acceleration":
            qdp, qdm = evaluate_cubic(params.q_initial, c1, c2, c3, T, [T + h, T - h])[1]
            assert np.abs((qdp - qdm) / (2 * h)).max() < 1e-4, name


def test_minimum_acceleration_cubic_matches_cvxpy_on_a_quadrature_of_the_acceleration(model, params):
    """The 'minimum_acceleration' cubic against cvxpy/OSQP on a formulation written independently:
    unknowns (c1, c2, c3) on the free joints, the cost sum int_0^1 (theta'')^2 ds by 2-point
    Gauss-Legendre quadrature (exact for the square of a linear function), and the constraints
    c1 + c2 + c3 = d (Eq. 24), J_f (c1 + 2 c2 + 3 c3) / T = v (Eq. 25). Its cost is also below every
    other cubic's on the same boundary conditions, the paper's KKT cubic included."""
    import cvxpy as cp

    from servelib.trajectory import acceleration_cost, alternative_cubics

    qF, v, J, d = _alt_problem(model, params, "flat")
    T, f = 0.3, params.free
    alts = alternative_cubics(J, d, v, T, free=f)
    n = int(f.sum())
    c = cp.Variable((3, n))
    xs, ws = np.polynomial.legendre.leggauss(2)
    s, w = 0.5 * (xs + 1.0), 0.5 * ws
    cost = sum(wk * cp.sum_squares(2 * c[1] + 6 * sk * c[2]) for sk, wk in zip(s, w))
    cons = [c[0] + c[1] + c[2] == d[f], J[:, f] @ (c[0] + 2 * c[1] + 3 * c[2]) / T == v]
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.OSQP, eps_abs=1e-10, eps_rel=1e-10, max_iter=200_000, polishing=True)
    assert prob.status == cp.OPTIMAL
    ours = np.array([x[f] for x in alts["minimum_acceleration"]])
    assert np.abs(ours - c.value).max() < 1e-6 * np.abs(ours).max()
    assert acceleration_cost(ours[1], ours[2]) == pytest.approx(prob.value, rel=1e-7)
    kkt = solve_kkt(J, d, v, T, free=f)
    others = [acceleration_cost(c2, c3) for name, (_, c2, c3) in alts.items() if name != "minimum_acceleration"]
    assert acceleration_cost(ours[1], ours[2]) < min(others + [acceleration_cost(kkt.c2, kkt.c3)])


def test_impact_rates_with_a_metric_match_the_scaled_pseudo_inverse(model, params):
    """min qd.W qd s.t. J qd = v: identity -> numpy's pinv(J_f) v; diagonal W -> W^-1/2 pinv(J_f W^-1/2) v
    (the change of variables u = W^1/2 qd); a general SPD W satisfies the optimality condition
    W qd = J^T lambda on the free joints."""
    from servelib.trajectory import impact_rates

    _, v, J, _ = _alt_problem(model, params, "slice")
    f = params.free
    r = impact_rates(J, v, f)
    assert np.abs(r[f] - np.linalg.pinv(J[:, f]) @ v).max() < 1e-10 * np.abs(r).max()
    assert np.all(r[~f] == 0)
    w = np.linspace(0.5, 40.0, 12)
    rd = impact_rates(J, v, f, np.diag(w))
    Ws = 1.0 / np.sqrt(w[f])
    assert np.abs(rd[f] - Ws * (np.linalg.pinv(J[:, f] * Ws) @ v)).max() < 1e-10 * np.abs(rd).max()
    rng = np.random.default_rng(3)
    B = rng.normal(size=(12, 12))
    W = B @ B.T + 12 * np.eye(12)
    rw = impact_rates(J, v, f, W)
    assert np.linalg.norm(J @ rw - v) < 1e-10 * np.linalg.norm(v)
    lam = np.linalg.lstsq(J[:, f].T, W[np.ix_(f, f)] @ rw[f], rcond=None)[0]
    assert np.abs(J[:, f].T @ lam - W[np.ix_(f, f)] @ rw[f]).max() < 1e-9 * np.abs(W @ rw).max()
    with pytest.raises(InputError, match="metric"):
        impact_rates(J, v, f, -np.eye(12))


@pytest.mark.parametrize("joint", [11, 12])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_frozen_joint_moved_either_way_is_an_input_error(model, params, joint, sign):
    """A frozen grip joint moved up or down by more than FROZEN_ATOL = 1e-9 rad (here 2e-9 rad and
    5 deg) is rejected naming it, by plan_swing and by solve_kkt; 0.5e-9 rad is accepted."""
    from servelib.trajectory import FROZEN_ATOL, solve_kkt

    assert not params.free[joint - 1] and FROZEN_ATOL == 1e-9
    qI, v = params.q_initial, _v_target("flat")
    J, d, _ = _flat_problem(model, params)
    for step in (2e-9, np.deg2rad(5.0)):
        qF = _q_final("flat").copy()
        qF[joint - 1] = qI[joint - 1] + sign * step
        with pytest.raises(InputError, match=rf"frozen \(grip\) joints theta\[{joint}\]"):
            plan_swing(model, qI, qF, v, 0.3, params)
        dd = d.copy()
        dd[joint - 1] = sign * step
        with pytest.raises(InputError, match=rf"frozen joints; theta\[{joint}\] move by"):
            solve_kkt(J, dd, v, 0.3, free=params.free)
    qF = _q_final("flat").copy()
    qF[joint - 1] = qI[joint - 1] + sign * 0.5e-9
    assert plan_swing(model, qI, qF, v, 0.3, params).kkt.residual < 1e-9
    dd = d.copy()
    dd[joint - 1] = sign * 0.5e-9
    solve_kkt(J, dd, v, 0.3, free=params.free)


def test_problem_shapes_rank_and_default_mask(model, params):
    """v_target of the wrong shape and q of the wrong shape are InputErrors; J = 0 has rank 0; with
    no mask, theta11 and theta12 are frozen (the same solution as the data file's mask)."""
    from servelib.trajectory import DEFAULT_FROZEN

    J, d, v = _flat_problem(model, params)
    with pytest.raises(InputError, match="v_target must have shape"):
        solve_kkt(J, d, v[:2], 0.3, free=params.free)
    with pytest.raises(SolverError, match="rank 0 < 3"):
        solve_kkt(np.zeros((3, 12)), d, v, 0.3, free=params.free)
    with pytest.raises(InputError, match=r"q_initial and q_final must have shape \(12,\)"):
        plan_swing(model, np.stack([params.q_initial] * 2), np.stack([_q_final("flat")] * 2), v, 0.3, params)
    assert tuple(DEFAULT_FROZEN) == (11, 12) and list(np.flatnonzero(~params.free) + 1) == [11, 12]
    a, b = solve_kkt(J, d, v, 0.3), solve_kkt(J, d, v, 0.3, free=params.free)
    np.testing.assert_array_equal(a.x, b.x)
    assert np.all(a.c1[10:] == 0) and np.all(a.c2[10:] == 0)


def test_acceleration_cost_is_the_integral_of_the_squared_acceleration():
    """int_0^1 |d^2q/ds^2|^2 ds of q = c2 s^2 + c3 s^3 (Gauss-Legendre, exact for the quartic)."""
    from servelib.trajectory import acceleration_cost

    rng = np.random.default_rng(3)
    c2, c3 = rng.normal(size=12), rng.normal(size=12)
    x, w = np.polynomial.legendre.leggauss(4)
    s = 0.5 * (x + 1)
    acc = 2 * c2[None, :] + 6 * c3[None, :] * s[:, None]
    assert acceleration_cost(c2, c3) == pytest.approx(0.5 * np.sum(w[:, None] * acc**2), rel=1e-12)


def test_sweep_condition_numbers_and_peak_speeds(model, params):
    """TSweep.cond is the KKT matrix's 2-norm condition number; peak joint speeds are the maxima of
    |dq/dt| over a fine grid, without warnings for joints with c3 = 0 (the frozen ones)."""
    import warnings

    qF, v = _q_final("flat"), _v_target("flat")
    sw = sweep_T(model, params.q_initial, qF, v, [0.25, 0.4], free=params.free)
    J, d, _ = _flat_problem(model, params)
    for T, c in zip(sw.T, sw.cond):
        K = kkt_system(J[:, params.free], d[params.free], v, T)[2]
        assert c == pytest.approx(np.linalg.cond(K), rel=1e-9)
    tr = plan_swing(model, params.q_initial, qF, v, 0.3, params)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        peak = peak_joint_speeds(tr)
    t = np.linspace(0, tr.T, 20001)
    np.testing.assert_allclose(peak, np.max(np.abs(evaluate(tr, t)[1]), axis=0), rtol=1e-6, atol=1e-12)


@pytest.mark.parametrize("field", ["osqp_eps_abs", "osqp_eps_rel"])
def test_osqp_tolerances_must_be_positive(params, field):
    from dataclasses import replace

    for bad in (0.0, -1e-9):
        with pytest.raises(InputError, match=rf"^{field} = "):
            replace(params, **{field: bad})
    assert getattr(replace(params, **{field: 1e-12}), field) == 1e-12


@pytest.mark.parametrize("key,good,bad", [("swing_time.sweep_max", "5.0", "5.5"), ("joints.frozen", "[11, 12]", "[0, 12]"),
                                          ("swing_time.sweep_n", "10000", "10001")])
def test_data_file_ranges(data_copy, key, good, bad):
    import re

    from servelib.errors import DataFileError

    table, k = key.split(".")
    path = data_copy / "trajectory.toml"
    text = path.read_text()
    pat = re.compile(rf"(?ms)(^\[{table}\].*?^{k} = \{{ value = )(\[[^\]]*\]|[^,]+)")
    assert pat.search(text), key
    path.write_text(pat.sub(rf"\g<1>{good}", text))
    TrajectoryParams.from_data()
    path.write_text(pat.sub(rf"\g<1>{bad}", text))
    with pytest.raises(DataFileError, match=re.escape(key)):
        TrajectoryParams.from_data()


def test_choose_T_on_a_single_point_interval(model, params):
    """T_min = T_max: T is that value and the effort is the sweep's kinetic effort there."""
    from dataclasses import replace

    p = replace(params, T_min=0.3, T_max=0.3)
    qF, v = _q_final("flat"), _v_target("flat")
    c = choose_T(model, p.q_initial, qF, v, p)
    assert c.T == 0.3
    sw = sweep_T(model, p.q_initial, qF, v, [0.3], free=p.free)
    assert c.effort == pytest.approx(float(sw.effort[0]), rel=1e-9)


def test_physiology_peak_speed_range_in_the_data_file(data_copy):
    """The measured peak speeds (data/literature.toml [fleisig2003.peak_speed.<group>]) are read with their
    range: 1e5 deg/s is accepted, 2e5 deg/s is a DataFileError naming the key."""
    import re

    from servelib.errors import DataFileError

    path = data_copy / "literature.toml"
    text = path.read_text()
    pat = re.compile(r"(?ms)(^\[fleisig2003\.peak_speed\.pooled\]\s*\n\s*(\w+) = \{ value = )[^,]+")
    m = pat.search(text)
    assert m
    path.write_text(pat.sub(r"\g<1>100000.0", text, count=1))
    TrajectoryParams.from_data()
    path.write_text(pat.sub(r"\g<1>200000.0", text, count=1))
    with pytest.raises(DataFileError, match=f"fleisig2003.peak_speed.pooled.{m.group(2)}"):
        TrajectoryParams.from_data()


def test_measured_peak_speeds_by_sex_against_the_data_file(data_copy):
    """Fleisig et al. 2003 give shoulder internal rotation by sex (2420 / 1370 deg/s) and the other
    speeds for the pooled group: a woman's physiology holds the women's IR and the pooled rest, a
    man's the men's IR, read here from the file with tomllib; each value is labelled with its group."""
    import tomllib

    raw = tomllib.loads((data_copy / "literature.toml").read_text())["fleisig2003"]["peak_speed"]
    for sex, group in (("male", "men"), ("female", "women")):
        p = TrajectoryParams.from_data(sex=sex)
        assert p.sex == sex
        for name, (ref, _) in p.physiology.items():
            want = raw[group][name] if name in raw[group] else raw["pooled"][name]
            assert np.rad2deg(ref) == pytest.approx(want["value"], rel=1e-12)
            assert p.physiology_group[name] == want["group"]
    assert raw["men"]["shoulder_internal_rotation"]["value"] == 2420.0
    assert raw["women"]["shoulder_internal_rotation"]["value"] == 1370.0
    with pytest.raises(InputError, match="sex must be one of"):
        TrajectoryParams.from_data(sex="other")
