"""Layout of every figure ``servelib reproduce`` writes, in both modes, checked on the renderer.

The figures are built from one :func:`servelib.pipeline.run` per mode (module-scoped fixture), the
way :mod:`servelib.artifacts` builds them, and drawn once with the Agg renderer; so are the figures
``servelib serve`` writes for the arm14 chain (tests/arm14_swing.py: ``jointAngles``, the kinograms,
``jointTorques``). Then, in display
coordinates (pixels):

* no legend box covers a data point or segment of a line, a line collection (3-D quivers) or any
  text of the figure (the legend's own entries excepted);
* every visible text (titles, axis and tick labels, annotations, legend entries) lies inside the
  canvas and is not drawn over by a later axes' background;
* no two texts of the figure overprint each other (joint labels, arrow labels, tick labels);
* every visible axis with tick labels has a label with a unit in parentheses;
* the drawn content fills the canvas (no blank band wider than a fifth of the height or width).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from servelib import pipeline, trajectory
from servelib.errors import InputError
from servelib.figures import aero as fig_aero
from servelib.figures import body as fig_body
from servelib.figures import dynamics as fig_dyn
from servelib.figures import trajectory as fig_traj
from servelib.figures.style import style_context

#: Pixels a text may overlap another text or the canvas edge by (anti-aliasing, glyph bearings).
TOL = 1.0
#: Clearance (px at the figure's 100 dpi) a line must keep from a legend box, beyond its half width.
LEGEND_MARGIN = 2.0


def build_figures(res) -> dict:
    """``{label: Figure}`` of every figure :func:`servelib.artifacts.write_artifacts` writes for
    ``res``, built from the same inputs (without saving)."""
    rs, cfg = res.serves, res.config
    figs = {"BodyFigure1": fig_body.body_figure1(res.model)[0],
            "impactPostures": fig_body.impact_postures_figure({s: r.posture for s, r in rs.items()})}
    groups = fig_aero.flight_groups(res.launches["paper"], res.comparison, res.launches["physics"])
    figs[fig_aero.LABEL] = fig_aero.plot_ball_flight(groups)
    samples = {s: (r.s, r.q) for s, r in rs.items()}
    snaps = {s: trajectory.snapshots(r.model, r.swing, cfg.snapshot_s) for s, r in rs.items()}
    paths = {s: trajectory.snapshots(r.model, r.swing, np.linspace(0, 1, cfg.head_path_samples)).state.r_head_W
             for s, r in rs.items()}
    tp = trajectory.TrajectoryParams.from_data()
    figs.update(fig_traj.trajectory_figures(samples, snaps, {s: r.sweep for s, r in rs.items()},
                                            {s: r.swing.T for s, r in rs.items()}, (tp.T_min, tp.T_max),
                                            paths=paths))
    figs.update(fig_dyn.torque_figures({s: r.torques for s, r in rs.items()}, {s: r.s for s, r in rs.items()}))
    return figs


@dataclass
class Drawn:
    """What one draw of a figure put on the canvas, in display coordinates (pixels, origin lower
    left), recorded while each artist draws (3-D artists are projected only then)."""

    fig: object
    texts: list = field(default_factory=list)    # (Text, Bbox)
    lines: list = field(default_factory=list)    # (artist, points (n, 2))
    legends: list = field(default_factory=list)  # (Legend, Bbox, ids of its artists)
    image: np.ndarray | None = None              # (H, W, 3) uint8


def _clip(points: np.ndarray, artist) -> np.ndarray:
    """The points the artist actually draws (inside its clip box, if clipped)."""
    box = artist.get_clip_box()
    if artist.get_clip_on() and box is not None and len(points):
        inside = ((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
                  & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1))
        points = points[inside]
    return points


def _densified(xy: np.ndarray, step: float = 2.0) -> np.ndarray:
    """Points every ``step`` px along a polyline (display coordinates); non-finite points break it."""
    out = [xy[np.all(np.isfinite(xy), axis=1)]]
    for a, b in zip(xy[:-1], xy[1:]):
        if np.all(np.isfinite(a)) and np.all(np.isfinite(b)):
            n = int(np.hypot(*(b - a)) / step)
            if n > 1:
                out.append(a + np.linspace(0.0, 1.0, n + 1)[1:-1, None] * (b - a))
    return np.vstack(out)


def draw_and_record(fig) -> Drawn:
    """Draw ``fig`` with Agg as :func:`servelib.figures.style.save_figure` does (style context) and
    record every drawn text's window extent, every drawn line's and line collection's points
    (segments densified to 2 px, clipped as drawn) and every legend's box."""
    rec = Drawn(fig)
    orig = {"text": Text.draw, "line": Line2D.draw, "coll": LineCollection.draw, "leg": Legend.draw}

    def text_draw(self, renderer):
        orig["text"](self, renderer)
        if self.get_visible() and self.get_text().strip():  # the text's own box (an annotation's without its arrow)
            rec.texts.append((self, Text.get_window_extent(self, renderer)))

    def line_draw(self, renderer):
        orig["line"](self, renderer)
        if self.get_visible() and self.get_alpha() != 0 and self.axes is not None:
            xy = self.get_transform().transform(np.asarray(self.get_xydata(), dtype=float))
            drawn = xy if self.get_linestyle() in ("None", "none", "", " ") else _densified(xy)
            rec.lines.append((self, _clip(drawn, self)))

    def coll_draw(self, renderer):
        orig["coll"](self, renderer)
        if self.get_visible():
            tr = self.get_transform()
            for seg in self.get_segments():
                if len(seg):
                    rec.lines.append((self, _clip(_densified(tr.transform(np.asarray(seg, float)[:, :2])), self)))

    def leg_draw(self, renderer):
        orig["leg"](self, renderer)
        if self.get_visible():
            rec.legends.append((self, self.get_window_extent(renderer), {id(a) for a in self.findobj()}))

    Text.draw, Line2D.draw, LineCollection.draw, Legend.draw = text_draw, line_draw, coll_draw, leg_draw
    try:
        with style_context():
            canvas = FigureCanvasAgg(fig)
            canvas.draw()
    finally:
        Text.draw, Line2D.draw, LineCollection.draw, Legend.draw = orig["text"], orig["line"], orig["coll"], orig["leg"]
    rec.image = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return rec


LABELS = ("BodyFigure1", "impactPostures", "ballFlight", "Angle7To10", "flatServe3D", "sliceServe3D",
          "kickServe3D", "TSweep", "torque7", "torque8", "torque9", "torque10")
#: The figures of an arm14 serve design (two serves of the test swing).
ARM14_LABELS = ("jointAngles", "flatServe3D", "kickServe3D", "jointTorques")


@pytest.fixture(scope="module", params=[*pipeline.MODES, "arm14"])
def figures(request, pipeline_run):
    if request.param == "arm14":
        import arm14_swing

        figs = arm14_swing.figures()
        assert set(figs) == set(ARM14_LABELS)
    else:
        figs = build_figures(pipeline_run(request.param))
        assert set(figs) == set(LABELS)
    return request.param, {label: draw_and_record(f) for label, f in figs.items()}


@pytest.fixture(scope="module")
def figures_inputs(pipeline_run):
    """The flight groups of ballFlight (both modes' launches; the same in either mode's run)."""
    res = pipeline_run("paper")
    return fig_aero.flight_groups(res.launches["paper"], res.comparison, res.launches["physics"])


# ---- the checks, each returning a list of problems ---------------------------------------------

def _is_grid_or_tick(line) -> bool:
    ax = line.axes
    return any(line in group for group in (ax.xaxis.get_gridlines(), ax.yaxis.get_gridlines(),
                                           ax.get_xticklines(), ax.get_yticklines()))


def _inside(points: np.ndarray, box: Bbox) -> np.ndarray:
    return ((points[:, 0] > box.x0) & (points[:, 0] < box.x1)
            & (points[:, 1] > box.y0) & (points[:, 1] < box.y1))


def _name(a) -> str:
    label = a.get_text() if isinstance(a, Text) else a.get_label()
    return f"{type(a).__name__} {label!r}"


def legend_overlaps(d: Drawn) -> list[str]:
    """What draws inside or touches a legend box (within :data:`LEGEND_MARGIN` px plus half the
    line width): line points and segments, line collections, texts."""
    bad = []
    for leg, box, members in d.legends:
        for artist, pts in d.lines:
            if id(artist) in members or (isinstance(artist, Line2D) and _is_grid_or_tick(artist)):
                continue
            lw = np.max(np.atleast_1d(artist.get_linewidth())) * d.fig.dpi / 72.0
            n = int(_inside(pts, box.expanded(1.0, 1.0).padded(LEGEND_MARGIN + lw / 2)).sum())
            if n:
                bad.append(f"{_name(artist)}: {n} points inside or touching the legend at {np.round(box.extents)}")
        for t, e in d.texts:
            if id(t) not in members and e.overlaps(box):
                bad.append(f"{_name(t)} overlaps the legend at {np.round(box.extents)}")
    return bad


def texts_off_canvas(d: Drawn) -> list[str]:
    W, H = d.fig.bbox.width, d.fig.bbox.height
    return [f"{_name(t)} at {np.round(e.extents, 1)} outside the canvas {W:.0f} x {H:.0f}"
            for t, e in d.texts if e.x0 < -TOL or e.y0 < -TOL or e.x1 > W + TOL or e.y1 > H + TOL]


def texts_hidden_by_axes(d: Drawn) -> list[str]:
    """Texts of an axes that a later-drawn axes' opaque background paints over."""
    order = sorted(d.fig.axes, key=lambda a: a.get_zorder())
    r = d.fig.canvas.get_renderer()
    bad = []
    for t, e in d.texts:
        if t.axes is None or t.axes not in order:
            continue
        for later in order[order.index(t.axes) + 1:]:
            if later.patch.get_visible() and e.overlaps(later.patch.get_window_extent(r)):
                bad.append(f"{_name(t)} of axes {order.index(t.axes)} is painted over by axes "
                           f"{order.index(later)}'s background")
    return bad


def overprinted_texts(d: Drawn) -> list[str]:
    bad = []
    for i, (ta, a) in enumerate(d.texts):
        for tb, b in d.texts[i + 1:]:
            w = min(a.x1, b.x1) - max(a.x0, b.x0)
            h = min(a.y1, b.y1) - max(a.y0, b.y0)
            if w > TOL and h > TOL:
                bad.append(f"{_name(ta)} and {_name(tb)} overprint ({w:.0f} x {h:.0f} px)")
    return bad


_UNIT = re.compile(r"\(.+\)\s*$", re.S)


def missing_axis_labels(d: Drawn) -> list[str]:
    drawn = {id(t) for t, _ in d.texts}
    bad = []
    for k, ax in enumerate(d.fig.axes):
        if not ax.axison:
            continue
        for name, axis in ax._axis_map.items():
            ticks = axis.get_major_ticks() + axis.get_minor_ticks()
            if not any(id(t.label1) in drawn or id(t.label2) in drawn for t in ticks):
                continue  # no tick labels shown (e.g. the shared axis of a stacked panel)
            label = axis.get_label()
            if id(label) not in drawn or not _UNIT.search(label.get_text()):
                bad.append(f"axes {k}: the {name} axis shows tick labels but its label "
                           f"{label.get_text()!r} is not drawn or has no unit in parentheses")
    return bad


def blank_bands(d: Drawn, fraction: float = 0.2) -> list[str]:
    """More than ``fraction`` of the canvas rows or columns blank (white): wasted space."""
    ink = np.any(d.image < 245, axis=2)
    bad = []
    for name, used in (("rows", ink.any(axis=1)), ("columns", ink.any(axis=0))):
        blank = int(np.count_nonzero(~used))
        if blank > fraction * len(used):
            bad.append(f"{blank} of {len(used)} {name} are blank")
    return bad


# ---- the tests --------------------------------------------------------------------------------

CHECKS = {"legend covers data": legend_overlaps, "text off the canvas": texts_off_canvas,
          "text under another axes": texts_hidden_by_axes, "overprinted text": overprinted_texts,
          "axis label missing": missing_axis_labels, "blank band": blank_bands}


@pytest.mark.parametrize("check", list(CHECKS))
def test_layout(figures, check):
    mode, drawn = figures
    problems = {label: CHECKS[check](d) for label, d in drawn.items()}
    problems = {k: v for k, v in problems.items() if v}
    assert not problems, f"{mode} mode, {check}: " + "; ".join(f"{k}: {v[:3]}" for k, v in problems.items())


# ---- the bounce points the ballFlight figure draws ----------------------------------------------

def test_bounce_point_of_samples_matches_the_vacuum_parabola():
    """Samples of z(t) = z0 + vz t - g t^2 / 2 without a ``bounce_point``: the interpolated
    crossing of z = R lies within the chord error g h^2 / 8 (h the sample step) of the closed form."""
    from types import SimpleNamespace

    g, R, z0, v = 9.81, 0.033, 2.8, np.array([-1.5, 30.0, -4.0])
    t_hit = (v[2] + np.sqrt(v[2] ** 2 + 2 * g * (z0 - R))) / g
    t = np.linspace(0.0, 1.2 * t_hit, 101)
    r = np.column_stack([3.0 + v[0] * t, 0.4 + v[1] * t, z0 + v[2] * t - 0.5 * g * t ** 2])
    b = fig_aero.bounce_point(SimpleNamespace(r=r), radius=R)
    exact = np.array([3.0 + v[0] * t_hit, 0.4 + v[1] * t_hit, 0.0])
    h = t[1] - t[0]
    vz_hit = abs(v[2] - g * t_hit)
    assert b[2] == 0.0
    assert np.linalg.norm(b - exact) <= np.linalg.norm(v[:2]) * (g * h ** 2 / 8) / vz_hit + 1e-12
    assert np.linalg.norm(b - exact) > 0.0  # the samples were used, not the closed form
    with pytest.raises(InputError, match="z = R"):
        fig_aero.bounce_point(SimpleNamespace(r=r[:10]), radius=R)


def test_bounce_point_of_pipeline_flights_matches_their_event(figures_inputs):
    """The interpolation in the 201 flight samples agrees with the integrator's z = R event."""
    from types import SimpleNamespace

    for _, flights in figures_inputs:
        for f in flights.values():
            b = fig_aero.bounce_point(SimpleNamespace(r=f.r, ball_radius=f.ball_radius))
            assert np.allclose(b, f.bounce_point, atol=1e-3)


def test_label_placement_is_deterministic(pipeline_run):
    """Two builds of the figure whose labels are placed by search draw the same pixels."""
    res = pipeline_run("paper")
    a, b = (draw_and_record(fig_body.body_figure1(res.model)[0]).image for _ in range(2))
    assert np.array_equal(a, b)
