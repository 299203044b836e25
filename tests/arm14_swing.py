"""An arm14 swing for the view tests (tests/test_views_arm14.py, tests/test_figures.py).

Two postures of the anatomical chain (data/chains/arm14.toml) joined by a minimum-jerk
interpolation, q(s) = q0 + (q1 - q0)(10 s^3 - 15 s^4 + 6 s^5) (Flash & Hogan 1985, J. Neurosci.
5(7):1688-1703), with its exact rates; torques from servelib.dynamics.inverse_dynamics on the
chain's bodies (BodyParams.from_data: de Leva's segments). The ball flight is a vacuum parabola
from the head at impact; the ghost (forward-dynamics replay) is the swing with a drift. Only the
views are tested with these: the numbers need to be a real chain's, not a real serve's.
"""

from __future__ import annotations

import numpy as np

from servelib import dynamics, trajectory
from servelib.kinematics import ChainModel, forward_kinematics, head_jacobian
from servelib.recording import ServeRecordingData

MODEL = ChainModel.from_data(chain="arm14")
#: Preparation (trunk turned away, arm abducted, elbow flexed, shoulder externally rotated) and
#: impact (arm overhead, elbow nearly straight, forearm pronated), deg, joint order of arm14.
Q0_DEG = np.array([-40, 15, -10, -10, 10, 0, 90, -60, 100, 0, -30, 0, 50, 30], dtype=float)
Q1_DEG = np.array([20, -10, 20, 10, 15, 30, 160, 20, 10, 60, 10, 10, 50, 30], dtype=float)
G = 9.81          # m/s^2, the test gravity and flight
T_SWING = 0.3     # s
N_SAMPLES = 61
BALL_RADIUS = 0.0335  # m


def min_jerk(t, T: float, q0, q1):
    """q, qd, qdd (rad, rad/s, rad/s^2) of the minimum-jerk interpolation at times ``t`` (s)."""
    s = np.asarray(t, dtype=float)[:, None] / T
    dq = np.asarray(q1) - np.asarray(q0)
    h = 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5
    hd = (30 * s ** 2 - 60 * s ** 3 + 30 * s ** 4) / T
    hdd = (60 * s - 180 * s ** 2 + 120 * s ** 3) / T ** 2
    return q0 + dq * h, dq * hd, dq * hdd


def swing(scale: float = 1.0):
    """``(t, s, q, qd, torques)`` of the test swing (``scale`` shrinks the motion, for a second serve)."""
    q0 = np.deg2rad(Q0_DEG)
    q1 = q0 + scale * (np.deg2rad(Q1_DEG) - q0)
    t = np.linspace(0.0, T_SWING, N_SAMPLES)
    q, qd, qdd = min_jerk(t, T_SWING, q0, q1)
    return t, t / T_SWING, q, qd, dynamics.inverse_dynamics(MODEL, dynamics.BodyParams.from_data(MODEL), q, qd, qdd)


def snapshots(s_snap, scale: float = 1.0) -> trajectory.Snapshots:
    """:class:`servelib.trajectory.Snapshots` of the test swing at the normalised times ``s_snap``."""
    q0 = np.deg2rad(Q0_DEG)
    q1 = q0 + scale * (np.deg2rad(Q1_DEG) - q0)
    s_snap = np.asarray(s_snap, dtype=float)
    q, qd, _ = min_jerk(s_snap * T_SWING, T_SWING, q0, q1)
    st = forward_kinematics(MODEL, q)
    return trajectory.Snapshots(s_snap, q, st, np.einsum("kij,kj->ki", head_jacobian(MODEL, st), qd))


def recording_data(scale: float = 1.0, launch=(0.0, 30.0, -3.0), ghost: bool = False) -> ServeRecordingData:
    """The swing as :class:`~servelib.recording.ServeRecordingData` of the arm14 model, with a
    vacuum flight from the head at impact (launch velocity ``launch`` m/s, court frame) and, with
    ``ghost``, a replay: the swing at 2 ms steps drifting 1e-3 rad/s from restarts every 30 ms."""
    t, _, q, qd, tau = swing(scale)
    st = forward_kinematics(MODEL, q)
    v = np.einsum("nij,nj->ni", head_jacobian(MODEL, st), qd)
    r0 = st.r_head_W[-1] + MODEL.server_position_C
    vb = np.asarray(launch, dtype=float)
    tb = (vb[2] + np.sqrt(vb[2] ** 2 + 2 * G * (r0[2] - BALL_RADIUS))) / G
    bt = np.linspace(0.0, 1.05 * tb, 25)
    br = r0 + vb * bt[:, None] - 0.5 * G * np.outer(bt ** 2, [0, 0, 1])
    bp = r0 + vb * tb
    bp[2] = 0.0
    return ServeRecordingData(t=t, q=q, tau=tau.tau, tau_in=tau.tau_in, tau_g=tau.tau_g, chain=st,
                              racket_velocity=v, ball_t=bt, ball_r=br, server_position=MODEL.server_position_C,
                              ball_v=vb - G * np.outer(bt, [0, 0, 1]), ball_radius=BALL_RADIUS, bounce_time=tb,
                              bounce_point=bp, model=MODEL, **(_ghost(scale) if ghost else {}))


def _ghost(scale: float) -> dict:
    q0 = np.deg2rad(Q0_DEG)
    q1 = q0 + scale * (np.deg2rad(Q1_DEG) - q0)
    gt = np.linspace(0.0, T_SWING, 151)
    restarts = np.arange(0.0, T_SWING - 1e-9, 0.03)
    last = restarts[np.searchsorted(restarts, gt, side="right") - 1]
    gq = min_jerk(gt, T_SWING, q0, q1)[0] + 1e-3 * (gt - last)[:, None]
    return dict(ghost_t=gt, ghost_q=gq, ghost_chain=forward_kinematics(MODEL, gq), ghost_restarts=restarts,
                ghost_q_error=1e-3 * 0.03)


def figures(serves=("flat", "kick")) -> dict:
    """``{label: Figure}`` of the figures ``servelib serve`` writes, for the test swing of each
    serve (the second serve a smaller motion): ``jointAngles``, ``<serve>Serve3D``, ``jointTorques``."""
    from servelib.figures import dynamics as fig_dyn
    from servelib.figures import trajectory as fig_traj

    scales = dict(zip(serves, (1.0, 0.85, 0.7)))
    runs = {k: swing(scales[k]) for k in serves}
    s_snap = np.array([0.0, 0.3, 0.5, 0.7, 0.85, 1.0])
    snaps = {k: snapshots(s_snap, scales[k]) for k in serves}
    paths = {k: snapshots(np.linspace(0, 1, 41), scales[k]).state.r_head_W for k in serves}
    label, fig = fig_traj.angle_figure({k: (r[1], r[2]) for k, r in runs.items()}, MODEL)
    figs = {label: fig}
    vmax = max(float(np.max(np.linalg.norm(sn.v_head, axis=-1))) for sn in snaps.values())
    for k, sn in snaps.items():
        figs[fig_traj.LABELS_3D[k]] = fig_traj.serve3d(sn, k, v_scale=fig_traj.VELOCITY_ARROW / vmax,
                                                       path=paths[k])[0]
    figs.update(fig_dyn.torque_figures({k: r[4] for k, r in runs.items()}, {k: r[1] for k, r in runs.items()},
                                       MODEL))
    return figs
