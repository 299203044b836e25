"""Figures of the trajectory-law comparison (floor 5, artifacts): ``lawComparison`` and
``kinematicSequence``.

Both read the ``results.json`` object (``serves.<serve>.laws.<law>``, written by
:meth:`servelib.laws.compare.LawComparison.as_dict`) and only draw.

* :func:`law_comparison_figure`: per law (x, named with its plausibility verdict) and serve (bars),
  the shoulder internal-rotation moment at the swing's maximal external rotation as a multiple of
  Elliott et al. 2003's mean at MER (band of data/laws.toml shaded; on a chain without an elbow,
  which has no MER, the horizontal-adduction peak of the adduction sign over Elliott's), the peak
  trunk torque |tau_1..3| (N m, log axis, bound dashed) and the largest peak joint speed as a
  multiple of Fleisig et al. 2003's mean for that motion (band dashed).
* :func:`kinematic_sequence_figure`: the coaches' kinematic-sequence plot, one panel per law (rows)
  and serve (columns): each segment's angular speed |omega| (deg/s) against the time to impact
  (ms, impact at 0), its peak marked with a dot; the segments are those of the results
  (``segment_speed``), so another chain's bodies are drawn too.
"""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from servelib.errors import InputError
from servelib.figures.style import SERVE_COLORS, SERVES, figure, legends_above, save_figure

#: Segment colours of the kinematic-sequence plot (proximal to distal).
SEGMENT_COLORS = {"torso": "#4c4c4c", "arm": "#1f77b4", "hand": "#ff7f0e", "racket": "#2ca02c"}
#: Line styles: the hand dashed, drawn after the racket (with the grip frozen, theta11 and theta12 of
#: the paper fixed, hand and racket are one rigid body and their curves coincide).
SEGMENT_STYLES = {"torso": "-", "arm": "-", "hand": (0, (2, 2)), "racket": "-"}
#: Drawing order of the paper chain's segments (the hand after the racket, see above).
PAPER_SEGMENTS = ("torso", "arm", "racket", "hand")
#: Colours of the segments of another chain (``segment_speed`` keys not in SEGMENT_COLORS), in order.
OTHER_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f")


def _segments(results: dict, serves, names) -> tuple:
    """The segments of the kinematic sequence (the ``segment_speed`` keys; the paper chain's in
    :data:`PAPER_SEGMENTS` order) with their colours and line styles."""
    keys = list(results["serves"][serves[0]]["laws"][names[0]]["segment_speed"])
    segs = list(PAPER_SEGMENTS) if set(keys) == set(PAPER_SEGMENTS) else keys
    extra = iter(OTHER_COLORS * (1 + len(segs) // len(OTHER_COLORS)))
    colors = {b: SEGMENT_COLORS[b] if b in SEGMENT_COLORS else next(extra) for b in segs}
    return segs, colors, {b: SEGMENT_STYLES.get(b, "-") for b in segs}


def _laws_of(results: dict) -> tuple[list, list]:
    serves = [s for s in SERVES if s in results.get("serves", {}) and "laws" in results["serves"][s]]
    if not serves:
        raise InputError("results must hold serves.<serve>.laws (servelib.pipeline.run(compare=...)), found none")
    names = list(results.get("laws_compared") or results["serves"][serves[0]]["laws"])
    return serves, names


def _plausibility_label(results: dict, serves: list, law: str) -> str:
    """The law's name with its verdict: ``"torque (not plausible)"`` when a serve's swing misses a
    plausibility goal (among them: a joint at its speed cap at impact)."""
    ok = [results["serves"][s]["laws"][law].get("plausible") for s in serves]
    return law if any(v is None for v in ok) else f"{law} ({'plausible' if all(ok) else 'not plausible'})"


def law_comparison_figure(results: dict, goals: dict):
    """The ``lawComparison`` figure; ``goals``: ``{"ir_band": (lo, hi), "trunk_max": N m,
    "speed_factor": 1}`` (data/laws.toml [plausibility]). Returns ``(fig, axes)``."""
    serves, names = _laws_of(results)
    fig, axes = figure(1, 3, width="double", aspect=0.36)
    x = np.arange(len(names))
    wbar = 0.8 / len(serves)
    # A chain without an elbow has no maximal external rotation (servelib.anatomy.has_elbow): its first
    # panel is the horizontal-adduction peak of the adduction sign, the one Elliott et al. 2003 report.
    at_mer = any(results["serves"][s]["laws"][n].get("shoulder_ir_ratio") is not None for s in serves for n in names)
    first = (("shoulder_ir_ratio", "shoulder IR moment at MER\n/ Elliott 2003 at MER", False) if at_mer else
             ("shoulder_hadd_ratio", "peak horizontal adduction\n/ Elliott 2003 peak", False))
    panels = (first,
              ("trunk_peak", r"peak trunk $|\tau_{1..3}|$ (N m)", True),
              ("speed_ratio_max", "largest peak joint speed\n/ Fleisig 2003 mean", False))
    for ax, (key, label, log) in zip(axes, panels):
        for k, s in enumerate(serves):
            L = results["serves"][s]["laws"]
            vals = [max(L[n]["speed_ratio_fleisig"].values()) if key == "speed_ratio_max" else L[n][key] for n in names]
            ax.bar(x + (k - (len(serves) - 1) / 2) * wbar, vals, wbar, color=SERVE_COLORS[s], label=s)
        ax.set_xticks(x, [_plausibility_label(results, serves, n) for n in names], rotation=30, ha="right")
        ax.set_ylabel(label)
        if log:
            ax.set_yscale("log")
    if at_mer:
        axes[0].axhspan(*goals["ir_band"], color="0.85", zorder=0)
    else:
        axes[0].axhline(1.0, color="0.5", ls=":", lw=0.8)
    axes[1].axhline(goals["trunk_max"], color="k", ls="--", lw=0.8)
    axes[2].axhline(goals["speed_factor"], color="k", ls="--", lw=0.8)
    axes[2].axhline(1.0, color="0.5", ls=":", lw=0.8)
    h = [Patch(color=SERVE_COLORS[s]) for s in serves] + [Patch(color="0.85"), Line2D([], [], color="k", ls="--", lw=0.8)]
    legends_above(fig, axes[1], (h if at_mer else h[:len(serves)] + h[-1:],
                                 serves + (["plausible band"] if at_mer else []) + ["bound"]))
    return fig, axes


def kinematic_sequence_figure(results: dict):
    """The ``kinematicSequence`` figure (module docstring). Returns ``(fig, axes)``, axes (laws, serves)."""
    serves, names = _laws_of(results)
    segs, colors, styles = _segments(results, serves, names)
    fig, axes = figure(len(names), len(serves), width="double", aspect=0.25 * len(names), sharex=True,
                       sharey=True, squeeze=False)
    for i, n in enumerate(names):
        for k, s in enumerate(serves):
            L, ax = results["serves"][s]["laws"][n], axes[i, k]
            t = np.asarray(L["t"], dtype=float)
            for b in segs:
                w = np.rad2deg(np.asarray(L["segment_speed"][b], dtype=float))
                ax.plot(1e3 * (t - L["T"]), w, color=colors[b], lw=1.0, ls=styles[b])
                tp = L["sequence_time"][b]
                ax.plot([1e3 * (tp - L["T"])], [np.rad2deg(L["sequence_peak_speed"][b])], "o", ms=3.5,
                        color=colors[b])
            if i == 0:
                ax.text(0.03, 0.95, s, transform=ax.transAxes, va="top", fontsize="small")
            if k == 0:
                ax.set_ylabel(f"{n}\n" + r"$|\omega|$ (deg/s)")
            if i == len(names) - 1:
                ax.set_xlabel("time to impact (ms)")
    h = [Line2D([], [], color=colors[b], ls=styles[b], marker="o", ms=3.5) for b in segs]
    legends_above(fig, axes[0, len(serves) // 2], (h, segs + []))
    return fig, axes


def make_law_figures(out_dir, results: dict, goals: dict, *, mode: str, provenance: dict) -> list:
    """Write ``lawComparison`` and ``kinematicSequence`` (PDF + PNG); returns the paths."""
    written = []
    written += save_figure(law_comparison_figure(results, goals)[0], out_dir, "lawComparison", mode=mode,
                           provenance=provenance)
    written += save_figure(kinematic_sequence_figure(results)[0], out_dir, "kinematicSequence", mode=mode,
                           provenance=provenance)
    return written
