"""Stick-figure drawings of a chain (Sec. 2's 12-DOF chain or any of data/chains) (floor 5, artifacts).

* :func:`draw_chain` draws one sample of a :class:`~servelib.kinematics.ChainState` on a 3-D
  matplotlib axis: every body's frame origin in chain order (paper12: hip - sternal notch -
  shoulder - wrist - grip; arm14 with the elbow between shoulder and wrist) - racket head, the
  racket face as an ellipse at the head centre in the plane normal to ``n_rkt``, optional arrows
  at the racket head. Other figure modules (the swing kinograms) call it.
* :func:`joints_by_body` groups a chain's joints under the body each moves last (the figures'
  and recordings' grouping).
* :func:`set_equal_3d` gives a 3-D axis equal scales on x, y and z.
* :func:`body_figure1` / :func:`make_body_figure1` make the paper's Figure 1 (label
  ``BodyFigure1``, its image is missing from the paper): the model at the caption's angles with
  the world axes and each joint's axis labelled theta_1..theta_12 (q_1..q_n on another chain).

Frames: the body frame of Sec. 2 (origin on the ground below the hip, x toward the dominant side,
y toward the net, z up), metres. Angles in the figure text are degrees, as in the paper's caption.
Nothing here computes physics beyond evaluating the chain the caller passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from servelib.errors import InputError
from servelib.provenance import provenance
from servelib.figures.style import SERVE_COLORS, SERVES, figure, save_figure
from servelib.kinematics import N_JOINTS, ChainModel, ChainState, forward_kinematics
from servelib.params import load

#: The stick figure's polyline of the paper's chain, root to tip (keys of :meth:`ChainState.points`);
#: :func:`stick_points` gives any chain's (every body's origin, in chain order).
STICK = ("hip", "sternum", "shoulder", "wrist", "grip")
#: Length (m) of the joint-axis ticks of Figure 1.
AXIS_TICK = 0.10
#: Length (m) of the world-axis arrows in Figure 1.
WORLD_AXIS = 0.35


@dataclass(frozen=True)
class RacketFace:
    """Racket-face ellipse for drawing: half-length along the heading, half-width across (m)."""

    half_length: float
    half_width: float

    @classmethod
    def from_data(cls) -> "RacketFace":
        d = load("kinematics")
        return cls(d.number("drawing.racket_face_half_length", "m", 0.05, 0.3),
                   d.number("drawing.racket_face_half_width", "m", 0.05, 0.3))


def sample(state: ChainState, index=()) -> ChainState:
    """One sample ``state[index]`` of a batched :class:`ChainState` (``index`` over its batch axes)."""
    idx = index if isinstance(index, tuple) else (index,)
    batch = state.q.shape[:-1]
    if len(idx) != len(batch):
        raise InputError(f"index must address all {len(batch)} batch axes of the state {batch}, got {index!r}")
    return ChainState(**{k: getattr(state, k)[idx] for k in state.__dataclass_fields__ if k != "point_names"},
                      point_names=state.point_names)


def stick_points(state: ChainState) -> tuple:
    """Names of the stick figure's polyline of ``state``'s chain, root to tip: each body's frame
    origin (:attr:`ChainModel.points`: ``paper12`` hip, sternum, shoulder, wrist, grip; ``arm14``
    with the elbow). The racket from the grip to the head is drawn separately."""
    return tuple(state.point_names)


def joints_by_body(model: ChainModel) -> dict:
    """``{body: joint numbers}``: the joints between a body's parent frame and its own, root to tip
    (chain order), the joints that a figure or recording groups under the body they move last.

    ``paper12``: torso (3, 2, 1), clavicle (5, 4), arm (6, 7, 8), hand (10, 9), racket (11, 12)."""
    out, start = {}, 0
    for b in model.bodies:
        end = model.chain_index(model.body_frame_joint[b]) + 1
        out[b] = tuple(model.chain_order[start:end])
        start = end
    return out


def set_equal_3d(ax, points, pad: float = 0.1, *, cube: bool = True, zoom: float = 1.0,
                 min_side: float = 0.0) -> None:
    """Equal scales on a 3-D axis around ``points`` (``(..., 3)``, m) with ``pad`` m margin.

    ``cube=True``: the same range on x, y and z (a cube around the points); ``cube=False``: each
    axis spans only the points' range (plus ``pad``) and the box's sides are in proportion to the
    ranges, so the scales stay equal without the empty space of a cube around a tall, narrow body.
    ``zoom`` scales the drawn box inside the axes (room for the axis labels); ``min_side``: with
    ``cube=False``, no side shorter than this fraction of the longest (room around a thin body).
    """
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = P.min(0), P.max(0)
    c = 0.5 * (lo + hi)
    r = np.full(3, 0.5 * (hi - lo).max() + pad) if cube else 0.5 * (hi - lo) + pad
    r = np.maximum(r, float(min_side) * r.max())
    ax.set_xlim(c[0] - r[0], c[0] + r[0])
    ax.set_ylim(c[1] - r[1], c[1] + r[1])
    ax.set_zlim(c[2] - r[2], c[2] + r[2])
    ax.set_box_aspect(tuple(r / r.max()), zoom=zoom)


def face_outline(state: ChainState, face: RacketFace, n: int = 49) -> np.ndarray:
    """Closed racket-face ellipse, ``(..., n, 3)`` m for a state of batch shape ``...``: centred at
    the head (Eq. 10), semi-axis ``half_length`` along ``v_rkt`` (Eq. 8) and ``half_width`` along
    ``n_rkt x v_rkt`` (Eq. 9), in the plane normal to ``n_rkt``. Drawing only (figures, recordings)."""
    u, v = state.v_rkt_W, np.cross(state.n_rkt_W, state.v_rkt_W)
    t = np.linspace(0.0, 2 * np.pi, n)
    return (state.r_head_W[..., None, :] + face.half_length * np.cos(t)[:, None] * u[..., None, :]
            + face.half_width * np.sin(t)[:, None] * v[..., None, :])


def draw_chain(ax, state: ChainState, *, color="k", arrows=None, alpha: float = 1.0, index=(), face: RacketFace | None = None,
               lw: float = 2.0, ground: bool = True, arrow_labels: bool = True) -> dict:
    """Draw one sample of ``state`` as a stick figure on the 3-D axis ``ax``.

    Parameters
    ----------
    ax : mpl_toolkits.mplot3d.Axes3D
    state : ChainState
        From :func:`~servelib.kinematics.forward_kinematics`; if batched, ``index`` picks the sample.
    color : matplotlib colour
        Colour of the body segments and the racket.
    arrows : dict, optional
        ``{label: vec}`` or ``{label: (vec, colour)}``: arrows drawn from the racket head; ``vec``
        (3,) is in metres of the plot (scale physical vectors before passing them).
    alpha : float
        Opacity in [0, 1].
    index : tuple
        Sample of a batched state.
    face : RacketFace, optional
        Face ellipse size; default :meth:`RacketFace.from_data`.
    lw : float
        Segment line width (points).
    ground : bool
        Draw the hip's vertical to the ground as a dotted line (the legs are not modelled).
    arrow_labels : bool
        Write each arrow's label at its tip; ``False`` when a legend names the arrows instead
        (labels at the tips of near-parallel arrows print over each other and over the arrows).

    Returns
    -------
    dict
        The artists: ``"body"``, ``"racket"``, ``"face"``, ``"arrows"`` (list), ``"labels"`` (list).
    """
    if not 0.0 <= float(alpha) <= 1.0:
        raise InputError(f"alpha must be in [0, 1], got {alpha!r}")
    s = sample(state, index) if state.q.ndim > 1 else state
    face = face or RacketFace.from_data()
    p = s.points()
    P = np.array([p[k] for k in stick_points(s)])
    out = {"arrows": [], "labels": []}
    if ground:
        ax.plot(*np.array([[p["hip"][0], p["hip"][1], 0.0], p["hip"]]).T, ":", color=color,
                alpha=0.5 * alpha, lw=0.8)
    (out["body"],) = ax.plot(*P.T, "-o", color=color, alpha=alpha, lw=lw, ms=3)
    rim = s.r_head_W - face.half_length * s.v_rkt_W
    (out["racket"],) = ax.plot(*np.array([p["grip"], rim]).T, "-", color=color, alpha=alpha, lw=0.6 * lw)
    E = face_outline(s, face)
    (out["face"],) = ax.plot(*E.T, "-", color=color, alpha=alpha, lw=0.6 * lw)
    for label, spec in (arrows or {}).items():
        vec, col = (spec if isinstance(spec, tuple) else (spec, color))
        vec = np.asarray(vec, dtype=float)
        if vec.shape != (3,) or not np.all(np.isfinite(vec)):
            raise InputError(f"arrows[{label!r}] must be a finite (3,) vector in plot metres, got {vec!r}")
        out["arrows"].append(ax.quiver(*s.r_head_W, *vec, color=col, alpha=alpha, lw=1.2,
                                       arrow_length_ratio=0.15))
        if arrow_labels:
            tip = s.r_head_W + 1.1 * vec
            out["labels"].append(ax.text(*tip, label, color=col, fontsize=7))
    return out


#: Label placement of :func:`body_figure1`: distances (points) from an anchor to the label's
#: centre, and the turns (degrees) from the anchor's outward direction that are tried.
LABEL_DISTANCES = (7.0, 11.0, 16.0, 22.0)
LABEL_TURNS = (0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 135.0, -135.0, 180.0)
#: Clearance (points) from the drawn lines beyond which a label position is not scored higher.
LABEL_CLEARANCE = 5.0


def _to_pixels(ax, P) -> np.ndarray:
    """Display coordinates (pixels) of 3-D points ``P`` (n, 3) on the drawn axes ``ax``."""
    from mpl_toolkits.mplot3d import proj3d

    P = np.asarray(P, dtype=float).reshape(-1, 3)
    x, y, _ = proj3d.proj_transform(P[:, 0], P[:, 1], P[:, 2], ax.get_proj())
    return ax.transData.transform(np.column_stack([x, y]))


def _densify(px: np.ndarray, step: float = 2.0) -> np.ndarray:
    out = [px]
    for a, b in zip(px[:-1], px[1:]):
        n = int(np.hypot(*(b - a)) / step)
        if n > 1:
            out.append(a + np.linspace(0.0, 1.0, n + 1)[1:-1, None] * (b - a))
    return np.vstack(out)


def _box_distance(points: np.ndarray, c: np.ndarray, half: np.ndarray) -> float:
    """Smallest distance (pixels) from ``points`` (n, 2) to the box of centre ``c``, half sizes ``half``."""
    d = np.maximum(np.abs(points - c) - half, 0.0)
    return float(np.min(np.hypot(d[:, 0], d[:, 1]))) if len(points) else np.inf


def _leader_crossings(a, c, half, obstacles, pt: float) -> int:
    """Drawn points (pixels) the leader line from anchor ``a`` to the label box at ``c`` runs over
    (within half a point), not counting its first two points next to the anchor."""
    d = c - a
    n = np.linalg.norm(d)
    if n < 1e-9:
        return 0
    u = d / n
    # the leader ends where it enters the label's box
    end = n - float(np.min(np.where(np.abs(u) > 1e-9, half / np.maximum(np.abs(u), 1e-9), np.inf)))
    rel = obstacles - a
    along = rel @ u
    across = np.abs(rel @ np.array([-u[1], u[0]]))
    return int(np.count_nonzero((along > 2.0 * pt) & (along < end) & (across < 0.5 * pt)))


def place_labels(ax, labels, polylines, *, fontsize: float, color="0.15") -> list:
    """Write labels next to 3-D anchor points without overprinting each other or the drawing.

    A greedy, deterministic search in display space: for each label in turn, positions at
    :data:`LABEL_DISTANCES` from each of its anchors, turned by :data:`LABEL_TURNS` from the
    direction away from the anchor's base, are scored by their clearance from every drawn line
    (up to :data:`LABEL_CLEARANCE`) and from the labels already placed, after the number of drawn
    points their leader line would run over; overlapping or off-axes positions are rejected, and
    the nearest of the clearest wins. Each label is joined to
    its anchor by a thin leader line. Call after the axes' limits, view and position are final.

    Parameters
    ----------
    ax : Axes3D
    labels : list of (str, ndarray (k, 2, 3))
        Text and ``k`` candidate anchors, each ``(base, anchor)`` in data coordinates (m): the
        label goes near ``anchor``, on the side away from ``base``.
    polylines : list of ndarray (n, 3)
        The drawn lines (m) labels must keep clear of.
    fontsize : float
        Points.

    Returns
    -------
    list of matplotlib.text.Annotation
    """
    fig = ax.figure
    fig.draw_without_rendering()  # final projection and transforms
    pt = fig.dpi / 72.0
    obstacles = np.vstack([_densify(_to_pixels(ax, L)) for L in polylines])
    box = ax.bbox
    placed, out = [], []
    for text, anchors in labels:
        chars = len(text.replace("$", "").replace("\\theta_", "t").replace("{", "").replace("}", ""))
        half = 0.5 * pt * fontsize * np.array([0.62 * chars + 0.3, 1.25])
        best = None
        for base, anchor in np.asarray(anchors, dtype=float):
            b, a = _to_pixels(ax, np.array([base, anchor]))
            d = a - b
            d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-6 else np.array([0.0, 1.0])
            for r in LABEL_DISTANCES:
                for turn in LABEL_TURNS:
                    t = np.deg2rad(turn)
                    u = np.array([np.cos(t) * d[0] - np.sin(t) * d[1], np.sin(t) * d[0] + np.cos(t) * d[1]])
                    c = a + (r * pt + np.abs(u) @ half) * u
                    if (c[0] - half[0] < box.x0 or c[0] + half[0] > box.x1
                            or c[1] - half[1] < box.y0 or c[1] + half[1] > box.y1):
                        continue
                    if any(np.all(np.abs(c - pc) < half + ph + pt) for pc, ph in placed):
                        continue
                    clear = min(_box_distance(obstacles, c, half),
                                min((_box_distance(pc[None, :], c, half + ph) for pc, ph in placed), default=np.inf))
                    crossings = _leader_crossings(a, c, half, obstacles, pt)
                    score = (-crossings, min(clear, LABEL_CLEARANCE * pt), -r, -abs(turn))
                    if best is None or score > best[0]:
                        best = (score, c, a)
        if best is None:
            raise InputError(f"no room for the label {text!r} on the axes; enlarge the figure")
        _, c, a = best
        placed.append((c, half))
        obstacles = np.vstack([obstacles, _densify(np.array([a, c]))])  # later leaders keep off this one
        xy, xytext = ax.transData.inverted().transform(np.array([a, c]))
        out.append(ax.annotate(text, xy=xy, xytext=xytext, fontsize=fontsize, color=color, ha="center",
                               va="center", arrowprops=dict(arrowstyle="-", lw=0.4, color="0.55",
                                                            shrinkA=0.0, shrinkB=0.0)))
    return out


def _joint_symbol(model: ChainModel, number: int) -> str:
    """The joint's symbol in figure text: ``theta_i`` or ``q_i`` as the chain's file says
    (``presentation.symbol``)."""
    return rf"$\theta_{{{number}}}$" if model.presentation.symbol == "theta" else rf"$q_{{{number}}}$"


def body_figure1(model: ChainModel, q_deg=None):
    """The model at the Figure-1 angles (degrees; default the caption's, ``data/paper.toml``
    ``figure1.q``, for the paper's chain; another chain needs ``q_deg``) with the world axes, the
    face normal and each joint's axis drawn through its origin and labelled theta_1..theta_12 (q_1..
    q_n on another chain; :func:`place_labels`: no two labels overprint, each joined to the end of
    its axis). Returns ``(fig, ax, state)``."""
    nj = model.n_joints
    if q_deg is None:
        if not model.presentation.paper:
            raise InputError(f"q_deg (deg, ({nj},)) is required for the chain {model.name!r}: the "
                             "paper's Figure-1 angles are those of the paper's chain")
        q_deg = load("paper").array("figure1.q", "deg", (N_JOINTS,))
    q_deg = np.asarray(q_deg, dtype=float)
    if q_deg.shape != (nj,):
        raise InputError(f"q_deg must have shape ({nj},) (deg, chain {model.name!r}), got {q_deg.shape}")
    s = forward_kinematics(model, np.deg2rad(q_deg))
    face = RacketFace.from_data()
    # the constrained layout does not see the labels of 3-D axes: place the axes by hand
    fig, ax = figure(width=2.0, aspect=1.84, layout=None, subplot_kw={"projection": "3d"})
    fig.subplots_adjust(left=-0.25, right=1.1, bottom=0.01, top=0.98)
    normal = 0.4 * s.n_rkt_W
    draw_chain(ax, s, color="0.1", face=face, arrow_labels=False, arrows={"n": (normal, "#9467bd")})
    ticks = []
    for i in range(nj):
        o, a = s.o_joint[i], s.axis_W[i]
        ticks.append(np.array([o - AXIS_TICK * a, o + AXIS_TICK * a]))
        ax.plot(*ticks[-1].T, "-", color="0.45", lw=0.8)
    world = np.eye(3) * WORLD_AXIS
    for e in world:
        ax.quiver(0, 0, 0, *e, color="k", lw=1.0, arrow_length_ratio=0.15)
    p = s.points()
    pts = np.vstack([np.array(list(p.values())), face_outline(s, face), np.zeros((1, 3)), world,
                     s.r_head_W + normal])
    set_equal_3d(ax, pts, pad=0.12, cube=False, zoom=0.9, min_side=0.45)
    ax.set_xlabel("x (m)", labelpad=2)
    ax.set_ylabel("y (m)", labelpad=2)
    ax.set_zlabel("z (m)", labelpad=2)
    ax.tick_params(labelsize=6, pad=0)
    for axis, n in ((ax.xaxis, 3), (ax.yaxis, 3), (ax.zaxis, 6)):
        axis.set_major_locator(MaxNLocator(n))
    ax.view_init(elev=12, azim=-35)
    values = [f"{v:g}" for v in q_deg]
    half = (nj + 1) // 2
    sym = r"\theta" if model.presentation.symbol == "theta" else "q"
    title = rf"joint angles ${sym}_1 \ldots {sym}_{{{nj}}}$ (deg):"
    fig.suptitle(title + f"\n({', '.join(values[:half])},\n"
                 f"{', '.join(values[half:])})", fontsize=6.5, y=0.99, va="top")
    lines = [np.array([p[k] for k in stick_points(s)]), np.array([p["grip"], s.r_head_W]), face_outline(s, face),
             np.array([s.r_head_W, s.r_head_W + normal]), *ticks,
             *[np.array([np.zeros(3), e]) for e in world], np.array([[0.0, 0.0, 0.0], p["hip"]])]
    labels = [(_joint_symbol(model, i + 1), [(s.o_joint[i], s.o_joint[i] + AXIS_TICK * s.axis_W[i]),
                                             (s.o_joint[i], s.o_joint[i] - AXIS_TICK * s.axis_W[i])])
              for i in range(nj)]
    labels += [(name, [(np.zeros(3), e)]) for name, e in zip("xyz", world)]
    labels.append((r"$\hat n_{rkt}$", [(s.r_head_W, s.r_head_W + normal)]))
    place_labels(ax, labels, lines, fontsize=6.5)
    return fig, ax, s


def make_body_figure1(out_dir, model: ChainModel, q_deg=None, *, mode: str = "paper"):
    """Write ``BodyFigure1.pdf`` and ``.png`` into ``out_dir``; returns the two paths."""
    fig, _, _ = body_figure1(model, q_deg)
    return save_figure(fig, out_dir, "BodyFigure1", mode=mode, provenance=provenance())


#: Drawing scales of :func:`impact_postures_figure`: face-normal arrow length (m) and racket-head
#: velocity arrow length per m/s of speed (m per m/s).
NORMAL_ARROW = 0.45
VELOCITY_SCALE = 0.015
#: View of :func:`impact_postures_figure` (degrees): elevation, azimuth.
IMPACT_VIEW = (15.0, -38.0)


def _angle_deg(a, b) -> float:
    """Angle between two (3,) vectors, degrees."""
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def impact_postures_figure(postures: dict, *, reference_q_deg: dict | None = None):
    """The impact postures side by side (figure label ``impactPostures``).

    Each panel title gives the serve, the mode, the hip height, the racket-head speed and the two
    angles of the face normal ``n`` (the FK normal of the IK posture, Eq. 9): to the racket-head
    velocity ``v_racket`` of the impact model, and to the ball's launch velocity ``v_ball``
    (Sec. 3). A figure legend below the panels explains the arrows and the grey reference.

    Parameters
    ----------
    postures : dict
        ``{serve: servelib.ik.ServePosture}``; drawn in the order flat, slice, kick, in the serve
        colours, with the face normal ``n`` (:data:`NORMAL_ARROW` m) and the racket-head velocity
        ``v_racket`` (:data:`VELOCITY_SCALE` m per m/s) at the head.
    reference_q_deg : dict, optional
        ``{serve: q (12,) deg}`` drawn in grey at the same hip height (e.g. the paper's Table 1).

    Returns
    -------
    fig : matplotlib.figure.Figure
    """
    serves = [s for s in SERVES if s in postures]
    if not serves:
        raise InputError(f"postures must hold at least one of {SERVES}, got {list(postures)}")
    # the constrained layout does not see the labels and titles of 3-D axes: place the panels by hand
    fig, axes = figure(1, len(serves), width="double", aspect=0.52, layout=None, subplot_kw={"projection": "3d"})
    fig.subplots_adjust(left=0.0, right=0.98, bottom=0.12, top=0.82, wspace=0.0)
    axes = np.atleast_1d(axes)
    face = RacketFace.from_data()
    n_col, v_col = "k", "#ff7f0e"
    pts = []
    for ax, s in zip(axes, serves):
        p = postures[s]
        st = forward_kinematics(p.model, p.ik.q)
        v = np.asarray(p.racket.v_racket_W, dtype=float)
        if reference_q_deg and s in reference_q_deg:
            sr = forward_kinematics(p.model, np.deg2rad(np.asarray(reference_q_deg[s], dtype=float)))
            draw_chain(ax, sr, color="0.55", alpha=0.45, face=face, lw=1.2, ground=False)
            pts.append(np.array(list(sr.points().values())))
        # no hip-to-ground line: z starts near the hip (its height is in the title); n drawn last, on top
        draw_chain(ax, st, color=SERVE_COLORS[s], face=face, arrow_labels=False, ground=False,
                   arrows={"v": (VELOCITY_SCALE * v, v_col), "n": (NORMAL_ARROW * st.n_rkt_W, n_col)})
        pts += [np.array(list(st.points().values())), face_outline(st, face),
                st.r_head_W + NORMAL_ARROW * st.n_rkt_W, st.r_head_W + VELOCITY_SCALE * v]
        ax.set_title(f"{s} ({p.mode} mode), hip {p.ik.hip_height:.2f} m\n"
                     rf"$|v_{{racket}}|$ = {np.linalg.norm(v):.1f} m/s" "\n"
                     rf"angle($n$, $v_{{racket}}$) = {_angle_deg(st.n_rkt_W, v):.1f}$^\circ$" "\n"
                     rf"angle($n$, $v_{{ball}}$) = {_angle_deg(st.n_rkt_W, p.launch_velocity_W):.1f}$^\circ$",
                     fontsize=6.5, pad=4)
        ax.set_xlabel("x (m)", fontsize=6.5, labelpad=-4)
        ax.set_ylabel("y (m)", fontsize=6.5, labelpad=-4)
        ax.set_zlabel("z (m)", fontsize=6.5, labelpad=-4)
        ax.tick_params(labelsize=5, pad=-2)
        for a, n in ((ax.xaxis, 2), (ax.yaxis, 4), (ax.zaxis, 4)):
            a.set_major_locator(MaxNLocator(n))
        ax.view_init(elev=IMPACT_VIEW[0], azim=IMPACT_VIEW[1])
    allp = np.vstack([np.reshape(a, (-1, 3)) for a in pts])
    for ax in axes:
        set_equal_3d(ax, allp, pad=0.05, cube=False, zoom=0.95)
    handles = [Line2D([], [], color=n_col, lw=1.2),
               Line2D([], [], color=v_col, lw=1.2)]
    labels = [f"face normal $n$ ({NORMAL_ARROW:g} m)",
              f"racket-head velocity $v_{{racket}}$ ({VELOCITY_SCALE:g} m per m/s)"]
    if reference_q_deg:
        handles.append(Line2D([], [], color="0.55", alpha=0.45, lw=1.2))
        labels.append("the paper's Table 1 angles, same hip height")
    fig.legend(handles, labels, loc="lower center", ncols=2, frameon=False,
               fontsize=6.5, handlelength=2.0, columnspacing=1.5, borderpad=0.2, borderaxespad=0.2)
    return fig


def make_impact_postures(out_dir, postures: dict, *, reference_q_deg: dict | None = None):
    """Write ``impactPostures.pdf`` and ``.png`` into ``out_dir`` (mode from the postures)."""
    modes = {p.mode for p in postures.values()}
    if len(modes) != 1:
        raise InputError(f"postures must come from one mode, got {sorted(modes)}")
    fig = impact_postures_figure(postures, reference_q_deg=reference_q_deg)
    return save_figure(fig, out_dir, "impactPostures", mode=modes.pop(), provenance=provenance())
