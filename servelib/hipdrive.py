"""The hip drive: the hip height (and travel) as a prescribed function of time.

A chain whose file has a ``[hip_drive]`` table (``data/chains/arm14.toml``) does not reach the
contact height by crouching: at the trophy position (``t = 0``, the preparation posture) the knees
are bent by ``knee_flexion`` and the hip stands ``(L_thigh + L_shank)(1 - cos(kappa / 2))`` below
its standing height (thigh and shank each tilted by half the knee angle, the foot flat); the leg
drive then lifts it to the impact posture's hip height ``h1`` (the inverse kinematics' own, at or
above standing) at ``t = T`` along the minimum-jerk profile (Flash & Hogan 1985)

    h(t) = h0 + (h1 - h0) (10 s^3 - 15 s^4 + 6 s^5),   s = t / T,

at rest at both ends. A chain file may also state a horizontal ``travel`` ``(d_x, d_y)`` of the
hip from the trophy position to impact (the step into the court, ``hip_drive.travel``): the hip's
horizontal position follows the same profile, ``x(t) = x1 - d (1 - p(s))`` with
``p(s) = 10 s^3 - 15 s^4 + 6 s^5``, arriving at the impact posture's hip at ``t = T``. The drive
enters the dynamics as the prescribed acceleration of the chain's root,
``a_root = (d_x p''/T^2, d_y p''/T^2, h''(t))`` (:func:`servelib.dynamics.inverse_dynamics`), and the
drawings and recordings as a shift of every point by the hip's offset from its impact position.

Units: m, s. Times may be any shape; outputs have the shape of ``t`` (``a_root``: ``t.shape + (3,)``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from servelib.errors import InputError, as_finite_array, check_range
from servelib.kinematics import ChainModel, ChainState, load_chain


@dataclass(frozen=True)
class HipDrive:
    """A prescribed hip motion from ``h_start`` (t = 0) to ``h_impact`` (t = T), m, with a
    horizontal ``travel`` ``(d_x, d_y)`` (m, body frame: x racket side, y toward the net) over the
    same time (zero: a vertical drive); the duration ``T`` (s) is the swing's, passed to each method."""

    h_start: float
    h_impact: float
    travel: tuple = (0.0, 0.0)

    def __post_init__(self):
        for name in ("h_start", "h_impact"):
            check_range(name, getattr(self, name), 0.0, 3.0, "m", lo_open=True)
        d = as_finite_array("travel", self.travel, (2,))
        for k, v in zip("xy", d):
            check_range(f"travel_{k}", float(v), -TRAVEL_MAX, TRAVEL_MAX, "m")
        object.__setattr__(self, "travel", (float(d[0]), float(d[1])))

    def _profile(self, t, T: float):
        """``p(s), p'(s)/T, p''(s)/T^2`` of the minimum-jerk profile (1, 1/s, 1/s^2)."""
        T = check_range("T", T, 0.0, None, "s", lo_open=True)
        t = as_finite_array("t", t)
        s = np.clip(t / T, 0.0, 1.0)
        inside = (t >= 0.0) & (t <= T)
        p = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
        pd = np.where(inside, 30.0 * s**2 * (1.0 - s) ** 2 / T, 0.0)
        pdd = np.where(inside, 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s) / T**2, 0.0)
        return p, pd, pdd

    def _moving(self) -> bool:
        return self.travel != (0.0, 0.0)

    def _with_travel(self, out, p):
        """``out`` (``(..., 3)``, vertical filled) with the horizontal components ``travel * p``."""
        if self._moving():
            out[..., 0] = self.travel[0] * p
            out[..., 1] = self.travel[1] * p
        return out

    def height(self, t, T: float):
        """``(h, h', h'')`` at times ``t`` (s) of a swing of duration ``T`` (s): m, m/s, m/s^2;
        constant outside ``[0, T]``."""
        T = check_range("T", T, 0.0, None, "s", lo_open=True)
        t = as_finite_array("t", t)
        s = np.clip(t / T, 0.0, 1.0)
        inside = (t >= 0.0) & (t <= T)
        dh = self.h_impact - self.h_start
        h = self.h_start + dh * s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
        hd = np.where(inside, dh / T * 30.0 * s**2 * (1.0 - s) ** 2, 0.0)
        hdd = np.where(inside, dh / T**2 * 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s), 0.0)
        return h, hd, hdd

    def a_root(self, t, T: float) -> np.ndarray:
        """World acceleration of the root (hip), ``t.shape + (3,)``, m/s^2: ``(0, 0, h'')``."""
        return self._with_travel(_vertical(self.height(t, T)[2]), self._profile(t, T)[2])

    def shift(self, t, T: float) -> np.ndarray:
        """Offset of every chain point from the impact posture, ``t.shape + (3,)``, m: the hip's
        position at ``t`` less its position at impact."""
        return self._with_travel(_vertical(self.height(t, T)[0] - self.h_impact), self._profile(t, T)[0] - 1.0)

    def velocity(self, t, T: float) -> np.ndarray:
        """World velocity of the hip, ``t.shape + (3,)``, m/s: ``(d_x p', d_y p', h')``."""
        return self._with_travel(_vertical(self.height(t, T)[1]), self._profile(t, T)[1])

    def as_dict(self, T: float) -> dict:
        """JSON-ready summary: start and impact heights (m), rise (m), peak speed (m/s) and peak
        upward acceleration (m/s^2) of the drive over a swing of duration ``T``."""
        dh = self.h_impact - self.h_start
        out = {"profile": "min_jerk", "h_start_m": self.h_start, "h_impact_m": self.h_impact, "rise_m": dh,
               "peak_speed_m_s": 15.0 / 8.0 * dh / T, "peak_acceleration_m_s2": 10.0 / np.sqrt(3.0) * dh / T**2}
        if self._moving():
            out["travel_m"] = list(self.travel)
        return out


#: Largest horizontal hip travel accepted, m (a step of the size of the player's legs).
TRAVEL_MAX = 2.0


def _vertical(z):
    out = np.zeros(np.shape(z) + (3,))
    out[..., 2] = z
    return out


def knee_bend_drop(model: ChainModel) -> float | None:
    """How far the trophy knee bend lowers the hip below standing, m, or ``None`` when the chain
    has no ``[hip_drive]``: ``(L_thigh + L_shank)(1 - cos(kappa / 2))``, the legs scaled with the
    player (the model's standing hip height over the chain file's)."""
    spec = load_chain(model.name)
    if "hip_drive.knee_flexion" not in spec:
        return None
    kappa = np.deg2rad(spec.number("hip_drive.knee_flexion", "deg", 0.0, 150.0))
    legs = spec.number("hip_drive.thigh", "m", 0.0, 1.0, lo_open=True) + \
        spec.number("hip_drive.shank", "m", 0.0, 1.0, lo_open=True)
    spec.string("hip_drive.profile", ("min_jerk",))
    scale = _standing(model) / spec.number("lengths.hip_height", "m", 0.0, 2.5, lo_open=True)
    return float(legs * scale * (1.0 - np.cos(0.5 * kappa)))


def _standing(model: ChainModel) -> float:
    return float(model.r_hip_B[2] if model.standing_hip is None else model.standing_hip)


def drive_for(model: ChainModel) -> HipDrive | None:
    """The hip drive of ``model``, a chain at its impact posture's hip (``r_hip_B``, e.g.
    :func:`servelib.ik.model_at_hip`) with its player's ``standing_hip``; ``None`` when the chain
    has no ``[hip_drive]``. The drive starts ``knee_bend_drop`` below standing."""
    drop = knee_bend_drop(model)
    if drop is None:
        return None
    h_standing, h_impact = _standing(model), float(model.r_hip_B[2])
    if h_impact < h_standing - 1e-9:
        raise InputError(f"h_impact = {h_impact:.3f} m is below the standing hip height {h_standing:.3f} m: "
                         "the hip drive lifts the hip from the knee bend, it does not crouch")
    return HipDrive(h_start=h_standing - drop, h_impact=h_impact, travel=travel_for(model))


def travel_for(model: ChainModel) -> tuple:
    """The horizontal hip travel ``(d_x, d_y)`` from the trophy position to impact (m) the chain
    file states (``hip_drive.travel``), scaled with the player as the legs are; ``(0, 0)`` when it
    states none."""
    spec = load_chain(model.name)
    if "hip_drive.travel" not in spec:
        return (0.0, 0.0)
    d = spec.array("hip_drive.travel", "m", (2,), -TRAVEL_MAX, TRAVEL_MAX)
    scale = _standing(model) / spec.number("lengths.hip_height", "m", 0.0, 2.5, lo_open=True)
    return (float(d[0] * scale), float(d[1] * scale))


def shifted_state(state: ChainState, drive: HipDrive | None, t, T: float) -> ChainState:
    """``state`` (forward kinematics of samples at times ``t``, batch ``(N,)``) with every point
    moved by the drive's shift (the hip's offset from its impact position): the posture drawn and recorded where
    the hip is at each time (rotations and axes unchanged). ``drive`` ``None``: ``state`` itself."""
    if drive is None:
        return state
    d = drive.shift(t, T)
    return dataclasses.replace(state, o_joint=state.o_joint + d[:, None, :], o_body=state.o_body + d[:, None, :],
                               r_head_W=state.r_head_W + d)
