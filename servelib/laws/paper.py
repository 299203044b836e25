"""The paper's law (Sec. 4): the cubic of Eq. 22 per joint, solved through its KKT system (Sec. 4.3).

A thin wrapper of :func:`servelib.trajectory.plan_swing` (closed form, cross-checked by cvxpy/OSQP)
and, when ``T`` is not given, :func:`servelib.trajectory.choose_T` (the rule of
``data/trajectory.toml``). The pipeline plans its default swing here (with ``sweep=True``: the
residual check over the T grid of Sec. 4.3, :func:`servelib.trajectory.sweep_T`, joins the
result's ``info``).
"""

from __future__ import annotations

import dataclasses

from servelib import trajectory
from servelib.laws.common import check_inputs, finish


def plan(model, q_initial, q_final, v_target, T=None, *, settings, traj, body=None, cross_check=True,
         sweep=False, **_):
    """The cubic from ``q_initial`` to ``q_final`` reaching ``v_target`` at ``T`` (s; ``None``: choose_T).

    Cost: the paper's objective ``|c1|^2 + |c2|^2`` (rad^2). ``info``: ``trajectory`` (the
    :class:`~servelib.trajectory.Trajectory`, with its KKT residual and multipliers), ``swing_time``
    (the :class:`~servelib.trajectory.SwingTime`; with a given ``T`` it is the rule's record with
    ``rule = "requested"`` when ``sweep`` is true, else ``None``), ``agreement`` (closed form vs
    OSQP, ``None`` without ``cross_check``) and ``sweep`` (the :class:`~servelib.trajectory.TSweep`
    of the residual over ``traj.sweep_T`` when ``sweep`` is true, else ``None``).
    """
    qI, qF, v, J, free = check_inputs(model, q_initial, q_final, v_target, traj.free)
    choice = None
    if T is None or sweep:
        choice = trajectory.choose_T(model, q_initial, q_final, v_target, traj)
    if T is not None and choice is not None:
        Q0, Q1, Q2 = choice.effort_coefficients
        choice = dataclasses.replace(choice, T=float(T), at_bound=False, rule="requested",
                                     effort=float(Q0 / T + Q1 + Q2 * T))
    T = T if choice is None else choice.T
    swing = trajectory.plan_swing(model, q_initial, q_final, v_target, T, traj, cross_check=cross_check)
    grid = None if not sweep else trajectory.sweep_T(model, q_initial, q_final, v_target, traj.sweep_T, free=traj.free)
    return finish("paper", swing.T, qI, qF, v, J, lambda t: trajectory.evaluate(swing, t), swing.extrapolation,
                  solver="closed form KKT (cross-checked by cvxpy/OSQP)", status=swing.kkt.status,
                  tolerances={"osqp_eps_abs": traj.osqp_eps_abs, "osqp_eps_rel": traj.osqp_eps_rel,
                              "agreement_rtol": trajectory.AGREEMENT_RTOL},
                  iterations=0, cost=swing.kkt.objective, cost_name="|c1|^2 + |c2|^2 (rad^2), Sec. 4.3",
                  info={"trajectory": swing, "swing_time": choice, "agreement": swing.agreement, "sweep": grid})
