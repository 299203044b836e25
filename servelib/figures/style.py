"""One publication style for every figure of the paper (floor 5, artifacts).

What this module fixes, so that every figure module looks and saves the same way:

* :data:`SERVE_COLORS` - the paper's colours: flat red, slice green, kick blue (Figs. Angle7To10,
  torque7..torque10); :data:`SERVE_COLORS_RGB` is the same as 0-255 RGB for the Rerun recordings.
* :data:`ANGLE_LINESTYLES` - the line styles of Fig. Angle7To10 (theta_7 thin solid, theta_8 thin
  dotted, theta_9 thick solid, theta_10 thick dashed); :data:`TORQUE_LINESTYLES` for the total /
  inertial / gravitational torque components of Sec. 5.3.
* :func:`apply_style` / :func:`style_context` / :func:`figure` - the rcParams (fonts, sizes, grid).
* :func:`joint_grid` - one panel per joint, one row per body (the joint figures of any chain).
* :func:`save_figure` - vector PDF + PNG under the paper's label, with byte-for-byte deterministic
  output (no timestamps), the provenance in the file metadata, and atomic writes.
* :func:`provenance` (from :mod:`servelib.provenance`) - digest of the code and data, package
  versions and command line, with no timestamps, so that equal inputs write identical files.

Nothing here computes physics or reads data files.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")

import matplotlib as mpl  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from servelib.errors import InputError  # noqa: E402
from servelib.io import atomic_path  # noqa: E402
from servelib.precision import Precision, round_sig, snap  # noqa: E402
from servelib.provenance import _check_provenance  # noqa: E402
from servelib.provenance import provenance as make_provenance  # noqa: E402

#: Matplotlib colours of the three serves, as the paper draws them (flat red, slice green, kick blue).
SERVE_COLORS = {"flat": "#d62728", "slice": "#2ca02c", "kick": "#1f77b4"}
#: The same colours as 0-255 RGB triples (Rerun's ``colors=``).
SERVE_COLORS_RGB = {k: tuple(int(v[i:i + 2], 16) for i in (1, 3, 5)) for k, v in SERVE_COLORS.items()}
#: The serves in the paper's order.
SERVES = ("flat", "slice", "kick")
#: Fig. Angle7To10 caption: theta_7 thin solid, theta_8 thin dotted, theta_9 thick solid,
#: theta_10 thick dashed. Keys are the paper's joint numbers; values are matplotlib kwargs.
ANGLE_LINESTYLES = {7: {"linestyle": "-", "linewidth": 1.0},
                    8: {"linestyle": ":", "linewidth": 1.0},
                    9: {"linestyle": "-", "linewidth": 2.2},
                    10: {"linestyle": "--", "linewidth": 2.2}}
#: Torque components of Sec. 5.3: total tau, inertial tau_in, gravitational tau_g.
TORQUE_LINESTYLES = {"total": {"linestyle": "-", "linewidth": 1.6},
                     "inertial": {"linestyle": "--", "linewidth": 1.0},
                     "gravity": {"linestyle": ":", "linewidth": 1.0}}
#: Figure widths in inches: one column and full text width of a two-column article.
WIDTHS = {"single": 3.5, "double": 7.0}
#: PNG resolution, dots per inch.
PNG_DPI = 200
MODES = ("paper", "physics")

#: The rcParams of the style. ``svg.hashsalt`` and ``pdf.compression`` keep output deterministic.
#: ``pdf.fonttype`` 3 embeds the glyphs a PDF uses as Type 3 procedures with a ToUnicode map (the
#: text stays searchable and copyable) and takes about half the time of a PDF with TrueType (42)
#: subsets, which fontTools makes once per font and PDF (``benchmarks/bench_reproduce.py``).
STYLE = {
    "figure.dpi": 100,
    "savefig.dpi": PNG_DPI,
    "savefig.bbox": "standard",
    "font.family": "DejaVu Sans",
    "font.size": 8.0,
    "axes.titlesize": 8.5,
    "axes.labelsize": 8.0,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "legend.frameon": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.4,
    "pdf.fonttype": 3,
    "pdf.compression": 6,
    "svg.hashsalt": "servelib",
    "path.simplify": False,
}

_LABEL_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def apply_style() -> None:
    """Set :data:`STYLE` in the global ``matplotlib.rcParams`` (idempotent)."""
    mpl.rcParams.update(STYLE)


def style_context():
    """A context manager applying :data:`STYLE` only inside the ``with`` block."""
    return mpl.rc_context(STYLE)


def figure(nrows: int = 1, ncols: int = 1, *, width: str | float = "single",
           aspect: float = 0.75, layout: str | None = "constrained", **subplot_kw):
    """A new styled figure and its axes, not registered with pyplot (no global state to close).

    Parameters
    ----------
    nrows, ncols : int
        Subplot grid.
    width : {"single", "double"} or float
        Figure width: a named column width (:data:`WIDTHS`) or inches.
    aspect : float
        Height / width.
    layout : {"constrained", None}
        Matplotlib layout engine; ``None`` for panels placed by hand (``fig.subplots_adjust``),
        e.g. 3-D axes, whose labels the constrained layout does not see.
    **subplot_kw
        Passed to :meth:`Figure.subplots` (``sharex``, ``subplot_kw={"projection": "3d"}``, ...).

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : Axes or array of Axes
    """
    w = WIDTHS.get(width) if isinstance(width, str) else float(width)
    if w is None or not 0.5 <= w <= 20.0:
        raise InputError(f"width must be one of {tuple(WIDTHS)} or inches in [0.5, 20], got {width!r}")
    if not 0.05 <= float(aspect) <= 5.0:
        raise InputError(f"aspect must be in [0.05, 5], got {aspect!r}")
    with style_context():
        fig = Figure(figsize=(w, w * float(aspect)), layout=layout)
        axes = fig.subplots(nrows, ncols, **subplot_kw)
    return fig, axes


def legends_above(fig: Figure, ax, *rows) -> list:
    """Legends in rows above the axes ``ax``, outside the data area, so no legend covers a curve.

    Each row is ``(handles, labels)``, drawn in one line. The last row sits on the top edge of
    ``ax``; the rows before it are figure legends at the top of the canvas. Needs the constrained
    layout of :func:`figure`, which makes room for all of them. Returns the legends, top row first.
    """
    kw = dict(fontsize=STYLE["legend.fontsize"], frameon=False, handlelength=2.2, columnspacing=1.2,
              borderaxespad=0.2, borderpad=0.2)
    legends = []
    *upper, last = rows
    for handles, labels in upper:
        legends.append(fig.legend(handles, labels, loc="outside upper center", ncols=len(handles), **kw))
    handles, labels = last
    legends.append(ax.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 1.0),
                             ncols=len(handles), **kw))
    return legends


#: Height (inches) of one body's row of :func:`joint_grid` (one panel per joint).
JOINT_ROW_HEIGHT = 1.25


def joint_grid(groups: dict, titles: dict, *, ylabel: str, xlabel: str):
    """One panel per joint, one row per body: the layout of the joint-angle and joint-torque figures
    of a chain other than the paper's.

    Parameters
    ----------
    groups : dict
        ``{body: joint numbers}``, root to tip (:func:`servelib.figures.body.joints_by_body`).
    titles : dict
        ``{joint number: panel title}`` (the chain's joint labels).
    ylabel, xlabel : str
        Axis labels with their units in parentheses; the first panel of a row names its body above
        ``ylabel``, the bottom row carries ``xlabel``.

    Returns
    -------
    fig : matplotlib.figure.Figure
    panels : dict
        ``{joint number: Axes}``; the grid's unused cells are switched off. The x axes are shared.
    """
    if not groups or any(len(j) == 0 for j in groups.values()):
        raise InputError(f"groups must map each body to at least one joint number, got {groups!r}")
    nrows, ncols = len(groups), max(len(j) for j in groups.values())
    w = WIDTHS["double"]
    fig, axes = figure(nrows, ncols, width="double", aspect=(JOINT_ROW_HEIGHT * nrows + 0.4) / w, sharex=True,
                       squeeze=False)
    panels = {}
    for r, (body, joints) in enumerate(groups.items()):
        for c in range(ncols):
            ax = axes[r, c]
            if c >= len(joints):
                ax.set_axis_off()
                continue
            j = joints[c]
            panels[j] = ax
            ax.set_title(titles[j], fontsize=STYLE["axes.labelsize"], pad=3)
            ax.set_ylabel(f"{body.replace('_', ' ')}\n{ylabel}" if c == 0 else ylabel)
    for c in range(ncols):  # the x tick labels of each column's lowest panel, and the x label
        used = [r for r, joints in enumerate(groups.values()) if c < len(joints)]
        ax = axes[used[-1], c]
        ax.xaxis.set_tick_params(labelbottom=True)
        ax.set_xlabel(xlabel)
    return fig, panels


#: Points of an artist kept in its plotted-data summary (evenly spaced, both ends included).
SUMMARY_POINTS = 9
_COLLECTORS: list = []   # (store, render) of the collections in progress (:func:`collecting`)
_RENDERERS: list = []    # (pool, jobs) of the renderings in progress (:func:`rendering`)


@contextlib.contextmanager
def rendering(pool):
    """Within the block, :func:`save_figure` hands each figure's drawing (its PDF and PNG) to a job
    of ``pool`` (a :class:`servelib.parallel.Pool`; the figure travels pickled, as it is when
    saved) and returns at once; leaving the block waits for every drawing and re-raises the first
    failure. A pool without worker processes draws each figure at once, as outside the block."""
    if not pool.parallel:
        yield
        return
    jobs: list = []
    _RENDERERS.append((pool, jobs))
    try:
        yield
    finally:
        _RENDERERS.pop()
    for job in jobs:
        job.result()


@contextlib.contextmanager
def collecting(render: bool = True):
    """Within the block, :func:`save_figure` records each figure's plotted data (:func:`plotted_data`)
    in the yielded dict ``{label: summary}``; ``render=False`` records without writing any file."""
    store: dict = {}
    _COLLECTORS.append((store, render))
    try:
        yield store
    finally:
        _COLLECTORS.pop()


def _artists(fig: Figure):
    """``(axes index, name, coordinate arrays, setter)`` of every data artist of ``fig``: lines (2-D
    and 3-D), 3-D line collections (arrows), scatter offsets. Names are ``<axes>:<kind>:<label or
    position>``, stable for a figure drawn from the same code."""
    from mpl_toolkits.mplot3d.art3d import Line3D, Line3DCollection

    from matplotlib.collections import PathCollection
    from matplotlib.lines import Line2D

    for i, ax in enumerate(fig.axes):
        for k, a in enumerate(ax.get_children()):
            label = a.get_label() if isinstance(a.get_label(), str) else ""
            name = f"{i}:{type(a).__name__}:{label if label and not label.startswith('_') else k}"
            if isinstance(a, Line3D):
                xyz = [np.asarray(v, float) for v in a.get_data_3d()]
                yield i, name, xyz, lambda v, a=a: a.set_data_3d(*v)
            elif isinstance(a, Line2D):
                xy = [np.asarray(v, float) for v in a.get_data()]
                if all(v.dtype.kind == "f" for v in xy):
                    yield i, name, xy, lambda v, a=a: a.set_data(*v)
            elif isinstance(a, Line3DCollection):
                seg = np.asarray(a._segments3d, float)
                if seg.size:
                    yield i, name, [seg[..., c].ravel() for c in range(3)], \
                        lambda v, a=a, sh=seg.shape: a.set_segments(np.stack(v, -1).reshape(sh))
            elif isinstance(a, PathCollection) and len(a.get_offsets()):
                off = np.asarray(a.get_offsets(), float)
                yield i, name, [off[:, 0], off[:, 1]], lambda v, a=a: a.set_offsets(np.stack(v, -1))


def _limits(ax) -> list:
    lims = [list(map(float, ax.get_xlim())), list(map(float, ax.get_ylim()))]
    if hasattr(ax, "get_zlim"):
        lims.append(list(map(float, ax.get_zlim())))
    return lims


def plotted_data(fig: Figure, digits: int) -> dict:
    """Put every data artist of ``fig`` on the grid of :func:`servelib.precision.snap` (``digits``
    significant digits of each coordinate array's scale), so that round-off below that grid never
    reaches a rendered byte, and return the plotted-data summary ``servelib check`` compares:
    ``{"artists": {name: {"n", "min", "max", "points"}}, "limits": [per axes [[x0, x1], ...]]}``
    (``points``: :data:`SUMMARY_POINTS` evenly spaced points of the artist, each ``[x, y(, z)]``)."""
    artists = {}
    for ax in fig.axes:  # explicit limits follow the same grid
        if not ax.get_autoscalex_on():
            ax.set_xlim(*snap(ax.get_xlim(), digits))
        if not ax.get_autoscaley_on():
            ax.set_ylim(*snap(ax.get_ylim(), digits))
        if hasattr(ax, "get_zlim") and not ax.get_autoscalez_on():
            ax.set_zlim(*snap(ax.get_zlim(), digits))
    for _, name, coords, setter in _artists(fig):
        coords = [snap(c, digits) for c in coords]
        setter(coords)
        n = len(coords[0])
        idx = np.unique(np.linspace(0, max(n - 1, 0), min(SUMMARY_POINTS, n)).round().astype(int)) if n else []
        fin = [c[np.isfinite(c)] for c in coords]
        while name in artists:
            name += "'"
        artists[name] = {"n": int(n),
                         "min": [float(f.min()) if f.size else None for f in fin],
                         "max": [float(f.max()) if f.size else None for f in fin],
                         "points": [[None if not np.isfinite(c[j]) else float(c[j]) for c in coords] for j in idx]}
    # autoscaled limits follow from the snapped data; written at the same digits
    return {"artists": artists, "limits": [[[round_sig(v, digits) for v in lim] for lim in _limits(ax)]
                                           for ax in fig.axes]}


def _atomic_savefig(fig: Figure, path: Path, fmt: str, **kw) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, **kw)


def _render(fig: Figure, saves: list) -> None:
    """Write ``fig`` once per ``(path, format, savefig keywords)`` of ``saves``, in the style."""
    with style_context():
        for path, fmt, kw in saves:
            _atomic_savefig(fig, path, fmt, **kw)


def save_figure(fig: Figure, out_dir: str | os.PathLike, label: str, *, mode: str,
                provenance: dict | None = None, formats: tuple = ("pdf", "png")) -> tuple[Path, ...]:
    """Write ``fig`` as ``<out_dir>/<label>.pdf`` (vector) and ``<label>.png`` (:data:`PNG_DPI`).

    The bytes are deterministic for a given figure and provenance: the PDF has no creation date,
    the PNG no time chunk. The provenance (inputs digest, package versions, command, mode) is stored
    in the PDF's ``Subject``/``Keywords`` and in PNG text chunks (``Description`` holds the whole
    provenance as JSON; ``servelib:mode``, ``servelib:inputs`` are separate chunks). Each file is
    written to a temporary file in ``out_dir`` and renamed, so no partial file remains on failure.
    Inside :func:`rendering` a job of its pool draws the files, which exist once the block has ended.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Any figure (from :func:`figure` or pyplot).
    out_dir : path
        Output folder (created if missing), normally ``paper/figures``.
    label : str
        The paper's label (``flatServe3D``, ``torque7``, ...): letters, digits, ``_ . -``.
    mode : {"paper", "physics"}
        The pipeline mode the figure was made in.
    provenance : dict, optional
        From :func:`provenance`; computed here when omitted.
    formats : tuple of str
        Which of ``"pdf"``, ``"png"`` to write (default both; PNG alone skips the PDF's glyph
        embedding, about half the time of a figure).

    Returns
    -------
    tuple of Path
        ``(pdf_path, png_path)`` by default: the files written, in ``formats`` order.
    """
    if not isinstance(label, str) or not _LABEL_RE.match(label):
        raise InputError(f"label must be letters, digits, '_', '.', '-' (a paper label), got {label!r}")
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    prov = _check_provenance(provenance if provenance is not None else make_provenance())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    pkgs = "".join(f"{k}={v}; " for k, v in sorted(prov.get("packages", {}).items()))
    subject = f"servelib figure {label}; mode={mode}; inputs_sha256={prov['inputs_sha256']}"
    pdf_meta = {"Title": label, "Subject": subject, "Keywords": f"{pkgs}command={prov['command']}",
                "Creator": "servelib", "CreationDate": None, "ModDate": None}
    png_meta = {"Title": label, "Software": "servelib (matplotlib)",
                "Description": json.dumps({"mode": mode, **prov}, sort_keys=True),
                "servelib:mode": mode, "servelib:inputs": str(prov["inputs_sha256"])}
    pdf, png = out / f"{label}.pdf", out / f"{label}.png"
    if not formats or any(f not in ("pdf", "png") for f in formats):
        raise InputError(f"formats must be a non-empty subset of ('pdf', 'png'), got {formats!r}")
    with style_context():
        summary = plotted_data(fig, Precision.from_data().family(f"figure.{label}").digits)
        if _COLLECTORS:
            store, render = _COLLECTORS[-1]
            store[label] = summary
            if not render:
                return ()
        saves = [(pdf, "pdf", {"metadata": pdf_meta}) if f == "pdf" else
                 (png, "png", {"metadata": png_meta, "dpi": PNG_DPI}) for f in formats]
        if _RENDERERS:
            pool, jobs = _RENDERERS[-1]
            jobs.append(pool.submit(_render, fig, saves))
        else:
            _render(fig, saves)
    return tuple(pdf if f == "pdf" else png for f in formats)
