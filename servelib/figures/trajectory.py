"""Figures of Section 4 (floor 5, artifacts): joint-angle histories, the swing kinograms, the T sweep.

* :func:`angle7to10` - Fig. ``Angle7To10``: theta_7..theta_10 (degrees) against ``s = t/T`` for the
  three serves (flat red, slice green, kick blue; theta_7 thin solid, theta_8 thin dotted, theta_9
  thick solid, theta_10 thick dashed, as the caption says).
* :func:`joint_angles` - Fig. ``jointAngles`` of any chain: every joint angle, one panel per joint
  (titled with the chain's joint label), one row per body; :func:`angle_figure` picks it or
  Angle7To10 by the chain.
* :func:`serve3d` - Figs. ``flatServe3D``, ``sliceServe3D``, ``kickServe3D``: the chain at several
  ``s`` from preparation to impact, one panel each, same view and equal axis scales, with the
  racket-face normal ``n`` and the racket-head velocity ``v`` at the head and the court direction
  (+y toward the net) marked on the ground.
* :func:`tsweep` - Fig. ``TSweep`` (ours): residual, objective and kinetic effort against ``T``.

Every function takes stage results (sampled trajectories, :class:`~servelib.trajectory.Snapshots`,
:class:`~servelib.trajectory.TSweep`) and only draws. Body frame of Sec. 2, metres.
"""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from servelib.precision import roundoff_bound
from servelib.errors import InputError
from servelib.figures.body import RacketFace, draw_chain, face_outline, joints_by_body, sample, set_equal_3d
from servelib.provenance import provenance
from servelib.figures.style import (ANGLE_LINESTYLES, SERVE_COLORS, SERVES, STYLE, figure, joint_grid, legends_above,
                                    save_figure)
from servelib.kinematics import N_JOINTS, ChainModel

#: Plot length (m) of the unit racket-normal arrow, and of the largest velocity arrow of a figure.
NORMAL_ARROW = 0.35
VELOCITY_ARROW = 0.55
#: Length (m) of the '+y: toward the net' arrow on the ground.
COURT_ARROW = 0.5
#: View of all kinograms (degrees): elevation, azimuth.
VIEW = (15.0, -30.0)
#: Colour of the racket-head velocity arrow.
V_COLOR = "#ff7f0e"
LABELS_3D = {"flat": "flatServe3D", "slice": "sliceServe3D", "kick": "kickServe3D"}


def angle7to10(samples: dict):
    """Fig. Angle7To10. ``samples``: ``{serve: (s (n,), q (n, 12) rad)}``; returns ``(fig, ax)``."""
    fig, ax = figure(width="single", aspect=0.8)
    for serve in SERVES:
        if serve not in samples:
            continue
        s, q = samples[serve]
        q = np.asarray(q)
        if q.ndim != 2 or q.shape[1] != N_JOINTS or len(s) != q.shape[0]:
            raise InputError(f"samples[{serve!r}] must be (s (n,), q (n, {N_JOINTS}) rad), "
                             f"got {np.shape(s)}, {q.shape}")
        for j, style in ANGLE_LINESTYLES.items():
            ax.plot(s, np.rad2deg(q[:, j - 1]), color=SERVE_COLORS[serve], **style)
    # legends: colours = serves, line styles = joints
    h1 = [Line2D([], [], color=SERVE_COLORS[k], lw=1.4) for k in SERVES if k in samples]
    h2 = [Line2D([], [], color="0.3", **ANGLE_LINESTYLES[j]) for j in ANGLE_LINESTYLES]
    legends_above(fig, ax, (h1, [k for k in SERVES if k in samples]),
                  (h2, [rf"$\theta_{{{j}}}$" for j in ANGLE_LINESTYLES]))
    ax.set_xlabel(r"normalised time $s = t/T$ (1)")
    ax.set_ylabel("joint angle (deg)")
    ax.set_xlim(0, 1)
    return fig, ax


def _check_model(model) -> None:
    if not isinstance(model, ChainModel):
        raise InputError(f"model must be a ChainModel, got {type(model).__name__}")


def joint_angles(samples: dict, model: ChainModel):
    """Fig. ``jointAngles``: every joint angle of ``model`` (degrees) against ``s = t/T``, one panel
    per joint titled with its label (:attr:`ChainModel.labels`), one row per body
    (:func:`~servelib.figures.body.joints_by_body`), the serves in their colours.

    ``samples``: ``{serve: (s (n,), q (n, model.n_joints) rad)}``. The paper's chain has its own
    figure of the arm joints, :func:`angle7to10`. Returns ``(fig, panels)``, ``panels``
    ``{joint number: Axes}``.
    """
    _check_model(model)
    nj = model.n_joints
    serves = [k for k in SERVES if k in samples]
    if not serves:
        raise InputError(f"samples must hold at least one of {SERVES}, got {list(samples)}")
    fig, panels = joint_grid(joints_by_body(model), dict(zip(range(1, nj + 1), model.labels)),
                             ylabel="angle (deg)", xlabel=r"$s = t/T$ (1)")
    for serve in serves:
        s, q = samples[serve]
        q = np.asarray(q)
        if q.ndim != 2 or q.shape[1] != nj or len(s) != q.shape[0]:
            raise InputError(f"samples[{serve!r}] must be (s (n,), q (n, {nj}) rad) for the chain "
                             f"{model.name!r}, got {np.shape(s)}, {q.shape}")
        for j, ax in panels.items():
            ax.plot(s, np.rad2deg(q[:, j - 1]), color=SERVE_COLORS[serve], lw=1.2)
    for ax in panels.values():
        ax.set_xlim(0, 1)
    fig.legend([Line2D([], [], color=SERVE_COLORS[k], lw=1.4) for k in serves], serves, loc="outside upper center",
               ncols=len(serves), fontsize=STYLE["legend.fontsize"], frameon=False, handlelength=2.2,
               columnspacing=1.2, borderpad=0.2)
    return fig, panels


def serve3d(snaps, serve: str, *, v_scale: float | None = None, ncols: int = 3, path=None):
    """Kinogram of one serve: one 3-D panel per ``snaps.s``.

    Parameters
    ----------
    snaps : servelib.trajectory.Snapshots
        Postures, FK states and head velocities at the normalised times ``snaps.s``.
    serve : {"flat", "slice", "kick"}
        Colour and title.
    v_scale : float, optional
        Plot metres per m/s of the velocity arrow; default ``VELOCITY_ARROW / max |v|``.
    ncols : int
        Panels per row.
    path : array (n, 3), optional
        Racket-head path over the whole swing (m), drawn dotted in every panel.

    Returns
    -------
    (fig, axes)
    """
    if serve not in SERVE_COLORS:
        raise InputError(f"serve must be one of {SERVES}, got {serve!r}")
    k = len(snaps.s)
    nrows = int(np.ceil(k / ncols))
    vmax = float(np.max(np.linalg.norm(snaps.v_head, axis=-1)))
    v_scale = VELOCITY_ARROW / vmax if v_scale is None else float(v_scale)
    # the constrained layout does not see the labels of 3-D axes: place the panels by hand
    fig, axes = figure(nrows, ncols, width="double", aspect=0.27 * nrows + 0.06, layout=None,
                       subplot_kw={"projection": "3d"})
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.08 / nrows, top=1.0 - 0.04 / nrows, wspace=0.0, hspace=0.0)
    axes = np.atleast_1d(axes).ravel()
    face = RacketFace.from_data()
    st = snaps.state
    pts = [np.array(list(sample(st, (i,)).points().values())) for i in range(k)]
    pts += [face_outline(sample(st, (i,)), face) for i in range(k)]
    heads = st.r_head_W
    pts += [heads + NORMAL_ARROW * st.n_rkt_W, heads + v_scale * snaps.v_head]
    hip = st.o_body[0, 0]
    pts.append(np.array([[hip[0], hip[1], 0.0], [hip[0], hip[1] + COURT_ARROW, 0.0]]))
    if path is not None:
        path = np.asarray(path, dtype=float)
        if path.ndim != 2 or path.shape[1] != 3 or not np.all(np.isfinite(path)):
            raise InputError(f"path must be a finite (n, 3) array of head positions in m, got {path.shape}")
        pts.append(path)
    allp = np.vstack(pts)
    col = SERVE_COLORS[serve]
    for i, ax in enumerate(axes):
        if i >= k:
            ax.set_axis_off()
            continue
        draw_chain(ax, st, index=(i,), color=col, face=face, lw=1.6, arrow_labels=False,
                   arrows={"v": (v_scale * snaps.v_head[i], V_COLOR), "n": (NORMAL_ARROW * st.n_rkt_W[i], "k")})
        if path is not None:
            ax.plot(*path.T, ":", color="0.5", lw=0.7)
        ax.quiver(hip[0], hip[1], 0.0, 0.0, COURT_ARROW, 0.0, color="0.4", lw=1.0, arrow_length_ratio=0.2)
        ax.text(hip[0], hip[1] + 1.1 * COURT_ARROW, 0.0, "+y: net", fontsize=5.5, color="0.3")
        set_equal_3d(ax, allp, pad=0.05, zoom=0.86)  # zoom: room for the z label
        ax.view_init(elev=VIEW[0], azim=VIEW[1])
        ax.set_title(f"s = {snaps.s[i]:.2f}, |v| = {np.linalg.norm(snaps.v_head[i]):.1f} m/s", fontsize=7, y=0.93)
        ax.set_xlabel("x (m)", fontsize=6, labelpad=-6)
        ax.set_ylabel("y (m)", fontsize=6, labelpad=-6)
        ax.set_zlabel("z (m)", fontsize=6, labelpad=-7)
        ax.tick_params(labelsize=5, pad=-3)
        for a in (ax.xaxis, ax.yaxis, ax.zaxis):
            a.set_major_locator(MaxNLocator(4))
    fig.suptitle(f"{serve} serve: preparation (s = 0) to impact (s = 1)", fontsize=7.5, y=0.995, va="top")
    handles = [Line2D([], [], color="k", lw=1.2), Line2D([], [], color=V_COLOR, lw=1.2)]
    labels = [f"face normal $n$ ({NORMAL_ARROW:g} m)", f"head velocity $v$ ({v_scale:.3f} m per m/s)"]
    if path is not None:
        handles.append(Line2D([], [], color="0.5", ls=":", lw=0.7))
        labels.append("racket-head path")
    fig.legend(handles, labels, loc="lower center", ncols=len(handles), frameon=False, fontsize=6.5,
               handlelength=2.0, columnspacing=1.5, borderpad=0.2, borderaxespad=0.2)
    return fig, axes


def tsweep(sweeps: dict, chosen: dict | None = None, interval: tuple | None = None):
    """Fig. TSweep. ``sweeps``: ``{serve: TSweep}``; ``chosen``: ``{serve: T (s)}``; ``interval``:
    the paper's ``(T_min, T_max)`` (s), shaded. Returns ``(fig, axes)``."""
    fig, axes = figure(1, 3, width="double", aspect=0.3)
    bound = roundoff_bound()
    for k, serve in enumerate(s for s in SERVES if s in sweeps):
        sw, c = sweeps[serve], SERVE_COLORS[serve]
        # round-off is not plotted: a residual at or below the bound is drawn on it, as a down-marker
        res = np.asarray(sw.residual, float)
        low = res <= bound
        axes[0].semilogy(sw.T[~low], res[~low], "o", ms=2, color=c, label=serve)
        axes[0].semilogy(sw.T[low], np.full(low.sum(), bound * 10 ** (0.15 * k)), "v", ms=2.5, color=c)
        axes[1].plot(sw.T, sw.objective, color=c, label=serve)
        axes[2].plot(sw.T, sw.effort, color=c, label=serve)
        if chosen and serve in chosen:
            T = chosen[serve]
            for ax, y in ((axes[1], sw.objective), (axes[2], sw.effort)):
                ax.plot([T], [np.interp(T, sw.T, y)], "o", color=c, ms=4, mfc="none")
    for ax in axes:
        if interval is not None:
            ax.axvspan(*interval, color="0.85", alpha=0.5, lw=0)
        ax.set_xlabel("swing duration T (s)")
    axes[0].axhline(bound, color="0.3", lw=0.6, ls="--")
    axes[0].set_ylim(bound / 100, max(bound * 1e3, float(np.nanmax([np.max(sw.residual) for sw in sweeps.values()]))))
    n_low = sum(int(np.sum(np.asarray(sw.residual) <= bound)) for sw in sweeps.values())
    n_all = sum(len(sw.residual) for sw in sweeps.values())
    axes[0].text(0.02, 0.08, f"{n_low} of {n_all} values are round-off (<= {bound:.0e} m/s):\n"
                 "drawn on the dashed line (serves offset)", transform=axes[0].transAxes, fontsize=6)
    axes[0].set_ylabel("residual\n" r"$|J\,\dot q(T) - v_{target}|$ (m/s)")
    axes[1].set_ylabel("objective\n" r"$|c_1|^2 + |c_2|^2$ (rad$^2$)")
    axes[2].set_ylabel("kinetic effort\n" r"$\int_0^T |\dot q|^2 dt$ (rad$^2$/s)")
    handles = [Line2D([], [], color=SERVE_COLORS[k], lw=1.4) for k in SERVES if k in sweeps]
    labels = [k for k in SERVES if k in sweeps]
    if chosen:
        handles.append(Line2D([], [], color="0.3", marker="o", ms=4, mfc="none", ls="none"))
        labels.append("chosen T")
    if interval is not None:
        handles.append(Patch(color="0.85", alpha=0.5, lw=0))
        labels.append("paper's T interval")
    fig.legend(handles, labels, loc="outside upper center", ncols=len(handles), fontsize=STYLE["legend.fontsize"],
               frameon=False, handlelength=2.2, columnspacing=1.2, borderpad=0.2)
    return fig, axes


def angle_figure(samples: dict, model: ChainModel | None = None) -> tuple:
    """``(label, Figure)`` of the joint angles of ``model``'s chain: the paper's ``Angle7To10``
    (:func:`angle7to10`) for a chain shown with the paper's figures (``presentation.figures``; or
    ``model=None`` with twelve joints), ``jointAngles`` (:func:`joint_angles`) for any other chain."""
    if model is None:
        nj = {np.shape(q)[-1] for _, q in samples.values()}
        if nj != {N_JOINTS}:
            raise InputError(f"samples have {sorted(nj)} joints; pass the chain's model= for a chain other "
                             f"than the paper's {N_JOINTS} joints")
    elif not model.presentation.paper:
        return "jointAngles", joint_angles(samples, model)[0]
    return "Angle7To10", angle7to10(samples)[0]


def trajectory_figures(samples: dict, snaps: dict, sweeps: dict, chosen: dict, interval: tuple, *,
                       paths: dict | None = None, model: ChainModel | None = None) -> dict:
    """``{label: Figure}`` of Angle7To10 (``jointAngles`` on a chain other than the paper's, see
    :func:`angle_figure`), flat/slice/kickServe3D and TSweep, drawn, not saved.

    ``samples``: for :func:`angle7to10` / :func:`joint_angles`; ``snaps``: ``{serve: Snapshots}``
    (the kinograms share one velocity-arrow scale, :data:`VELOCITY_ARROW` for the fastest head of all
    serves); ``sweeps``, ``chosen``, ``interval``: for :func:`tsweep` (``sweeps=None``: no TSweep);
    ``paths``: ``{serve: head path (n, 3) m}``; ``model``: the chain the samples are of (default the
    paper's).
    """
    label, fig = angle_figure(samples, model)
    figs = {label: fig}
    vmax = max(float(np.max(np.linalg.norm(s.v_head, axis=-1))) for s in snaps.values())
    for serve, sn in snaps.items():
        figs[LABELS_3D[serve]] = serve3d(sn, serve, v_scale=VELOCITY_ARROW / vmax,
                                         path=None if paths is None else paths.get(serve))[0]
    if sweeps is not None:
        figs["TSweep"] = tsweep(sweeps, chosen, interval)[0]
    return figs


def make_trajectory_figures(out_dir, samples: dict, snaps: dict, sweeps: dict, chosen: dict,
                            interval: tuple, *, paths: dict | None = None, mode: str = "paper",
                            model: ChainModel | None = None) -> list:
    """Write Angle7To10, flat/slice/kickServe3D and TSweep (PDF + PNG) into ``out_dir``.

    Arguments as for :func:`trajectory_figures`. Returns the written paths.
    """
    prov = provenance()
    written = []
    for label, fig in trajectory_figures(samples, snaps, sweeps, chosen, interval, paths=paths, model=model).items():
        written += save_figure(fig, out_dir, label, mode=mode, provenance=prov)
    return written
