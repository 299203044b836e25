"""The vertical hip drive (servelib.hipdrive) against closed forms and finite differences."""

import numpy as np
import pytest

from servelib.errors import InputError
from servelib.hipdrive import HipDrive, hip_drive, knee_bend_drop
from servelib.kinematics import ChainModel


def test_min_jerk_profile_rests_at_both_ends_and_meets_its_heights():
    """h(0) = h0, h(T) = h1, h' = h'' = 0 at both ends (rest to rest), and h(T/2) is the midpoint
    (the quintic is odd about the middle)."""
    d = HipDrive(h_start=0.86, h_impact=1.30, T=0.3)
    h, hd, hdd = d.height(np.array([0.0, 0.15, 0.3]))
    assert h == pytest.approx([0.86, 1.08, 1.30], abs=1e-15)
    assert hd[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-15)
    assert hdd[[0, 2]] == pytest.approx([0.0, 0.0], abs=1e-12)
    # peak speed of the minimum-jerk profile: 15/8 (h1 - h0)/T at the middle (Flash & Hogan 1985)
    assert hd[1] == pytest.approx(15.0 / 8.0 * 0.44 / 0.3, rel=1e-14)


def test_derivatives_against_central_differences():
    d = HipDrive(h_start=0.9, h_impact=1.4, T=0.35)
    t = np.linspace(0.01, 0.34, 23)
    e = 1e-6
    h_p, hd_p, _ = d.height(t + e)
    h_m, hd_m, _ = d.height(t - e)
    _, hd, hdd = d.height(t)
    assert np.abs((h_p - h_m) / (2 * e) - hd).max() < 1e-7
    assert np.abs((hd_p - hd_m) / (2 * e) - hdd).max() < 1e-5


def test_net_rise_is_the_integral_of_the_speed():
    """The hip rises by h1 - h0: the integral of h' over [0, T] (Simpson on a fine grid)."""
    from scipy.integrate import simpson

    d = HipDrive(h_start=0.85, h_impact=1.25, T=0.3)
    t = np.linspace(0.0, 0.3, 2001)
    assert simpson(d.height(t)[1], x=t) == pytest.approx(0.40, rel=1e-12)
    assert simpson(d.height(t)[2], x=t) == pytest.approx(0.0, abs=1e-12)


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
    d = HipDrive(h_start=0.85, h_impact=1.25, T=0.3)
    t = np.linspace(0, 0.3, 7)
    a, s = d.a_root(t), d.shift(t)
    assert a.shape == s.shape == (7, 3)
    assert np.all(a[:, :2] == 0) and np.all(s[:, :2] == 0)
    assert s[-1, 2] == 0.0 and s[0, 2] == pytest.approx(-0.40, abs=1e-15)
    assert np.array_equal(a[:, 2], d.height(t)[2])


def test_the_drive_does_not_crouch_and_rejects_bad_input():
    m = ChainModel.from_data(chain="arm14")
    with pytest.raises(InputError, match="below the standing hip height"):
        hip_drive(m, h_standing=0.98, h_impact=0.90, T=0.3)
    with pytest.raises(InputError, match="T = 0 s is outside"):
        HipDrive(h_start=0.9, h_impact=1.0, T=0.0)
    d = hip_drive(m, h_standing=0.98, h_impact=1.30, T=0.3)
    assert d.h_start == pytest.approx(0.98 - knee_bend_drop(m), abs=1e-15)
    assert hip_drive(ChainModel.from_data(), 1.0, 1.3, 0.3) is None
