"""Trajectory laws from the preparation posture theta^I to the impact posture theta^f.

Every law meets ``q(0) = theta^I``, ``q(T) = theta^f`` and the impact racket velocity
``J(theta^f) dq/dt(T) = v_racket`` (Eq. 25 of the paper), with theta11, theta12 frozen (the free mask
of :class:`servelib.trajectory.TrajectoryParams`, Sec. 4), and returns a
:class:`~servelib.laws.common.LawResult` (``law``, ``T``, ``evaluate(t) -> (q, qd, qdd)``, residuals,
solver, status, tolerances, iterations, cost):

``paper``     the cubic of Sec. 4 (Eq. 22, KKT of Sec. 4.3), :func:`servelib.trajectory.plan_swing`;
``min_jerk``  minimum ``int |q'''|^2 dt`` from rest (Flash & Hogan 1985), closed-form KKT;
``effort``    minimum ``int qdd' M(q_ref) qdd dt`` from rest, a B-spline QP with the ranges of motion
              and joint-speed caps (OSQP; Clarabel cross-check);
``torque``    minimum ``int tau' W tau dt`` with the exact inverse dynamics of Sec. 5, Gauss-Newton
              sequential QP under the same limits;
``predictive`` minimum ``int sum a^2 dt`` of joint torque generators (no speed caps) from rest
              through impact (its time chosen) and a follow-through, direct collocation
              (CasADi + IPOPT), :mod:`servelib.laws.predictive`.

``T`` is the time from theta^I to impact (s); a law given ``T=None`` chooses it (``paper``: the
rule of ``data/trajectory.toml``; the others: the least own cost on the ``data/laws.toml`` window).
"""

from __future__ import annotations

import dataclasses

from servelib.errors import InputError
from servelib.laws import effort, min_jerk, paper, predictive, torque
from servelib.laws.common import LawResult, LawSettings, torque_integral
from servelib.kinematics import ChainModel
from servelib.trajectory import TrajectoryParams

#: Registry: law name -> planning function, the laws every law comparison runs (on every chain).
LAWS = {"paper": paper.plan, "min_jerk": min_jerk.plan, "effort": effort.plan, "torque": torque.plan}
#: Every law :func:`plan` accepts: :data:`LAWS` and the predictive law, which needs the chain's
#: torque generators (its file's ``[actuators]``) and is run on request only.
ALL_LAWS = {**LAWS, "predictive": predictive.plan}
DEFAULT_LAW = "paper"

__all__ = ["LAWS", "ALL_LAWS", "DEFAULT_LAW", "LawResult", "LawSettings", "plan", "torque_integral"]


def plan(law: str, model, q_initial, q_final, v_target, T=None, *, settings: LawSettings | None = None,
         traj: TrajectoryParams | None = None, body=None, hip=None, **options) -> LawResult:
    """Plan the swing ``q_initial -> q_final`` (rad, (12,)) reaching ``v_target`` (m/s) at impact.

    Parameters
    ----------
    law : str
        One of :data:`ALL_LAWS`.
    model : ChainModel
        The chain (with the hip the IK chose).
    T : float or None
        Duration, s; ``None``: the law chooses it.
    settings : LawSettings, optional
        Default ``LawSettings.from_data(model, traj=traj)``.
    traj : TrajectoryParams, optional
        Free mask (and, for ``paper``, the cubic's settings); default ``TrajectoryParams.from_data()``.
    body : BodyParams, optional
        Mass properties for ``effort``, ``torque`` (default from ``data/body.toml``).
    hip : HipDrive, optional
        The chain's prescribed vertical hip drive (:func:`servelib.hipdrive.drive_for`): the
        ``torque`` law minimises the torques that include its acceleration, and the result carries
        it (:attr:`LawResult.hip`) for every later torque. ``None``: a still hip.
    options
        Law-specific keywords (``segments``, ``cross_check``, ``final_acceleration``).
    """
    if law not in ALL_LAWS:
        raise InputError(f"law must be one of {tuple(ALL_LAWS)}, got {law!r}")
    if traj is None:
        traj = TrajectoryParams.for_model(model) if isinstance(model, ChainModel) else TrajectoryParams.from_data()
    settings = settings if settings is not None else LawSettings.from_data(model, traj=traj)
    if hip is not None:
        options["hip"] = hip
    res = ALL_LAWS[law](model, q_initial, q_final, v_target, T, settings=settings, traj=traj, body=body, **options)
    return res if hip is None else dataclasses.replace(res, hip=hip)
