"""The vertical hip drive (servelib.hipdrive) against closed forms and finite differences."""

import numpy as np
import pytest

from servelib.errors import InputError
import dataclasses

from servelib.hipdrive import HipDrive, drive_for, knee_bend_drop, shifted_state
from servelib.ik import model_at_hip
from servelib.kinematics import ChainModel


def test_min_jerk_profile_rests_at_both_ends_and_meets_its_heights():
    """h(0) = h0, h(T) = h1, h' = h'' = 0 at both ends (rest to rest), and h(T/2) is the midpoint
    (the quintic is odd about the middle)."""
    d = HipDrive(h_start=0.86, h_impact=1.30)
    h, hd, hdd = d.height(np.array([0.0, 0.15, 0.3]), 0.3)
    assert h == pytest.approx([0.86, 1.08, 1.30], abs=1e-15)
    assert hd[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-15)
    assert hdd[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-12)
    # peak speed of the minimum-jerk profile: 15/8 (h1 - h0)/T at the middle (Flash & Hogan 1985)
    assert hd[1] == pytest.approx(15.0 / 8.0 * 0.44 / 0.3, rel=1e-14)


def test_derivatives_against_central_differences():
    d = HipDrive(h_start=0.9, h_impact=1.4)
    t = np.linspace(0.01, 0.34, 23)
    e = 1e-6
    h_p, hd_p, _ = d.height(t + e, 0.35)
    h_m, hd_m, _ = d.height(t - e, 0.35)
    _, hd, hdd = d.height(t, 0.35)
    assert np.abs((h_p - h_m) / (2 * e) - hd).max() < 1e-7
    assert np.abs((hd_p - hd_m) / (2 * e) - hdd).max() < 1e-5


def test_net_rise_is_the_integral_of_the_speed():
    """The hip rises by h1 - h0: the integral of h' over [0, T] (Simpson on a fine grid)."""
    from scipy.integrate import simpson

    d = HipDrive(h_start=0.85, h_impact=1.25)
    t = np.linspace(0.0, 0.3, 2001)
    assert simpson(d.height(t, 0.3)[1], x=t) == pytest.approx(0.40, rel=1e-12)
    assert simpson(d.height(t, 0.3)[2], x=t) == pytest.approx(0.0, abs=1e-12)
    summary = d.as_dict(0.3)
    assert summary["peak_speed_m_s"] == pytest.approx(np.abs(d.height(t, 0.3)[1]).max(), rel=1e-6)
    assert summary["peak_acceleration_m_s2"] == pytest.approx(d.height(t, 0.3)[2].max(), rel=1e-5)


def test_knee_bend_drop_is_the_leg_geometry():
    """With thigh and shank each tilted by half the knee angle the hip drops by
    (L_thigh + L_shank)(1 - cos(kappa/2)), from the chain file's own numbers."""
    from servelib.kinematics import load_chain

    m = ChainModel.from_data(chain="arm14")
    spec = load_chain("arm14")
    kappa = np.deg2rad(spec.number("hip_drive.knee_flexion", "deg"))
    legs = spec.number("hip_drive.thigh", "m") + spec.number("hip_drive.shank", "m")
    assert knee_bend_drop(m) == pytest.approx(legs * (1 - np.cos(kappa / 2)), rel=1e-15)
    assert knee_bend_drop(ChainModel.from_data()) is None  # the paper's chain has no leg drive


def test_a_root_and_shift_are_vertical():
    d = HipDrive(h_start=0.85, h_impact=1.25)
    t = np.linspace(0, 0.3, 7)
    a, s = d.a_root(t, 0.3), d.shift(t, 0.3)
    assert a.shape == s.shape == (7, 3)
    assert np.all(a[:, :2] == 0) and np.all(s[:, :2] == 0)
    assert s[-1, 2] == 0.0 and s[0, 2] == pytest.approx(-0.40, abs=1e-15)
    assert np.array_equal(a[:, 2], d.height(t, 0.3)[2])


def test_the_drive_does_not_crouch_and_rejects_bad_input():
    m = ChainModel.from_data(chain="arm14")
    with pytest.raises(InputError, match="below the standing hip height"):
        drive_for(model_at_hip(m, 0.90))
    with pytest.raises(InputError, match="T = 0 s is outside"):
        HipDrive(h_start=0.9, h_impact=1.0).height([0.1], 0.0)
    d = drive_for(model_at_hip(m, 1.30))
    assert d.h_start == pytest.approx(0.98 - knee_bend_drop(m), abs=1e-15) and d.h_impact == 1.30
    assert drive_for(ChainModel.from_data()) is None


def test_drive_scales_with_the_player():
    """A taller player's legs are longer in proportion to the standing hip height."""
    from servelib import body
    from servelib.body import Player

    small = body.player_model(Player(height=1.85, mass=80, sex="male", hand="right"), chain="arm14")
    tall = body.player_model(Player(height=2.035, mass=80, sex="male", hand="right"), chain="arm14")
    assert tall.standing_hip == pytest.approx(1.1 * small.standing_hip, rel=1e-12)
    assert knee_bend_drop(tall) == pytest.approx(1.1 * knee_bend_drop(small), rel=1e-12)


def test_shifted_state_moves_every_point_by_the_drive():
    from servelib.kinematics import forward_kinematics

    m = model_at_hip(ChainModel.from_data(chain="arm14"), 1.3)
    d = drive_for(m)
    t = np.linspace(0, 0.3, 5)
    st = forward_kinematics(m, np.zeros((5, 14)))
    sh = shifted_state(st, d, t, 0.3)
    dz = d.height(t, 0.3)[0] - 1.3
    for name, p in sh.points().items():
        assert np.allclose(p - st.points()[name], dz[:, None] * np.array([0, 0, 1.0]), atol=1e-15)
    assert sh.points()["hip"][0, 2] == pytest.approx(d.h_start, abs=1e-15)
    # rotations, axes and angles stay: the drive translates the whole chain
    assert np.array_equal(sh.R_body, st.R_body) and np.array_equal(sh.axis_W, st.axis_W)
    assert shifted_state(st, None, t, 0.3) is st


@pytest.fixture(scope="module")
def arm14_designs():
    """A designed flat serve on arm14 under the minimum-jerk and the torque laws."""
    from servelib import serve

    base = {"ball": {"speed": 50, "spin_rpm": 1500, "spin_axis": [-1, 0, 0]}, "aim": {"target": "T"}}
    return {law: serve.solve(serve.ServeRequest.from_dict(base | {"model": {"chain": "arm14", "law": law}}))
            for law in ("min_jerk", "torque")}


def test_serve_torques_carry_the_drive_as_a_changed_gravity(arm14_designs):
    """The drive's share of tau_in is, sample by sample, the gravity torque of g := -a_root (the
    equivalence principle; computed through the gravity path, not the root-acceleration one)."""
    from servelib import dynamics

    r = arm14_designs["min_jerk"].result
    assert r.hip is not None and r.hip.h_impact == pytest.approx(r.model.r_hip_B[2], abs=0)
    T = float(r.t[-1])
    a = r.hip.a_root(r.t, T)
    still = dynamics.inverse_dynamics(r.model, r.body, r.q, r.qd, r.qdd)
    for i in np.linspace(0, len(r.t) - 1, 9).astype(int):
        tg = dynamics.inverse_dynamics(r.model, dataclasses.replace(r.body, g=-a[i]), r.q[i], r.qd[i], r.qdd[i]).tau_g
        assert np.abs(r.torques.tau_in[i] - still.tau_in[i] - tg[0]).max() <= 1e-9 * np.abs(r.torques.tau).max()
    assert np.array_equal(r.torques.tau_g, still.tau_g)
    # the paper's recipe (central differences) carries the drive too: it agrees with the exact path
    assert r.recipe_error < 1e-3


def test_the_hip_rises_from_the_knee_bend_and_the_racket_speed_at_impact_is_kept(arm14_designs):
    r = arm14_designs["min_jerk"].result
    hip = r.chain.points()["hip"][:, 2]
    assert hip[0] == pytest.approx(r.hip.h_start, abs=1e-12) and hip[-1] == pytest.approx(r.hip.h_impact, abs=1e-12)
    assert r.hip.h_impact >= r.model.standing_hip - 1e-9                 # no crouch at contact
    # at impact the hip is at rest, so the head's world velocity is the joints' J qd = v_racket
    assert np.abs(r.v_head[-1] - r.posture.racket.v_racket_W).max() < 1e-6


def test_torque_law_minimises_the_torques_with_the_drive(arm14_designs):
    """The torque law's own quadrature cost equals an independent Simpson integral of the torques
    that include the hip's acceleration (it would not if the law had ignored the drive)."""
    from servelib.laws.common import torque_integral

    r = arm14_designs["torque"].result
    lr = r.law_result
    assert lr.hip is r.hip
    from servelib.laws.common import LawSettings

    W = LawSettings.from_data(r.model).W
    with_drive, _, _ = torque_integral(r.model, r.body, lr, W)
    still, _, _ = torque_integral(r.model, r.body, dataclasses.replace(lr, hip=None), W)
    assert with_drive == pytest.approx(lr.cost, rel=1e-3)
    assert abs(still - lr.cost) > 10 * abs(with_drive - lr.cost)
