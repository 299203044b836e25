"""Figures of Section 5 (floor 5, artifacts): joint torques of the three serves, torque7..torque10.

:func:`torque_figure` draws the torque about one joint (N m) against ``s = t/T`` for the flat (red),
slice (green) and kick (blue) serves: the total ``tau`` solid, its inertial part ``tau_in`` dashed
and its gravitational part ``tau_g`` dotted (Sec. 5.3; line styles from
:data:`servelib.figures.style.TORQUE_LINESTYLES`). :func:`make_torque_figures` writes the paper's
four labels. On a chain other than the paper's, :func:`joint_torques` (``jointTorques``) draws every
joint, one panel each, grouped by body. The functions take :class:`servelib.dynamics.Torques` results and only draw.
Sign: ``tau_i`` is the torque the actuator at joint ``i`` exerts along ``+axis_i``.
"""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D

from servelib.dynamics import Torques
from servelib.errors import InputError
from servelib.provenance import provenance
from servelib.figures.body import joints_by_body
from servelib.figures.style import (SERVE_COLORS, SERVES, STYLE, TORQUE_LINESTYLES, figure, joint_grid, legends_above,
                                    save_figure)
from servelib.kinematics import N_JOINTS, ChainModel

#: The paper's torque figures: label -> joint (paper number) and what the caption says it is.
TORQUE_FIGURES = {"torque7": (7, "flexion/extension of the distal arm"),
                  "torque8": (8, "axial twist of the distal arm"),
                  "torque9": (9, "wrist flexion/extension"),
                  "torque10": (10, "wrist radial/ulnar deviation")}


def _check(results: dict, s: dict):
    serves = [k for k in SERVES if k in results]
    if not serves:
        raise InputError(f"results must hold Torques for at least one of {SERVES}, got keys {list(results)}")
    for k in serves:
        if not isinstance(results[k], Torques):
            raise InputError(f"results[{k!r}] must be a Torques, got {type(results[k]).__name__}")
        if np.shape(s[k]) != (results[k].tau.shape[0],):
            raise InputError(f"s[{k!r}] must have shape ({results[k].tau.shape[0]},), got {np.shape(s[k])}")
    return serves


def torque_figure(results: dict, s: dict, joint: int):
    """Torque about paper joint ``joint`` (1..12) for each serve; returns ``(fig, ax)``.

    ``results``: ``{serve: Torques}``; ``s``: ``{serve: s = t/T (N,)}``.
    """
    if int(joint) != joint or not 1 <= joint <= N_JOINTS:
        raise InputError(f"joint must be a paper joint number in [1, {N_JOINTS}], got {joint!r}")
    serves = _check(results, s)
    fig, ax = figure(width="single", aspect=0.75)
    i = int(joint) - 1
    for k in serves:
        r = results[k]
        for part, y in (("total", r.tau), ("inertial", r.tau_in), ("gravity", r.tau_g)):
            ax.plot(s[k], y[:, i], color=SERVE_COLORS[k], **TORQUE_LINESTYLES[part])
    ax.axhline(0.0, color="0.5", lw=0.5)
    h1 = [Line2D([], [], color=SERVE_COLORS[k], lw=1.4) for k in serves]
    h2 = [Line2D([], [], color="0.3", **TORQUE_LINESTYLES[p]) for p in ("total", "inertial", "gravity")]
    legends_above(fig, ax, (h1, serves), (h2, [r"total $\tau$", r"inertial $\tau_{in}$", r"gravity $\tau_g$"]))
    ax.set_xlabel(r"normalised time $s = t/T$ (1)")
    ax.set_ylabel(rf"torque $\tau_{{{joint}}}$ (N m)")
    ax.set_xlim(0, 1)
    return fig, ax


def joint_torques(results: dict, s: dict, model: ChainModel):
    """Fig. ``jointTorques``: the torque about every joint of ``model`` (N m) against ``s = t/T``,
    one panel per joint titled with its label (:attr:`ChainModel.labels`), one row per body
    (:func:`~servelib.figures.body.joints_by_body`); per serve (its colour) the total ``tau``, the
    inertial ``tau_in`` and the gravitational ``tau_g`` parts (Sec. 5.3, :data:`TORQUE_LINESTYLES`).

    ``results``: ``{serve: Torques}`` of shape ``(N, model.n_joints)``; ``s``: ``{serve: s (N,)}``.
    Returns ``(fig, panels)``, ``panels`` ``{joint number: Axes}``.
    """
    if not isinstance(model, ChainModel):
        raise InputError(f"model must be a ChainModel, got {type(model).__name__}")
    serves = _check(results, s)
    nj = model.n_joints
    for k in serves:
        if results[k].tau.shape[1] != nj:
            raise InputError(f"results[{k!r}] has {results[k].tau.shape[1]} joints; the chain {model.name!r} "
                             f"has {nj}")
    fig, panels = joint_grid(joints_by_body(model), dict(zip(range(1, nj + 1), model.labels)),
                             ylabel="torque (N m)", xlabel=r"$s = t/T$ (1)")
    for j, ax in panels.items():
        for k in serves:
            r = results[k]
            for part, y in (("total", r.tau), ("inertial", r.tau_in), ("gravity", r.tau_g)):
                ax.plot(s[k], y[:, j - 1], color=SERVE_COLORS[k], **TORQUE_LINESTYLES[part])
        ax.axhline(0.0, color="0.5", lw=0.5)
        ax.set_xlim(0, 1)
    h = [Line2D([], [], color=SERVE_COLORS[k], lw=1.4) for k in serves]
    h += [Line2D([], [], color="0.3", **TORQUE_LINESTYLES[p]) for p in ("total", "inertial", "gravity")]
    fig.legend(h, serves + [r"total $\tau$", r"inertial $\tau_{in}$", r"gravity $\tau_g$"],
               loc="outside upper center", ncols=len(h), fontsize=STYLE["legend.fontsize"], frameon=False,
               handlelength=2.2, columnspacing=1.2, borderpad=0.2)
    return fig, panels


def torque_figures(results: dict, s: dict, model: ChainModel | None = None) -> dict:
    """``{label: Figure}``, drawn, not saved: torque7..torque10 (:data:`TORQUE_FIGURES`) on the
    paper's chain (``model`` ``None`` or a chain shown with the paper's figures,
    ``presentation.figures``), ``jointTorques`` (:func:`joint_torques`) on any other chain."""
    if model is not None and not model.presentation.paper:
        return {"jointTorques": joint_torques(results, s, model)[0]}
    nj = {r.tau.shape[-1] for r in results.values() if isinstance(r, Torques)}
    if nj - {N_JOINTS}:
        raise InputError(f"results have {sorted(nj)} joints; pass the chain's model= for a chain other than "
                         f"the paper's {N_JOINTS} joints")
    return {label: torque_figure(results, s, joint)[0] for label, (joint, _) in TORQUE_FIGURES.items()}


def make_torque_figures(out_dir, results: dict, s: dict, *, mode: str = "paper",
                        model: ChainModel | None = None) -> list:
    """Write torque7..torque10 (``jointTorques`` on another chain; PDF + PNG) into ``out_dir``;
    returns the written paths."""
    prov = provenance()
    written = []
    for label, fig in torque_figures(results, s, model).items():
        written += save_figure(fig, out_dir, label, mode=mode, provenance=prov)
    return written
