"""The vertical hip drive: the hip height as a prescribed function of time.

A chain whose file has a ``[hip_drive]`` table (``data/chains/arm14.toml``) does not reach the
contact height by crouching: at the trophy position (``t = 0``, the preparation posture) the knees
are bent by ``knee_flexion`` and the hip stands ``(L_thigh + L_shank)(1 - cos(kappa / 2))`` below
its standing height (thigh and shank each tilted by half the knee angle, the foot flat); the leg
drive then lifts it to the impact posture's hip height ``h1`` (the inverse kinematics' own, at or
above standing) at ``t = T`` along the minimum-jerk profile (Flash & Hogan 1985)

    h(t) = h0 + (h1 - h0) (10 s^3 - 15 s^4 + 6 s^5),   s = t / T,

at rest at both ends. The drive enters the dynamics as the prescribed acceleration of the chain's
root, ``a_root = (0, 0, h''(t))`` (:func:`servelib.dynamics.inverse_dynamics`), and the drawings
and recordings as a vertical shift of every point by ``h(t) - h1``.

Units: m, s. Times may be any shape; outputs have the shape of ``t`` (``a_root``: ``t.shape + (3,)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from servelib.errors import InputError, as_finite_array, check_range
from servelib.kinematics import ChainModel, load_chain


@dataclass(frozen=True)
class HipDrive:
    """A prescribed vertical hip motion from ``h_start`` (t = 0) to ``h_impact`` (t = T), m."""

    h_start: float
    h_impact: float
    T: float

    def __post_init__(self):
        check_range("T", self.T, 0.0, None, "s", lo_open=True)
        for name in ("h_start", "h_impact"):
            check_range(name, getattr(self, name), 0.0, 3.0, "m", lo_open=True)

    def height(self, t):
        """``(h, h', h'')`` at times ``t`` (s): m, m/s, m/s^2; constant outside ``[0, T]``."""
        t = as_finite_array("t", t)
        s = np.clip(t / self.T, 0.0, 1.0)
        inside = (t >= 0.0) & (t <= self.T)
        dh = self.h_impact - self.h_start
        h = self.h_start + dh * s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
        hd = np.where(inside, dh / self.T * 30.0 * s**2 * (1.0 - s) ** 2, 0.0)
        hdd = np.where(inside, dh / self.T**2 * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s), 0.0)
        return h, hd, hdd

    def a_root(self, t) -> np.ndarray:
        """World acceleration of the root (hip), ``t.shape + (3,)``, m/s^2: ``(0, 0, h'')``."""
        _, _, hdd = self.height(t)
        out = np.zeros(np.shape(hdd) + (3,))
        out[..., 2] = hdd
        return out

    def shift(self, t) -> np.ndarray:
        """Vertical offset of every chain point from the impact posture, ``t.shape + (3,)``, m."""
        h, _, _ = self.height(t)
        out = np.zeros(np.shape(h) + (3,))
        out[..., 2] = h - self.h_impact
        return out


def knee_bend_drop(model: ChainModel) -> float | None:
    """How far the trophy knee bend lowers the hip below standing, m, or ``None`` when the chain
    has no ``[hip_drive]``: ``(L_thigh + L_shank)(1 - cos(kappa / 2))``."""
    spec = load_chain(model.name)
    if "hip_drive.knee_flexion" not in spec:
        return None
    kappa = np.deg2rad(spec.number("hip_drive.knee_flexion", "deg", 0.0, 150.0))
    legs = spec.number("hip_drive.thigh", "m", 0.0, 1.0, lo_open=True) + \
        spec.number("hip_drive.shank", "m", 0.0, 1.0, lo_open=True)
    spec.string("hip_drive.profile", ("min_jerk",))
    return float(legs * (1.0 - np.cos(0.5 * kappa)))


def hip_drive(model: ChainModel, h_standing: float, h_impact: float, T: float,
              length_scale: float = 1.0) -> HipDrive | None:
    """The hip drive of ``model`` for a swing of duration ``T`` (s) ending with the hip at
    ``h_impact`` (m), from the knee bend below ``h_standing`` (m); ``None`` when the chain has no
    ``[hip_drive]``. ``length_scale`` scales the leg lengths with the player's stature."""
    drop = knee_bend_drop(model)
    if drop is None:
        return None
    if h_impact < h_standing - 1e-9:
        raise InputError(f"h_impact = {h_impact:.3f} m is below the standing hip height {h_standing:.3f} m: "
                         "the hip drive lifts the hip from the knee bend, it does not crouch")
    return HipDrive(h_start=h_standing - drop * length_scale, h_impact=float(h_impact), T=float(T))
