"""The library's batched solvers (a leading axis of N problems, N = 1 for one serve) against
independent references: the cubic and quintic KKT solves against the minimum-norm closed form and
the optimality conditions, at N = 1 and N > 1 with broadcast inputs."""

import numpy as np
import pytest

from servelib import trajectory
from servelib.laws.min_jerk import H_JERK, quintic_kkt

FREE = np.array([True] * 10 + [False] * 2)


def _problems(n, seed=0):
    rng = np.random.default_rng(seed)
    J = rng.normal(0.0, 0.5, (n, 3, 12))
    d = np.where(FREE, rng.normal(0.0, 0.8, (n, 12)), 0.0)
    v = rng.normal(0.0, 20.0, (n, 3))
    T = 0.2 + 0.3 * rng.random(n)
    return J, d, v, T


def _min_norm_cubic(J, d, v, T):
    """``x = A^+ b`` of ``A = -(1/T) [2 J_f, J_f]``, ``b = v - (3/T) J_f d_f``: the minimum of
    ``|c1_f|^2 + |c2_f|^2`` on ``A x = b`` by the pseudo-inverse (no KKT matrix)."""
    Jf = J[:, FREE]
    A = -np.hstack([2.0 * Jf, Jf]) / T
    b = v - 3.0 * Jf @ d[FREE] / T
    return np.linalg.pinv(A) @ b


@pytest.mark.parametrize("n", [1, 7])
def test_cubic_kkt_is_the_minimum_norm_solution(n):
    J, d, v, T = _problems(n)
    c1, c2, c3, lam, x, K = trajectory.kkt_coefficients(J, d, v, T, FREE)
    assert c1.shape == (n, 12) and lam.shape == (n, 3) and K.shape == (n, 23, 23)
    for i in range(n):
        ref = _min_norm_cubic(J[i], d[i], v[i], T[i])
        assert np.max(np.abs(x[i] - ref)) <= 1e-10 * max(1.0, np.max(np.abs(ref)))
        # the polynomial reaches the final posture and the impact velocity (Eq. 22, 25)
        assert np.allclose(c1[i] + c2[i] + c3[i], d[i], atol=1e-12)
        qd_T = (c1[i] + 2.0 * c2[i] + 3.0 * c3[i]) / T[i]
        assert np.allclose(J[i] @ qd_T, v[i], atol=1e-9)
        assert np.all(c1[i][~FREE] == 0.0) and np.all(c3[i][~FREE] == 0.0)


def test_cubic_kkt_broadcasts_one_problem_over_a_grid_of_T():
    """One J, delta, v and three durations: each row is the per-serve solve at that T."""
    J, d, v, _ = _problems(1, seed=1)
    Ts = np.array([0.22, 0.3, 0.41])
    c1, c2, c3, *_ = trajectory.kkt_coefficients(J[0], d[0], v[0], Ts, FREE)
    assert c1.shape == (3, 12)
    for k, T in enumerate(Ts):
        one = trajectory.solve_kkt(J[0], d[0], v[0], T, free=FREE)
        assert np.max(np.abs(c2[k] - one.c2)) <= 1e-12 * max(1.0, np.max(np.abs(one.c2)))
        ref = _min_norm_cubic(J[0], d[0], v[0], T)
        assert np.max(np.abs(np.concatenate([c1[k][FREE], c2[k][FREE]]) - ref)) <= 1e-10 * np.max(np.abs(ref))


def _quintic_constraints(d, T, J, v):
    """Rows of ``A b = r`` for ``b = (b3, b4, b5)`` per joint: end posture, zero end acceleration,
    impact velocity (written out here from q(s) = b3 s^3 + b4 s^4 + b5 s^5)."""
    nf, m = d.size, J.shape[0]
    A, r = [], []
    for j in range(nf):
        for coef, rhs in (((1.0, 1.0, 1.0), d[j]), ((6.0, 12.0, 20.0), 0.0)):
            row = np.zeros(3 * nf)
            row[3 * j:3 * j + 3] = coef
            A.append(row)
            r.append(rhs)
    for i in range(m):
        A.append(np.concatenate([J[i, j] * np.array([3.0, 4.0, 5.0]) / T for j in range(nf)]))
        r.append(v[i])
    return np.array(A), np.array(r)


@pytest.mark.parametrize("n", [1, 6])
def test_quintic_kkt_is_feasible_and_optimal(n):
    """The constraints hold and the cost gradient 2 H b lies in the row space of the constraints
    (the first-order optimality of the equality-constrained QP, checked by least squares); the cost
    is the quadrature of |q'''|^2 of the returned quintic."""
    J, d, v, T = _problems(n, seed=2)
    idx = np.flatnonzero(FREE)
    b, nu, cost = quintic_kkt(d[:, idx], T, J[:, :, idx], v)
    assert b.shape == (n, 10, 3) and nu.shape == (n, 3) and cost.shape == (n,)
    s, w = np.polynomial.legendre.leggauss(8)
    s, w = 0.5 * (s + 1.0), 0.5 * w
    for i in range(n):
        A, r = _quintic_constraints(d[i, idx], T[i], J[i][:, idx], v[i])
        x = b[i].reshape(-1)
        assert np.max(np.abs(A @ x - r)) <= 1e-9 * max(1.0, np.max(np.abs(r)))
        g = 2.0 * np.kron(np.eye(10), H_JERK) @ x
        mult, *_ = np.linalg.lstsq(A.T, g, rcond=None)
        assert np.max(np.abs(A.T @ mult - g)) <= 1e-8 * np.max(np.abs(g))
        jerk = (6.0 * b[i][:, 0, None] + 24.0 * b[i][:, 1, None] * s + 60.0 * b[i][:, 2, None] * s**2) / T[i] ** 3
        assert cost[i] == pytest.approx(T[i] * np.sum(w * np.sum(jerk**2, axis=0)), rel=1e-12)


def test_quintic_kkt_one_problem_and_a_grid_of_T():
    """The scalar call returns a float cost; a grid of T on one problem equals the scalar calls."""
    J, d, v, _ = _problems(1, seed=3)
    idx = np.flatnonzero(FREE)
    Ts = np.array([0.25, 0.35])
    b, nu, cost = quintic_kkt(d[0, idx], Ts, J[0][:, idx], v[0])
    for k, T in enumerate(Ts):
        b1, nu1, c1 = quintic_kkt(d[0, idx], T, J[0][:, idx], v[0])
        assert isinstance(c1, float)
        assert np.max(np.abs(b[k] - b1)) <= 1e-12 * np.max(np.abs(b1))
        assert cost[k] == pytest.approx(c1, rel=1e-12)


def test_quintic_kkt_rank_deficient_jacobian_raises():
    J, d, v, T = _problems(2, seed=4)
    idx = np.flatnonzero(FREE)
    J[1, 2] = 2.0 * J[1, 0]
    with pytest.raises(ValueError, match="rank"):
        quintic_kkt(d[:, idx], T, J[:, :, idx], v)


# ---- ball flight and aim ---------------------------------------------------------------------------
def _launches(n, seed=5):
    rng = np.random.default_rng(seed)
    r0 = np.column_stack([0.2 + 0.2 * rng.random(n), 0.3 * rng.random(n), 2.7 + 0.3 * rng.random(n)])
    v0 = np.column_stack([rng.normal(0.0, 1.5, n), 40.0 + 15.0 * rng.random(n), -4.0 + 3.0 * rng.random(n)])
    w0 = np.column_stack([-300.0 * rng.random(n), rng.normal(0.0, 50.0, n), rng.normal(0.0, 150.0, n)])
    return r0, v0, w0


@pytest.mark.parametrize("n", [1, 5])
def test_fly_batch_lands_where_the_reference_lands(n):
    """N fast flights at once, each with its own drag coefficient, against scipy's DOP853
    (``fly(method="reference")``, rtol 1e-10) of each ball; the RK4 + Hermite bound of
    tests/test_aero.py (20 um, 2 um on the net clearance)."""
    import dataclasses

    from servelib.aero import AeroParams, fly, fly_batch
    from servelib.court import CourtParams

    a, court = AeroParams.from_data(), CourtParams.from_data()
    r0, v0, w0 = _launches(n)
    cd0 = a.cd0 * np.linspace(0.9, 1.1, n)
    fb = fly_batch(r0, v0, w0, "robinson2018", aero=dataclasses.replace(a, cd0=cd0))
    assert fb.landed.all() and fb.landing_point.shape == (n, 3)
    for i in range(n):
        ref = fly(r0[i], v0[i], w0[i], "robinson2018", aero=dataclasses.replace(a, cd0=float(cd0[i])))
        assert np.linalg.norm(fb.landing_point[i] - ref.landing_point) < 2e-5
        assert np.linalg.norm(fb.bounce_point[i] - ref.bounce_point) < 2e-5
        assert fb.landing_time[i] == pytest.approx(ref.landing_time, abs=2e-7)
        net = fb.net(i, court, ref.ball_radius)
        assert (net is None) == (ref.net is None)
        if net is not None:
            assert net.clearance == pytest.approx(ref.net.clearance, abs=2e-6)


def test_fly_batch_vacuum_is_the_parabola_and_broadcasts_one_launch():
    """In vacuum RK4 and the cubic Hermite are exact: the landing of one launch velocity and spin
    broadcast over three heights is the closed form x0 + v t, z0 + v_z t - g t^2 / 2 = 0."""
    from servelib.aero import BallParams, fly_batch

    g = BallParams.from_data().g
    r0 = np.array([[0.5, 0.0, 2.6], [0.5, 0.0, 2.8], [0.5, 0.0, 3.0]])
    v0, w0 = np.array([1.0, 45.0, -3.0]), np.array([0.0, 0.0, 50.0])
    fb = fly_batch(r0, v0, w0, "vacuum")
    t = (v0[2] + np.sqrt(v0[2] ** 2 + 2.0 * g * r0[:, 2])) / g
    assert np.allclose(fb.landing_time, t, rtol=0, atol=1e-12)
    assert np.allclose(fb.landing_point[:, :2], r0[:, :2] + t[:, None] * v0[:2], rtol=0, atol=1e-10)


def test_fly_batch_flags_a_ball_that_does_not_land():
    """A ball that cannot land within integrator.t_max is flagged, the others are flown; the scalar
    fly raises for it."""
    import dataclasses

    from servelib.aero import AeroParams, fly, fly_batch
    from servelib.errors import SolverError

    a = AeroParams.from_data()
    r0, v0, w0 = _launches(2)
    v0[1] = [0.0, 5.0, 40.0]  # almost straight up: far longer than t_max below
    short = dataclasses.replace(a, t_max=2.5)
    fb = fly_batch(r0, v0, w0, "robinson2018", aero=short)
    assert fb.landed.tolist() == [True, False]
    assert np.isnan(fb.landing_point[1]).all()
    with pytest.raises(SolverError, match="t_max"):
        fly(r0[1], v0[1], w0[1], "robinson2018", aero=short, method="fast")


@pytest.mark.parametrize("n", [1, 4])
def test_solve_aim_batch_lands_on_the_target_by_the_reference(n):
    """Each batched aim, flown by DOP853, lands on the target within the aim tolerance plus the
    fast path's error (3.5 um, tests/test_aero.py), and agrees with the scalar solve_aim."""
    import dataclasses

    from servelib.aero import AeroParams, fly, solve_aim, solve_aim_batch

    a = AeroParams.from_data()
    r0, _, w0 = _launches(n, seed=6)
    aim = np.array([-0.4, 17.5])
    cd0 = a.cd0 * np.linspace(0.95, 1.05, n)
    v, miss, conv = solve_aim_batch(r0, 50.0, w0, aim, "robinson2018", aero=dataclasses.replace(a, cd0=cd0))
    assert conv.all() and np.all(miss <= a.aim_tolerance)
    for i in range(n):
        ai = dataclasses.replace(a, cd0=float(cd0[i]))
        ref = fly(r0[i], v[i], w0[i], "robinson2018", aero=ai)
        assert np.linalg.norm(ref.landing_point[:2] - aim) < a.aim_tolerance + 3.5e-6
        one = solve_aim(r0[i], 50.0, w0[i], aim, "robinson2018", aero=ai)
        assert np.linalg.norm(one.launch_velocity - v[i]) < 1e-5


# ---- impact-posture IK ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ik_case():
    """The chain, the IK inputs and the flat serve's impact posture by the per-serve solver."""
    from servelib import ik
    from servelib.kinematics import ChainModel, forward_kinematics

    model = ChainModel.from_data()
    p = ik.IKParams.from_data()
    q = np.clip(p.q_ref + np.deg2rad([5, -8, 20, 10, -15, 30, 40, 10, 5, 3, 0, 0]), p.lower, p.upper)
    s = forward_kinematics(model, q)
    nominal = ik.solve_impact_posture(model, s.r_head_W, s.n_rkt_W, p)
    return model, p, nominal


def _targets(nominal, n, seed):
    """``n`` targets near the nominal one: the head moved by up to 3 cm, the normal tilted ~2 deg."""
    rng = np.random.default_rng(seed)
    r = nominal.r_target_B + rng.uniform(-0.03, 0.03, (n, 3))
    nt = nominal.n_target_W + rng.normal(0.0, 0.03, (n, 3))
    return r, nt / np.linalg.norm(nt, axis=1, keepdims=True)


@pytest.mark.parametrize("n", [1, 5])
def test_batched_ik_finds_the_multistart_slsqp_posture(ik_case, n):
    """Newton from one posture broadcast to N targets (and the sample's weights) reaches the posture
    the per-serve multistart SLSQP + KKT polish finds from its own starts, within 1e-8 rad."""
    import dataclasses

    from servelib import ik

    model, p, nominal = ik_case
    r, nt = _targets(nominal, n, seed=n)
    W = np.broadcast_to(p.weights, (n, 12)).copy()
    W[:, :3] *= np.linspace(0.5, 2.0, n)[:, None]
    out = ik.solve_impact_postures(model, r, nt, p, nominal.q, nominal.hip_height, weights=W, fallback=False)
    assert out.converged.all() and not out.fallback.any()
    assert np.all(out.position_error <= p.tol_position) and np.all(out.normal_error <= p.tol_normal)
    for i in range(n):
        ref = ik.solve_impact_posture(model, r[i], nt[i], dataclasses.replace(p, weights=W[i]))
        assert np.max(np.abs(out.q[i] - ref.q)) < 1e-8
        assert abs(out.hip_height[i] - ref.hip_height) < 1e-8


def test_batched_ik_falls_back_to_slsqp(ik_case, monkeypatch):
    """With no Newton iteration allowed nothing converges: every posture is the per-serve solver's."""
    from servelib import ik

    model, p, nominal = ik_case
    r, nt = _targets(nominal, 2, seed=11)
    monkeypatch.setattr(ik, "NEWTON_MAX_ITERATIONS", 0)
    out = ik.solve_impact_postures(model, r, nt, p, nominal.q, nominal.hip_height)
    assert out.fallback.all() and not out.converged.any()
    for i in range(2):
        ref = ik.solve_impact_posture(model, r[i], nt[i], p)
        assert np.array_equal(out.q[i], ref.q)


def test_batched_ik_bad_targets_raise(ik_case):
    from servelib import ik

    model, p, nominal = ik_case
    with pytest.raises(ValueError, match="unit"):
        ik.solve_impact_postures(model, nominal.r_target_B[None], 2.0 * nominal.n_target_W[None], p,
                                 nominal.q, nominal.hip_height)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        ik.solve_impact_postures(model, nominal.r_target_B[None], np.ones((2, 3)) / np.sqrt(3), p,
                                 nominal.q, nominal.hip_height)


@pytest.mark.parametrize("law", ["paper", "min_jerk"])
def test_swing_values_are_consistent_with_finite_differences(law):
    """The batched polynomial evaluations (one swing and N with their own T): the rates and
    accelerations against central differences of the angles in t, and the end values."""
    from servelib.laws.min_jerk import quintic_values

    rng = np.random.default_rng(9)
    n = 3
    qI = rng.normal(0.0, 0.5, (n, 12))
    T = np.array([0.25, 0.3, 0.35])
    coeffs = rng.normal(0.0, 1.0, (n, 12, 3))

    def values(k, s):
        if law == "paper":
            return trajectory.cubic_values(qI[k], *np.moveaxis(coeffs[k], -1, 0), T[k], s)
        return quintic_values(qI[k], coeffs[k], T[k], s)

    s = np.linspace(0.1, 0.9, 5)
    q, qd, qdd = values(slice(None), s)
    assert q.shape == (n, 5, 12)
    h = 1e-5
    for k in range(n):
        qp, qdp, _ = values(k, s + h / T[k])
        qm, qdm, _ = values(k, s - h / T[k])
        assert np.max(np.abs((qp - qm) / (2 * h) - qd[k])) < 1e-6 * np.max(np.abs(qd[k]))
        assert np.max(np.abs((qdp - qdm) / (2 * h) - qdd[k])) < 1e-6 * np.max(np.abs(qdd[k]))
        q01 = values(k, np.array([0.0, 1.0]))[0]
        assert np.allclose(q01[0], qI[k], rtol=0, atol=1e-15)
        assert np.allclose(q01[1], qI[k] + coeffs[k].sum(axis=-1), rtol=0, atol=1e-12)
