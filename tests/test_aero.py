"""Ball flight and aim (Sec. 3) against closed forms, limits, energy balance and the paper's vectors."""

import math

import numpy as np
import pytest

from servelib import aero
from servelib.aero import (AeroParams, BallParams, ServeSpec, aerodynamic_acceleration, coefficients,
                           compare_with_paper, fit_gravity, fit_impact_point, fly, serve_launches, solve_aim,
                           vacuum_aim_angles)
from servelib.court import CourtParams, judge_serve
from servelib.errors import DataFileError, InputError, SolverError


@pytest.fixture(scope="module")
def P():
    return dict(ball=BallParams.from_data(), court=CourtParams.from_data(), aero=AeroParams.from_data())


@pytest.fixture(scope="module")
def specs():
    return {s: ServeSpec.from_data(s) for s in aero.SERVES}


@pytest.fixture(scope="module")
def comparison(P):
    return compare_with_paper(**P)


R0 = np.array([3.0, 0.0, 2.3])
V0 = np.array([-13.0, 50.0, -4.0])


def test_vacuum_flight_is_the_closed_form_parabola(P):
    g = P["ball"].g
    for method in ("reference", "fast"):
        f = fly(R0, V0, [50.0, -30.0, 200.0], "vacuum", method=method, **P)
        t = f.t[:, None]
        exact = R0 + V0 * t - 0.5 * g * t ** 2 * np.array([0, 0, 1.0])
        # DOP853 and RK4 are exact on a quadratic: rounding only (measured 2.5e-14 m); the events are
        # located by root finding on the same polynomial, to 1e-9 m / s
        assert np.max(np.abs(f.r - exact)) < 1e-12
        T = (V0[2] + math.sqrt(V0[2] ** 2 + 2 * g * R0[2])) / g
        assert f.landing_time == pytest.approx(T, abs=1e-9)
        np.testing.assert_allclose(f.landing_point[:2], R0[:2] + V0[:2] * T, atol=1e-9)
        Tb = (V0[2] + math.sqrt(V0[2] ** 2 + 2 * g * (R0[2] - P["ball"].radius))) / g
        np.testing.assert_allclose(f.bounce_point[:2], R0[:2] + V0[:2] * Tb, atol=1e-9)
        assert f.bounce_time == pytest.approx(Tb, abs=1e-9)  # first contact: centre at z = R
        tn = (P["court"].net_y - R0[1]) / V0[1]
        xn, zn = R0[0] + V0[0] * tn, R0[2] + V0[2] * tn - 0.5 * g * tn ** 2
        assert f.net.x == pytest.approx(xn, abs=1e-9) and f.net.z == pytest.approx(zn, abs=1e-9)
        # clearance: the ball's BOTTOM above the cord; cord 0.914 + (1.07 - 0.914) |x| / 5.029 m
        cord = 0.914 + (1.07 - 0.914) * abs(xn) / 5.029
        assert f.net.clearance == pytest.approx(zn - P["ball"].radius - cord, abs=1e-9)
        np.testing.assert_allclose(f.w, np.broadcast_to([50.0, -30.0, 200.0], f.w.shape), atol=1e-12)


@pytest.mark.parametrize("method", ["reference", "fast"])
@pytest.mark.parametrize("c", [-2e-4, 1e-4, 0.05])
def test_net_clearance_and_bounce_of_a_vacuum_parabola_in_closed_form(P, method, c):
    # Launch so that the ball's bottom passes the cord by exactly c: y(t) = vy t reaches net_y at
    # t_n = net_y / vy; the centre must then be at z_n = cord(x_n) + R + c, which fixes
    # vz = (z_n - z0 + g t_n^2 / 2) / t_n. The bounce is the first contact, z(t_b) = R:
    # t_b = (vz + sqrt(vz^2 + 2 g (z0 - R))) / g.
    g, R, court = P["ball"].g, P["ball"].radius, P["court"]
    r0, vx, vy = np.array([0.0, 0.0, 2.6]), -2.0, 40.0
    tn = court.net_y / vy
    xn = r0[0] + vx * tn
    zn = 0.914 + (1.07 - 0.914) * abs(xn) / 5.029 + R + c
    vz = (zn - r0[2] + 0.5 * g * tn ** 2) / tn
    f = fly(r0, [vx, vy, vz], [0, 0, 0], "vacuum", method=method, **P)
    assert f.net.t == pytest.approx(tn, abs=1e-12) and f.net.clearance == pytest.approx(c, abs=1e-9)
    tb = (vz + math.sqrt(vz ** 2 + 2 * g * (r0[2] - R))) / g
    assert f.bounce_time == pytest.approx(tb, abs=1e-9)
    np.testing.assert_allclose(f.bounce_point, [r0[0] + vx * tb, vy * tb, 0.0], atol=1e-9)
    np.testing.assert_allclose(f.bounce_velocity, [vx, vy, vz - g * tb], atol=1e-9)
    j = judge_serve(f, court)
    assert j.net_clearance == pytest.approx(c, abs=1e-9)
    assert j.legal == (c > 0) and (("net" in j.faults) == (c <= 0)), j.message


@pytest.mark.parametrize("model", ["robinson2018", "constant"])
def test_drag_only_flight_loses_energy_at_the_drag_power(P, model):
    # No spin: C_L = 0 in both models, so only drag works on the ball.
    b = P["ball"]
    f = fly(R0, V0, [0.0, 0.0, 0.0], model, n_samples=2001, **P)
    V = np.linalg.norm(f.v, axis=1)
    E = 0.5 * V ** 2 + b.g * f.r[:, 2]  # mechanical energy per unit mass
    assert np.all(np.diff(E) < 0)
    cd, _ = coefficients(f.v, np.zeros_like(f.v), model, ball=b, aero=P["aero"])
    power = b.k * cd * V ** 3  # drag power per unit mass: |F_D . v| / m
    lost = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(f.t))
    # trapezoid quadrature of the power on 2001 samples, O(dt^2): measured 5e-8 relative
    assert E[0] - E[-1] == pytest.approx(lost, rel=1e-6)


def test_spin_signs_curve_and_dip(P):
    v = np.array([0.0, 45.0, 0.0])
    r = np.array([0.0, 0.0, 2.5])
    none = fly(r, v, [0.0, 0.0, 0.0], "constant", **P)
    side = fly(r, v, [0.0, 0.0, 200.0], "constant", **P)
    top = fly(r, v, [-200.0, 0.0, 0.0], "constant", **P)
    back = fly(r, v, [200.0, 0.0, 0.0], "constant", **P)
    assert abs(none.landing_point[0]) < 1e-12
    assert side.landing_point[0] < -0.1  # w_z > 0 curves toward -x
    assert top.landing_point[1] < none.landing_point[1] - 0.5  # topspin dips: lands shorter
    assert back.landing_point[1] > none.landing_point[1] + 0.5  # backspin floats
    i = len(none.t) // 2
    assert top.r[i, 2] < none.r[i, 2]


@pytest.mark.parametrize("model", ["robinson2018", "constant"])
@pytest.mark.parametrize("method", ["reference", "fast"])
def test_spin_along_velocity_gives_no_magnus_force(P, model, method):
    # A ball driven straight down keeps v along z (gravity and drag are along z), so spin about z
    # stays parallel to v: no Magnus force, and (both laws use the spin across v, which is 0) the
    # flight equals the spinless one.
    r, v = np.array([1.0, 2.0, 2.5]), np.array([0.0, 0.0, -10.0])
    a = fly(r, v, [0.0, 0.0, 0.0], model, method=method, **P)
    b = fly(r, v, [0.0, 0.0, 300.0], model, method=method, **P)
    np.testing.assert_allclose(b.landing_point, [1.0, 2.0, 0.0], atol=1e-12)
    assert b.landing_time == pytest.approx(a.landing_time, abs=1e-12)


@pytest.mark.parametrize("model", ["robinson2018", "constant"])
def test_spin_decays_exponentially_with_path_length(P, model):
    w0 = np.array([-73.8, 29.6, 214.2])
    f = fly(R0, V0, w0, model, n_samples=2001, **P)
    V = np.linalg.norm(f.v, axis=1)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (V[1:] + V[:-1]) * np.diff(f.t))])
    # d|w|/dt = -|w| / tau(V), tau = L / V  =>  |w(t)| = |w0| exp(-s(t) / L)
    expected = np.linalg.norm(w0) * np.exp(-s / P["aero"].spin_decay_length)
    # s(t) by the trapezoid rule on 2001 samples, O(dt^2): measured 8e-10 relative
    np.testing.assert_allclose(np.linalg.norm(f.w, axis=1), expected, rtol=1e-8)
    np.testing.assert_allclose(f.w / np.linalg.norm(f.w, axis=1)[:, None],
                               np.broadcast_to(w0 / np.linalg.norm(w0), f.w.shape), atol=1e-9)


# Hand-computed coefficients. robinson2018 (data/aero.toml): C_D = 0.6204 - 9.76e-4 (V - 50)
# + (1.027e-4 - 2.24e-6 (V - 50)) W_perp, C_L = (4.68e-4 - 2.0984e-5 (V - 50)) W_perp;
# constant: C_D = 0.55, C_L = S / (1 + 2 S), S = R W_perp / V with R = 0.0335 m.
@pytest.mark.parametrize("v, w, cd, cl", [
    ([0, 50.0, 0], [0, 0, 0.0], 0.6204, 0.0),
    ([0, 50.0, 0], [0, 0, 100.0], 0.6204 + 1.027e-4 * 100, 4.68e-4 * 100),            # 0.63067, 0.0468
    ([0, 50.0, 0], [-300.0, 0, 0], 0.6204 + 1.027e-4 * 300, 4.68e-4 * 300),           # 0.65121, 0.1404
    ([0, 40.0, 0], [0, 0, 200.0], 0.6204 + 9.76e-3 + 1.251e-4 * 200, 6.7784e-4 * 200),  # 0.65518, 0.135568
    ([0, 30.0, 0], [200.0, 0, 0], 0.6204 + 1.952e-2 + 1.475e-4 * 200, 8.8768e-4 * 200),  # 0.66942, 0.177536
    # oblique: v = (0, 30, 40), |v| = 50; w = (0, 300, 0): w.v_hat = 180, w_perp = (0, 192, -144),
    # W_perp = 240 (|w| = 300 would give C_L = 0.1404, C_D = 0.65121)
    ([0, 30.0, 40.0], [0, 300.0, 0], 0.6204 + 1.027e-4 * 240, 4.68e-4 * 240),         # 0.645048, 0.11232
])
def test_robinson_coefficients_by_hand(P, v, w, cd, cl):
    got = coefficients(v, w, "robinson2018", ball=P["ball"], aero=P["aero"])
    assert got[0] == pytest.approx(cd, rel=1e-12) and got[1] == pytest.approx(cl, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("V, w_perp, S", [(10.0, 0.0, 0.0), (10.0, 0.2 * 10 / 0.0335, 0.2),
                                          (10.0, 0.5 * 10 / 0.0335, 0.5), (10.0, 10 / 0.0335, 1.0),
                                          (50.0, 0.1608 * 50 / 0.0335, 0.1608)])
def test_constant_lift_law_by_hand(P, V, w_perp, S):
    # C_L = 1/(2 + 1/S): S = 0.2 -> 1/7, 0.5 -> 1/4, 1 -> 1/3, 0.1608 -> 0.121671 ...
    expected = {0.0: 0.0, 0.2: 1 / 7, 0.5: 0.25, 1.0: 1 / 3, 0.1608: 0.12167070217917676}[S]
    cd, cl = coefficients([0.0, V, 0.0], [w_perp, 0.0, 0.0], "constant", ball=P["ball"], aero=P["aero"])
    assert (cd, cl) == (pytest.approx(0.55), pytest.approx(expected, rel=1e-12, abs=1e-15))


def test_constant_law_uses_the_spin_perpendicular_to_v(P):
    # v = (0, 30, 40), w = (0, 300, 0): W_perp = 240, S = 0.0335 * 240 / 50 = 0.1608,
    # C_L = 0.1608 / 1.3216 = 0.1216707 (with |w| = 300: S = 0.201, C_L = 0.1434)
    cd, cl = coefficients([0.0, 30.0, 40.0], [0.0, 300.0, 0.0], "constant", ball=P["ball"], aero=P["aero"])
    assert cl == pytest.approx(0.12167070217917676, rel=1e-12)
    assert coefficients([0, 30.0, 40.0], [0, 300.0, 0], "vacuum", ball=P["ball"], aero=P["aero"]) == (0.0, 0.0)


def test_coefficients_are_batched_over_leading_axes(P):
    v = [[0, 50.0, 0], [0, 30.0, 40.0]]
    cd, cl = coefficients(v, [0, 300.0, 0], "robinson2018", ball=P["ball"], aero=P["aero"])
    # row 0: spin along v (pure gyro) -> W_perp = 0; row 1: W_perp = 240 (above)
    np.testing.assert_allclose(cl, [0.0, 0.11232], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(cd, [0.6204, 0.645048], rtol=1e-12)


# Spin with a component along v, by hand: v = (0, 40, 0), w = (0, 150, 200): w_par = 150 along y,
# w_perp = (0, 0, 200), |w| = 250. k = rho pi R^2 / (2 m) = 1.21 pi 0.0335^2 / (2 * 0.0577)
# = 0.0369674 1/m. robinson2018 at V = 40: C_D = 0.65518, C_L = 0.135568 (|w| would give 0.16946).
# Drag k C_D V^2 = 38.7525 m/s^2 along -y; Magnus k C_L V^2 = 8.01856 m/s^2 along
# w_perp x v / |.| = (z x y) = -x.
HAND_V, HAND_W = np.array([0.0, 40.0, 0.0]), np.array([0.0, 150.0, 200.0])
HAND_ACC = np.array([-8.018556986070855, -38.752494439203225, 0.0])


def test_magnus_force_of_a_spin_with_a_component_along_v_by_hand(P):
    b, a = P["ball"], P["aero"]
    assert b.k == pytest.approx(0.03696741204631097, rel=1e-12)
    np.testing.assert_allclose(aerodynamic_acceleration(HAND_V, HAND_W, "robinson2018", ball=b, aero=a),
                               HAND_ACC, rtol=1e-12, atol=1e-12)
    # the reference (DOP853) right-hand side and the fast (RK4) acceleration give the same force
    ref = aero.reference_rhs("robinson2018", b, a)(0.0, np.concatenate([[0, 0, 2.0], HAND_V, HAND_W]))
    np.testing.assert_allclose(ref[3:6] + [0, 0, b.g], HAND_ACC, rtol=1e-12, atol=1e-12)
    fast = aero.fast_accel("robinson2018", b, a, HAND_W)(*HAND_V, float(np.linalg.norm(HAND_W)))
    np.testing.assert_allclose(np.array(fast[:3]) + [0, 0, b.g], HAND_ACC, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("model", ["robinson2018", "constant"])
def test_pure_gyro_spin_makes_no_magnus_force(P, model):
    # w parallel to v: w_perp = 0, so no Magnus force and the drag of a ball without spin
    v = np.array([3.0, 40.0, -2.0])
    for w in (v * 5.0, -v * 2.0):
        a = aerodynamic_acceleration(v, w, model, ball=P["ball"], aero=P["aero"])
        a0 = aerodynamic_acceleration(v, [0.0, 0.0, 0.0], model, ball=P["ball"], aero=P["aero"])
        np.testing.assert_allclose(a, a0, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.cross(a, v), 0.0, atol=1e-9)  # along v: drag only


@pytest.mark.parametrize("model", ["robinson2018", "constant"])
@pytest.mark.parametrize("serve", ["flat", "slice", "kick"])
def test_fast_path_lands_where_the_reference_lands(P, specs, model, serve):
    sp = specs[serve]
    v = sp.speed * aero.launch_direction(-0.25, -0.02 if serve != "kick" else 0.05)
    ref = fly([3.2, 0.3, 2.9], v, sp.spin, model, **P)
    fast = fly([3.2, 0.3, 2.9], v, sp.spin, model, method="fast", **P)
    # RK4 at data/aero.toml's fast_step (global error O(h^4)) against DOP853 at rtol 1e-10: measured
    # <= 3.5 um, 0.2 um at the net, 5e-8 s; bounds 20 um, 2 um, 2e-7 s
    assert np.linalg.norm(fast.landing_point - ref.landing_point) < 2e-5
    assert np.linalg.norm(fast.bounce_point - ref.bounce_point) < 2e-5
    assert fast.net.clearance == pytest.approx(ref.net.clearance, abs=2e-6)
    assert fast.landing_time == pytest.approx(ref.landing_time, abs=2e-7)


@pytest.mark.parametrize("model", ["robinson2018", "constant", "vacuum"])
@pytest.mark.parametrize("serve, at", [("flat", "landing"), ("slice", "bounce"), ("kick", "bounce")])
def test_aim_round_trip_lands_on_the_target_by_the_reference(P, specs, model, serve, at):
    sp = specs[serve]
    r0 = np.array([3.2, 0.3, 2.9])
    sol = solve_aim(r0, sp.speed, sp.spin, sp.target, model, at=at, ball=P["ball"], aero=P["aero"])
    assert sol.status == "converged" and sol.miss < 1e-6   # the solver's 1 um tolerance
    assert np.linalg.norm(sol.launch_velocity) == pytest.approx(sp.speed, rel=1e-14)  # speed x unit vector
    f = fly(r0, sol.launch_velocity, sp.spin, model, **P)
    point = f.landing_point if at == "landing" else f.bounce_point
    # solved to 1e-6 m on the fast path, which lands within 3.5 um of the reference: measured 1.8 um
    assert np.linalg.norm(point - sp.target) < 2e-5


def test_vacuum_aim_matches_the_closed_form(P):
    aim = np.array([-2.0, 18.29, 0.0])
    sol = solve_aim(R0, 52.0, [0, 0, 0], aim, "vacuum", ball=P["ball"], aero=P["aero"])
    az, el = vacuum_aim_angles(R0, 52.0, aim, P["ball"].g)
    assert sol.azimuth == pytest.approx(az, abs=1e-10) and sol.elevation == pytest.approx(el, abs=1e-9)
    # and the closed form itself: the parabola with that launch passes through the aim
    v = 52.0 * aero.launch_direction(az, el)
    D = np.hypot(*(aim[:2] - R0[:2]))
    t = D / np.hypot(v[0], v[1])
    assert R0[2] + v[2] * t - 0.5 * P["ball"].g * t ** 2 == pytest.approx(0.0, abs=1e-9)


def test_fit_recovers_a_known_impact_point(P, specs):
    # Aims made by the reference integrator from a chosen point; the fit (fast path) must find it.
    true = np.array([3.3, 0.2, 2.85])
    V = np.array([specs[s].speed * aero.launch_direction(a, e) for s, a, e in
                  (("flat", -0.28, -0.03), ("slice", -0.33, -0.01), ("kick", -0.1, 0.04))])
    W = np.array([specs[s].spin for s in aero.SERVES])
    aims = np.array([fly(true, v, w, "robinson2018", **P).landing_point for v, w in zip(V, W)])
    fit = fit_impact_point(V, aims, "robinson2018", spins=W, ball=P["ball"], aero=P["aero"])
    # the fast path the fit flies lands within 3.5 um of the reference that made the aims: measured
    # 0.8 um in the point and 0.4 um of miss
    np.testing.assert_allclose(fit.point, true, atol=1e-5)
    assert fit.max_miss < 1e-5


def test_paper_vectors_imply_one_impact_point(comparison):
    fit = comparison.fit
    # an independent least-squares fit of the published vectors (a separate script) put the point
    # at about (3.00, 0.00, 2.30) m, landing on the aims to a few mm
    np.testing.assert_allclose(fit.point, [3.00, 0.00, 2.30], atol=0.02)
    assert fit.max_miss < 5e-3 and fit.rms < 3e-3


def test_vacuum_aims_reproduce_the_published_vectors(comparison):
    # Sec. 3 prints v_b to 0.01 m/s; we require every component within 0.02 m/s.
    for s, row in comparison.rows.items():
        assert np.max(np.abs(row.vacuum_error)) < 0.02, (s, row.vacuum_error)


def test_published_vectors_do_not_survive_the_aerodynamics(comparison):
    # With drag and Magnus the published vectors fall metres short; flat and slice hit the net.
    for s, row in comparison.rows.items():
        assert row.aero_miss[1] < -1.0
    assert "net" in comparison.rows["flat"].aero_judgement.faults
    assert "net" in comparison.rows["slice"].aero_judgement.faults
    assert comparison.aero_fit.max_miss > 1.0  # no plausible single point fixes that


def test_gravity_fit_recovers_a_known_point_and_g(P, specs):
    # aims made by the DOP853 reference in vacuum with g = 9.79 m/s^2 from a chosen point
    import dataclasses
    true, g = np.array([2.8, -0.2, 2.45]), 9.79
    ball = dataclasses.replace(P["ball"], g=g)
    V = np.array([specs[s].published_launch_velocity for s in aero.SERVES] + [[-8.0, 45.0, -2.0]])
    aims = np.array([fly(true, v, [0, 0, 0], "vacuum", ball=ball, court=P["court"], aero=P["aero"]).landing_point
                     for v in V])
    fit = fit_gravity(V, aims, ball=P["ball"])  # started at g = 9.81
    # the landing events are located to 1e-9 m: measured 1e-11 in point and g
    np.testing.assert_allclose(fit.point, true, atol=1e-8)
    assert fit.g == pytest.approx(g, abs=1e-8) and fit.max_miss < 1e-8


def test_paper_vectors_imply_a_g_on_earth(comparison):
    gf = aero.paper_gravity_fit()
    # one more free parameter than the g = 9.81 fit: its residual cannot be larger, and the point
    # agrees with it to the millimetre level
    assert gf.rms <= comparison.fit.rms + 1e-12
    np.testing.assert_allclose(gf.point, comparison.fit.point, atol=0.05)
    lo, hi = aero.BallLimits.from_data().g  # Earth's surface range (Hirt et al. 2013)
    assert lo <= gf.g <= hi and 0 < gf.g_std < 0.05


def test_serve_launches_say_which_mode_made_them(P, specs):
    paper = serve_launches("paper", **P)
    for s, L in paper.items():
        assert L.mode == "paper" and L.model == "vacuum"
        np.testing.assert_array_equal(L.launch_velocity, specs[s].published_launch_velocity)
        assert np.linalg.norm(L.flight.landing_point - specs[s].aim_point) < 5e-3
    phys = serve_launches("physics", **P)
    for s, L in phys.items():
        assert L.mode == "physics" and L.model == "robinson2018" and L.at == "bounce"
        assert np.linalg.norm(L.flight.bounce_point - specs[s].target) < 1e-3  # reference flight
        assert L.judgement.legal, L.judgement.message
        assert np.allclose(L.impact_point, P["aero"].physics_impact_point)
    assert not paper["kick"].judgement.legal and paper["kick"].judgement.faults == ("long",)


@pytest.mark.parametrize("bad, match", [([np.nan, 0, 2.3], "r0 must be finite"), ([np.inf, 0, 2.3], "r0 must be finite"),
                                        ([3.0, 0.0, 0.01], "r0 height z = 0.01 m must be above the ball radius 0.0335 m")])
def test_bad_launch_points_are_rejected(P, bad, match):
    with pytest.raises(InputError, match=match):
        fly(bad, V0, [0, 0, 0], **P)
    with pytest.raises(InputError, match=match):
        solve_aim(bad, 50.0, [0, 0, 0], [-2.0, 18.29], ball=P["ball"], aero=P["aero"])


def _ball(**kw):
    import dataclasses
    return dataclasses.replace(BallParams.from_data(), **kw)


AIM = [-2.0, 18.29]
# (call, exception, message): bad or physically impossible inputs, each rejected before any loop runs
BAD_INPUTS = [
    (lambda P: fly(R0, V0, [0, 0, 1e6], **P), InputError,
     r"spin \|w0\| = 1e\+06 rad/s is above the largest spin a racket gives a ball, 1000 rad/s"),
    (lambda P: fly(R0, V0, [0, 0, -1000.5], **P), InputError, r"\|w0\| = 1000.5 rad/s is above"),
    (lambda P: fly(R0, [0, 150.0, 0], [0, 0, 0], **P), InputError,
     r"speed \|v0\| = 150 m/s is above the largest launch speed 100 m/s"),
    (lambda P: fly(R0, [0, 0, 0], [0, 0, 0], **P), InputError, r"v0 must be non-zero \(\|v0\| > 0 m/s\)"),
    (lambda P: fly(R0, [0, np.nan, 0], [0, 0, 0], **P), InputError, "v0 must be finite"),
    (lambda P: fly(R0, V0, [0, np.inf, 0], **P), InputError, "w0 must be finite"),
    (lambda P: fly(R0, "fast", [0, 0, 0], **P), InputError, "v0 must be numeric"),
    (lambda P: fly([3.0, 0.0], V0, [0, 0, 0], **P), InputError, r"r0 must have shape \(3,\), got \(2,\)"),
    (lambda P: fly(R0, V0, [0, 0], **P), InputError, r"w0 must have shape \(3,\), got \(2,\)"),
    (lambda P: fly(R0, V0, [0, 0, 0], method="euler", **P), InputError,
     r"method must be one of \('reference', 'fast'\), got 'euler'"),
    (lambda P: fly(R0, V0, [0, 0, 0], "vacuum", n_samples=1, **P), InputError,
     r"n_samples = 1 .*outside the allowed range \[2, "),
    (lambda P: solve_aim(R0, 0.0, [0, 0, 0], AIM, ball=P["ball"], aero=P["aero"]), InputError,
     r"speed = 0 m/s is outside the allowed range \(0.0, 100.0\] m/s"),
    (lambda P: solve_aim(R0, -5.0, [0, 0, 0], AIM, ball=P["ball"], aero=P["aero"]), InputError,
     r"speed = -5 m/s is outside the allowed range \(0.0, 100.0\] m/s"),
    (lambda P: solve_aim(R0, 150.0, [0, 0, 0], AIM, ball=P["ball"], aero=P["aero"]), InputError,
     r"speed = 150 m/s is outside the allowed range \(0.0, 100.0\] m/s"),
    (lambda P: solve_aim(R0, 50.0, [0, 0, 2000.0], AIM, ball=P["ball"], aero=P["aero"]), InputError,
     r"\|w0\| = 2000 rad/s is above the largest spin"),
    (lambda P: solve_aim(R0, 50.0, [0, 0, 0], [-2.0, -1.0], ball=P["ball"], aero=P["aero"]), InputError,
     r"aim y = -1 m is behind the server \(r0 y = 0 m\)"),
    (lambda P: solve_aim(R0, 50.0, [0, 0, 0], [-2.0, 18.29, 1.0], ball=P["ball"], aero=P["aero"]), InputError,
     r"aim must be a court point \(x, y\) or \(x, y, 0\) in m, got \[-2.0, 18.29, 1.0\]"),
    (lambda P: solve_aim(R0, 50.0, [0, 0, 0], AIM, at="ground", ball=P["ball"], aero=P["aero"]), InputError,
     r"at must be one of \('landing', 'bounce'\), got 'ground'"),
    (lambda P: coefficients(np.zeros((0, 3)), np.zeros((0, 3)), ball=P["ball"], aero=P["aero"]), InputError,
     r"v and w must hold at least one \(3,\) vector, got shapes \(0, 3\) and \(0, 3\)"),
    (lambda P: coefficients([[0, 50.0, 0]] * 2, [[0, 0, 10.0], [0, 0, 5000.0]], ball=P["ball"], aero=P["aero"]),
     InputError, r"\|w\| = 5000 rad/s is above"),
    (lambda P: coefficients([[0, 50.0, 0]] * 2, [[0, 0, 1.0]] * 3, ball=P["ball"], aero=P["aero"]), InputError,
     r"v \(2, 3\) and w \(3, 3\) must broadcast"),
    (lambda P: coefficients([0, 50.0], [0, 0, 1.0], ball=P["ball"], aero=P["aero"]), InputError,
     r"v must have trailing shape \(3,\), got \(2,\)"),
    (lambda P: coefficients([[0, 50.0, 0], [0, 0, 0]], [0, 0, 1.0], ball=P["ball"], aero=P["aero"]), InputError,
     r"v must be non-zero"),
    (lambda P: aero.launch_direction([], []), InputError, "azimuth and elevation must not be empty"),
    (lambda P: aero.launch_direction([0.1, np.nan], 0.0), InputError, "azimuth must be finite"),
    (lambda P: vacuum_aim_angles(R0, 50.0, AIM, 0.0), InputError,
     r"g = 0 m/s\^2 is outside the allowed range \(0.0, inf\] m/s\^2"),
    (lambda P: vacuum_aim_angles(R0, 50.0, [3.0, 0.0], 9.81), InputError, "horizontal distance D must be > 0 m"),
    (lambda P: _ball(g=1.62), InputError,
     r"ball g = 1.62 m/s\^2 is outside the physically possible range \[9.76, 9.84\] m/s\^2"),
    (lambda P: _ball(mass=0.5), InputError, r"ball mass = 0.5 kg is outside the physically possible range \[0.054, 0.0615\] kg"),
    (lambda P: _ball(radius=0.1), InputError, r"ball radius = 0.1 m is outside the physically possible range \[0.032, 0.037\] m"),
    (lambda P: _ball(air_density=0.0), InputError,
     r"ball air_density = 0 kg/m\^3 is outside the physically possible range \[0.7, 1.5\] kg/m\^3"),
    (lambda P: fit_impact_point([[0, 50.0, 0]], [[0, 18.0]], ball=P["ball"], aero=P["aero"]), InputError,
     r"launch_velocities must have shape \(n, 3\) with n >= 2, got \(1, 3\)"),
    (lambda P: fit_impact_point([[0, 50.0, 0]] * 2, [[0, 18.0]] * 2, "robinson2018", spins=[[0, 0, 1.0]] * 3,
                                ball=P["ball"], aero=P["aero"]), InputError, r"spins must have shape \(2, 3\)"),
    (lambda P: fit_impact_point([[0, 50.0, 0]] * 2, [[0, 18.0]] * 2, "robinson2018", spins=[[0, 0, 1e4]] * 2,
                                ball=P["ball"], aero=P["aero"]), InputError, r"\|spins\| = 10000 rad/s is above"),
    (lambda P: fit_impact_point([[0, 500.0, 0]] * 2, [[0, 18.0]] * 2, ball=P["ball"], aero=P["aero"]), InputError,
     r"speed \|launch_velocities\| = 500 m/s is above"),
    (lambda P: fit_gravity([[0, 50.0, 0]] * 2, [[0, 18.0]] * 2, ball=P["ball"]), InputError,
     r"launch_velocities must have shape \(n, 3\) with n >= 3, got \(2, 3\)"),
    (lambda P: fit_gravity([[0, 50.0, 0]] * 3, [[0, 18.0, 0.5]] * 3, ball=P["ball"]), InputError,
     r"aim_points must have shape \(3, 2\) or \(3, 3\) with z = 0"),
    (lambda P: serve_launches("paper", (), **P), InputError, r"serves must be a non-empty subset of"),
]


@pytest.mark.parametrize("call, exc, match", BAD_INPUTS, ids=[f"bad{i:02d}" for i in range(len(BAD_INPUTS))])
def test_bad_inputs_are_rejected_with_a_message_naming_input_and_range(P, call, exc, match):
    with pytest.raises(exc, match=match):
        call(P)


def test_ball_outside_the_physical_range_in_the_data_file_is_a_data_file_error(data_copy):
    text = (data_copy / "ball.toml").read_text()
    (data_copy / "ball.toml").write_text(text.replace("g = { value = 9.81", "g = { value = 9.9"))
    with pytest.raises(DataFileError, match=r"gravity.g' = 9.9 m/s\^2 is outside the allowed range \[9.76, 9.84\]"):
        BallParams.from_data()


def test_blown_up_or_too_costly_flights_are_solver_errors_not_hangs(P):
    import dataclasses
    # a coefficient model that overflows (lift coefficient 1e308 per rad/s): both paths stop at the
    # first non-finite state
    wild = dataclasses.replace(P["aero"], cl_w=1e308)
    for method in ("reference", "fast"):
        with pytest.raises(SolverError, match=r"flight state became non-finite at t = "):
            fly(R0, V0, [0, 0, 300.0], "robinson2018", method=method, ball=P["ball"], court=P["court"], aero=wild)
    # the reference path's evaluation budget
    tight = dataclasses.replace(P["aero"], max_evaluations=100)
    with pytest.raises(SolverError, match=r"needed more than 100 evaluations \(data/aero.toml integrator.max_evaluations\)"):
        fly(R0, V0, [0, 0, 300.0], "robinson2018", ball=P["ball"], court=P["court"], aero=tight)


def test_the_largest_allowed_launch_still_flies(P):
    # spin_max about the x axis (topspin) at speed_max: bounded loops, a finite landing
    for method in ("reference", "fast"):
        f = fly(R0, [0.0, 100.0, 0.0], [-1000.0, 0.0, 0.0], "robinson2018", method=method, **P)
        assert np.all(np.isfinite(f.r)) and f.landing_point[1] > R0[1]


def test_unknown_mode_and_serve_list_the_allowed_names():
    with pytest.raises(InputError, match=r"mode must be one of \('paper', 'physics'\), got 'fast'"):
        serve_launches("fast")
    with pytest.raises(InputError, match=r"serve must be one of \('flat', 'slice', 'kick'\), got 'lob'"):
        ServeSpec.from_data("lob")


def test_unknown_model_lists_the_allowed_names(P):
    with pytest.raises(InputError, match="vacuum.*robinson2018.*constant"):
        fly(R0, V0, [0, 0, 0], "magnus", **P)
    with pytest.raises(InputError, match="model must be one of"):
        solve_aim(R0, 50.0, [0, 0, 0], [-2.0, 18.29], "stepanek", ball=P["ball"], aero=P["aero"])


@pytest.mark.parametrize("model", ["vacuum", "robinson2018"])
def test_unreachable_aim_says_how_close_it_got(P, model):
    # 15 m/s reaches at most ~25 m in vacuum from 2.3 m height; 60 m away is out of reach.
    with pytest.raises(SolverError, match=r"unreachable.*best launch lands \d+\.\d+ m from it") as info:
        solve_aim(R0, 15.0, [0, 0, 100.0], [-2.0, 60.0], model, ball=P["ball"], aero=P["aero"])
    close = float(str(info.value).split("best launch lands ")[1].split(" m")[0])
    g = P["ball"].g
    vacuum_reach = 15.0 ** 2 / g * math.sqrt(1 + 2 * g * 2.3 / 15.0 ** 2)  # max range from a height
    assert close >= np.hypot(-5.0, 60.0) - vacuum_reach - 1e-3


def test_negative_mass_in_a_data_file_is_rejected(data_copy):
    text = (data_copy / "ball.toml").read_text()
    (data_copy / "ball.toml").write_text(text.replace("mass = { value = 0.0577", "mass = { value = -0.0577"))
    with pytest.raises(DataFileError, match="ball.mass"):
        BallParams.from_data()


def test_ball_that_never_lands_is_a_solver_error(P):
    import dataclasses
    short = dataclasses.replace(P["aero"], t_max=0.2)
    with pytest.raises(SolverError, match="did not land"):
        fly(R0, V0, [0, 0, 0], "vacuum", ball=P["ball"], court=P["court"], aero=short)
    with pytest.raises(SolverError, match="did not land"):
        fly(R0, V0, [0, 0, 0], "vacuum", ball=P["ball"], court=P["court"], aero=short, method="fast")


def test_flight_figure_draws_given_flights_only(P, tmp_path):
    from servelib.figures.aero import save_ball_flight
    f = fly(R0, V0, [0.0, 0.0, 100.0], "vacuum", **P)
    pdf, png = save_ball_flight([("vacuum", {"flat": f})], tmp_path, court=P["court"])
    assert pdf.stat().st_size > 0 and png.stat().st_size > 0
    with pytest.raises(InputError, match="serves"):
        save_ball_flight([("vacuum", {"lob": f})], tmp_path, court=P["court"])


OLD_PUBLIC_NAMES = ("MODELS", "SERVES", "MODES", "AIM_AT", "METHODS", "TARGET_NAMES", "FIT_START", "NO_LANDING_POINT",
                    "FIT_HEIGHT_MARGIN", "FIT_START_MARGIN", "ELEVATION_MARGIN", "BallParams", "AeroParams",
                    "ServeSpec", "coefficients", "NetCrossing", "Flight", "fly", "AimSolution", "launch_direction",
                    "vacuum_aim_angles", "solve_aim", "ImpactPointFit", "fit_impact_point", "ServeLaunch",
                    "paper_impact_fit", "serve_launches", "PaperRow", "PaperComparison", "compare_with_paper")


def test_package_keeps_every_public_name_and_imports_run_one_way():
    import ast
    import importlib
    from pathlib import Path
    assert set(OLD_PUBLIC_NAMES) <= set(aero.__all__)
    for name in aero.__all__:
        getattr(aero, name)  # AttributeError if a re-export is missing
    order = ["coefficients", "flight", "aim", "paper"]
    for i, mod in enumerate(order):
        path = Path(importlib.import_module(f"servelib.aero.{mod}").__file__)
        used = {n.module.split(".")[2] for n in ast.walk(ast.parse(path.read_text()))
                if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("servelib.aero.")}
        assert used <= set(order[:i]), (mod, used)  # only modules above it


def test_ball_radius_outside_the_physical_range_in_the_data_file_is_a_data_file_error(data_copy):
    text = (data_copy / "ball.toml").read_text()
    for bad in ("0.030", "0.040"):
        (data_copy / "ball.toml").write_text(text.replace("radius = { value = 0.0335", f"radius = {{ value = {bad}"))
        with pytest.raises(DataFileError, match=r"ball.radius' = 0.0[34]0* m is outside the allowed range \[0.032, 0.037\]"):
            BallParams.from_data()


@pytest.mark.parametrize("method", ["reference", "fast"])
def test_flight_end_state_fields(P, method):
    """landing_velocity is the velocity of the last sample (3 components), the ball radius the ball's."""
    f = fly(R0, V0, [0.0, -100.0, 50.0], "robinson2018", method=method, **P)
    assert f.landing_velocity.shape == (3,) and f.ball_radius == P["ball"].radius
    np.testing.assert_allclose(f.landing_velocity, f.v[-1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(f.landing_point, f.r[-1], atol=1e-9)


def test_aim_solution_speed_is_the_launch_speed(P, specs):
    sp = specs["slice"]
    sol = solve_aim([3.2, 0.3, 2.9], sp.speed, sp.spin, sp.target, "robinson2018", at="bounce", ball=P["ball"], aero=P["aero"])
    assert sol.speed == pytest.approx(np.linalg.norm(sol.launch_velocity), rel=1e-14)
    assert sol.speed == sp.speed


def test_comparison_rows_fly_the_published_vectors(P, specs, comparison):
    """Each row's aerodynamic flight starts at the fitted impact point with the published vector,
    and the paper-mode launches carry that fit."""
    assert set(comparison.rows) == set(aero.SERVES)
    for s, row in comparison.rows.items():
        f = row.aero_flight
        np.testing.assert_allclose(f.r[0], comparison.fit.point, atol=1e-12)
        np.testing.assert_allclose(f.v[0], specs[s].published_launch_velocity, atol=1e-12)
        assert f.model == comparison.aero_model
    for s, L in serve_launches("paper", **P).items():
        np.testing.assert_allclose(L.impact_fit.point, L.impact_point, atol=0)


def test_gravity_fit_standard_error_by_finite_differences(P, specs):
    """g_std = sqrt(s^2 [(J^T J)^-1]_gg) with s^2 = |r|^2 / (2n - 4): J by central differences of
    the vacuum landing written here, r from aims perturbed by a few centimetres."""
    import dataclasses

    true, g = np.array([2.8, -0.2, 2.45]), 9.79
    V = np.array([specs[s].published_launch_velocity for s in aero.SERVES] + [[-8.0, 45.0, -2.0], [-10.0, 48.0, -3.0]])

    def land(p):
        x, y, z, gg = p
        t = (V[:, 2] + np.sqrt(V[:, 2] ** 2 + 2 * gg * z)) / gg
        return np.column_stack([x + V[:, 0] * t, y + V[:, 1] * t])

    kick = np.array([[0.02, -0.01], [-0.015, 0.03], [0.01, 0.02], [-0.03, -0.01], [0.0, 0.015]])
    aims = land([*true, g]) + kick
    fit = fit_gravity(V, aims, ball=dataclasses.replace(P["ball"], g=g))
    p = np.array([*fit.point, fit.g])
    r = (land(p) - aims).ravel()
    np.testing.assert_allclose(fit.residuals.ravel(), r, atol=1e-9)
    h = 1e-6
    J = np.column_stack([(land(p + h * e) - land(p - h * e)).ravel() / (2 * h) for e in np.eye(4)])
    s2 = r @ r / (r.size - 4)
    assert fit.g_std == pytest.approx(np.sqrt(np.linalg.inv(J.T @ J)[3, 3] * s2), rel=1e-5)
    assert fit.rms == pytest.approx(np.sqrt(np.mean(r**2)), rel=1e-9)


def test_impact_point_fit_is_the_stationary_point_of_the_closed_form(P, specs, comparison):
    # The Gauss-Newton polish must land on the point where the gradient of the cost vanishes. The
    # Jacobian here is the analytic one of the closed-form vacuum parabola (vacuum_landing), not the
    # finite differences of the fast path the fit used: x = x0 + v_x T, T' = 1 / sqrt(v_z^2 + 2 g z0).
    fit = comparison.fit
    V = np.array([specs[s].published_launch_velocity for s in aero.SERVES])
    A = np.array([specs[s].aim_point[:2] for s in aero.SERVES])
    p, g = fit.point, P["ball"].g
    r = (aero.vacuum_landing(p, V, g) - A).ravel()
    dT = 1.0 / np.sqrt(V[:, 2] ** 2 + 2.0 * g * p[2])
    J = np.zeros((6, 3))
    J[0::2, 0] = J[1::2, 1] = 1.0
    J[0::2, 2], J[1::2, 2] = V[:, 0] * dT, V[:, 1] * dT
    # |J^T r| is ~1e-14 m; before the polish TRF left ~1e-10 (its stop on the flat cost)
    assert np.linalg.norm(J.T @ r) < 1e-12
    assert fit.gradient < 1e-12 and fit.polish_iterations >= 1
    # and from a start 10 cm away the fit comes to the same point: within a few of the polish's own
    # stop (a step below POLISH_STEP_TOLERANCE * max(1, |x|), ~3e-12 m here; another BLAS kernel
    # gave 1e-12 m), where TRF alone differs by ~1e-8 m
    from servelib.aero.paper import POLISH_STEP_TOLERANCE

    again = fit_impact_point(V, A, "vacuum", ball=P["ball"], aero=P["aero"], x0=p + [0.1, -0.1, 0.1])
    np.testing.assert_allclose(again.point, p, rtol=0, atol=10 * POLISH_STEP_TOLERANCE * max(1.0, np.abs(p).max()))


def test_gravity_fit_is_the_stationary_point(P, specs):
    # closed-form Jacobian of vacuum_landing in (x0, y0, z0, g): T = (v_z + s) / g, s = sqrt(v_z^2 + 2 g z0)
    V = np.array([specs[s].published_launch_velocity for s in aero.SERVES])
    A = np.array([specs[s].aim_point[:2] for s in aero.SERVES])
    fit = fit_gravity(V, A, ball=P["ball"])
    p, g = fit.point, fit.g
    s = np.sqrt(V[:, 2] ** 2 + 2.0 * g * p[2])
    T = (V[:, 2] + s) / g
    dTdz, dTdg = 1.0 / s, (p[2] / s - T) / g
    r = (aero.vacuum_landing(p, V, g) - A).ravel()
    J = np.zeros((6, 4))
    J[0::2, 0] = J[1::2, 1] = 1.0
    J[0::2, 2], J[1::2, 2] = V[:, 0] * dTdz, V[:, 1] * dTdz
    J[0::2, 3], J[1::2, 3] = V[:, 0] * dTdg, V[:, 1] * dTdg
    assert np.linalg.norm(J.T @ r) < 1e-12
    again = fit_gravity(V, A, ball=P["ball"], x0=[*(p + [0.05, 0.05, -0.05]), g + 0.1])
    np.testing.assert_allclose([*again.point, again.g], [*p, g], rtol=0, atol=1e-11)


def test_aim_is_polished_onto_the_root(P, specs):
    # The fast-path landing of the solved launch (flown again by fly(method="fast"), its own
    # event search) is on the target to round-off, not merely within aim.tolerance (0.1 um); and a
    # looser Newton-Broyden stop (another path to the root) gives the same launch to 1e-12.
    import dataclasses
    r0 = np.array(P["aero"].physics_impact_point)
    loose = dataclasses.replace(P["aero"], aim_tolerance=1e-3)
    for s in aero.SERVES:
        sp = specs[s]
        a = solve_aim(r0, sp.speed, sp.spin, sp.target, "robinson2018", **{k: P[k] for k in ("ball", "aero")})
        assert a.polish_iterations >= 1
        fl = fly(r0, a.launch_velocity, sp.spin, "robinson2018", method="fast", **P)
        assert np.linalg.norm(fl.landing_point[:2] - sp.target[:2]) < 1e-12
        b = solve_aim(r0, sp.speed, sp.spin, sp.target, "robinson2018", ball=P["ball"], aero=loose)
        np.testing.assert_allclose(b.launch_velocity, a.launch_velocity, rtol=0, atol=1e-12)
