"""Table 1 of the paper ("Final joint angles (degrees) for different serve types"), ours beside the
paper's (floor 5, artifacts).

:func:`write_table1` takes impact-posture results (``servelib.ik.ServePosture``, one per serve) and
writes ``table1.csv``, ``table1.tex`` and ``table1.md``: for each serve our final angle, the
paper's (``data/paper.toml``, reference only), and the difference, then the RMS difference over
theta_1..theta_10, the achieved face-normal dot products (with our target normal and with the
ball's launch direction), the head position and its error, and the hip height. A value the IK left on
a bound (``IKResult.active_bounds``) is marked (:data:`BOUND_MARKS`: a dagger at the upper bound, a
double dagger at the lower one) and the active bounds are listed under the table with their values
and KKT multipliers. Each file says which pipeline mode (paper / physics) made it. Nothing is
recomputed: every number comes from the results.
Files are written to a temporary file in the folder and renamed (atomic).
Angles in degrees (as the paper prints them), lengths in metres.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from servelib.errors import InputError
from servelib.precision import Precision
from servelib.io import atomic_write_text
from servelib.kinematics import N_JOINTS, default_chain
from servelib.params import load
from servelib.provenance import stamp

#: The paper's column order in Table 1.
TABLE1_SERVES = ("flat", "kick", "slice")
#: Serve order of the law table (the paper's order of Sec. 3).
SERVES = ("flat", "slice", "kick")
#: Joints in the RMS (the grip angles 11, 12 are fixed inputs, equal by construction).
RMS_JOINTS = 10
#: Marks of a bound-limited cell: ``{side: (plain text, LaTeX)}``.
BOUND_MARKS = {"upper": ("†", r"$^{\dagger}$"), "lower": ("‡", r"$^{\ddagger}$")}
#: The footnote explaining :data:`BOUND_MARKS`.
BOUND_NOTE = ("{upper} at its upper bound, {lower} at its lower bound (joints: range-of-motion limits of "
              "data/ik.toml; hip height: hip.lower / hip.upper): the IK solution lies within "
              "{tol_q} rad (joints) / {tol_h} m (hip) of it; the KKT multiplier is the rate at which the "
              "IK cost would fall were the bound relaxed (> 0: the bound decides that coordinate)")


def table1_frame(rows: dict):
    """The numbers of Table 1 as a pandas DataFrame (index: quantity; columns: serve x
    (ours, paper, diff) where applicable). ``rows``: ``{serve: ServePosture}`` for the serves of
    :data:`TABLE1_SERVES` present."""
    import pandas as pd

    serves, mode = _check_rows(rows)
    paper = load("paper")
    data, index = {}, []
    for j in range(N_JOINTS):
        index.append(f"theta_{j + 1}")
    summary = ["rms_diff_deg", "dot_target", "dot_ball", "angle_target_deg", "angle_ball_deg", "head_x_B",
               "head_y_B", "head_z_B", "position_error_m", "hip_height_m"]
    for s in serves:
        r = rows[s]
        ours = np.rad2deg(r.ik.q)
        ref = paper.array(f"serve.{s}.q_final", "deg", (N_JOINTS,))
        diff = ours - ref
        b = r.launch_velocity_W / np.linalg.norm(r.launch_velocity_W)
        dot_b = float(r.ik.n_rkt_W @ b)
        extra = [float(np.sqrt(np.mean(diff[:RMS_JOINTS] ** 2))), r.ik.dot, dot_b,
                 float(np.degrees(np.arccos(np.clip(r.ik.dot, -1, 1)))),
                 float(np.degrees(np.arccos(np.clip(dot_b, -1, 1)))),
                 *map(float, r.ik.r_head_W), r.ik.position_error, r.ik.hip_height]
        data[(s, "ours")] = list(ours) + extra
        data[(s, "paper")] = list(ref) + [np.nan] * len(extra)
        data[(s, "diff")] = list(diff) + [np.nan] * len(extra)
    df = pd.DataFrame(data, index=index + summary)
    df.columns = pd.MultiIndex.from_tuples(df.columns, names=["serve", "column"])
    df.attrs["mode"] = mode
    return df


def _check_rows(rows):
    if not isinstance(rows, dict) or not rows:
        raise InputError("rows must be a non-empty dict {serve: ServePosture}")
    bad = [s for s in rows if s not in TABLE1_SERVES]
    if bad:
        raise InputError(f"rows keys must be among {TABLE1_SERVES}, got {bad}")
    models = {s: getattr(rows[s], "model", None) for s in rows}
    other = {s: m.name for s, m in models.items() if m is not None and not m.presentation.paper}
    if other:
        raise InputError(f"Table 1 is the paper's table of its 12-DOF chain ({default_chain()}, theta_1..theta_12); "
                         f"rows {other} are postures of another chain")
    modes = {rows[s].mode for s in rows}
    if len(modes) != 1:
        raise InputError(f"all rows must come from one mode (paper or physics), got {sorted(modes)}")
    return [s for s in TABLE1_SERVES if s in rows], modes.pop()


def _fmt(v, nd=2):
    if v is None or np.isnan(v):
        return ""
    return f"{round(float(v), nd) + 0.0:.{nd}f}"   # + 0.0: no "-0.00"


_SUMMARY_LABELS = {
    "rms_diff_deg": ("RMS diff theta_1..10", "deg", 2),
    "dot_target": ("n_rkt . n_target", "1", 10),
    "dot_ball": ("n_rkt . v_ball (unit)", "1", 4),
    "angle_target_deg": ("angle(n_rkt, n_target)", "deg", 4),
    "angle_ball_deg": ("angle(n_rkt, v_ball)", "deg", 2),
    "head_x_B": ("head x (body frame)", "m", 4),
    "head_y_B": ("head y (body frame)", "m", 4),
    "head_z_B": ("head z (body frame)", "m", 4),
    "position_error_m": ("head position error", "m", 1),
    "hip_height_m": ("hip height", "m", 4),
}


def _cell(key, v):
    if key == "position_error_m" and not np.isnan(v):
        w = Precision.from_data().written(f"table1.{key}", float(v))
        return w if isinstance(w, str) else f"{w:.1e}"
    return _fmt(v, _SUMMARY_LABELS[key][2] if key in _SUMMARY_LABELS else 2)


def _csv_value(path: str, v) -> str:
    """A CSV cell: the number at the digits of its family (``data/replication.toml``), round-off
    as its bound, NaN as empty."""
    v = float(v)
    if np.isnan(v):
        return ""
    w = Precision.from_data().written(path, v)
    return w if isinstance(w, str) else repr(w + 0.0)


def _table1_cells(key: str, ours, paper) -> dict:
    """Table 1's ``ours``, ``paper`` and ``diff`` cells of one row: ``ours`` at its family's digits,
    and ``diff`` = written ``ours`` - ``paper`` at the decimal place of ``ours`` (so the three
    cells add up as printed, and no digit finer than ``ours`` is shown)."""
    path = f"table1.{key}"
    out = {"ours": _csv_value(path, ours), "paper": _csv_value(path, paper), "diff": ""}
    ours, paper = float(ours), float(paper)
    if np.isnan(ours) or np.isnan(paper):
        return out
    w = Precision.from_data().written(path, ours)
    if isinstance(w, str):   # round-off: the difference is the paper's value to that bound
        out["diff"] = _csv_value(path, -paper) if paper else w
        return out
    fam = Precision.from_data().family(path)
    decimals = fam.digits - 1 - (int(np.floor(np.log10(abs(w)))) if w else 0)
    out["diff"] = repr(round(w - paper, max(decimals, 0)) + 0.0)
    return out


def _bound_sides(rows: dict, serves) -> dict:
    """``{(row key, serve): side}`` of the cells on a bound: ``theta_<j>`` rows and ``hip_height_m``."""
    out = {}
    for s in serves:
        for b in rows[s].ik.active_bounds:
            key = "hip_height_m" if b.joint == 0 else f"theta_{b.joint}"
            out[(key, s)] = b.side
    return out


def _mark(marks: dict, key: str, serve: str, latex: int = 0) -> str:
    side = marks.get((key, serve))
    return "" if side is None else BOUND_MARKS[side][latex]


def _csv_bounds(posture) -> str:
    """``"theta_10 upper 20 deg (nu 0.803 1/rad); ..."`` or ``"none"``."""
    parts = []
    for b in posture.ik.active_bounds:
        v, u = b.bound_display
        parts.append(f"{b.variable} {b.side} {v:g} {u} (nu {b.multiplier:.6g} {'1/rad' if b.unit == 'rad' else '1/m'})")
    return "; ".join(parts) or "none"


def _tex_text(text: str) -> str:
    """Plain text -> LaTeX text (underscores escaped; the LaTeX marks hold none)."""
    return text.replace("_", r"\_")


def _bound_lines(rows: dict, serves) -> list:
    """One line per serve listing its active bounds (or "none")."""
    return [f"{s}: " + ("; ".join(b.describe() for b in rows[s].ik.active_bounds) or "none") for s in serves]


def _bound_note(rows: dict, serves, latex: bool = False) -> str:
    tq = sorted({rows[s].ik.tol_active for s in serves})
    th = sorted({rows[s].ik.tol_active_hip for s in serves})
    k = 1 if latex else 0
    return BOUND_NOTE.format(upper=BOUND_MARKS["upper"][k], lower=BOUND_MARKS["lower"][k],
                             tol_q="/".join(f"{t:g}" for t in tq), tol_h="/".join(f"{t:g}" for t in th))


def write_table1(rows: dict, out_dir, *, provenance: dict | None = None) -> tuple:
    """Write ``table1.csv``, ``table1.tex`` and ``table1.md`` into ``out_dir`` (atomic).

    Parameters
    ----------
    rows : dict
        ``{serve: servelib.ik.ServePosture}`` (serves of :data:`TABLE1_SERVES`, one mode).
    out_dir : path
        Normally ``paper/tables`` (created if missing).
    provenance : dict, optional
        ``servelib.provenance.provenance()``; its ``inputs_sha256`` is printed in the files.

    Returns
    -------
    (csv_path, tex_path, md_path) : tuple of Path
    """
    df = table1_frame(rows)
    mode = df.attrs["mode"]
    serves = list(dict.fromkeys(df.columns.get_level_values(0)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    head = (f"Table 1 (final joint angles, deg): servelib ({mode} mode) beside the paper's; "
            f"diff = ours - paper; {stamp(provenance or {})}")
    ik_note = ("IK: weighted least change from the Figure-1 angles, head at the impact point, face normal "
               "= impact-model target, literature joint limits, theta_11/12 fixed, hip height free (servelib.ik)")
    marks = _bound_sides(rows, serves)
    note = _bound_note(rows, serves)
    bound_lines = _bound_lines(rows, serves)
    # CSV
    buf = io.StringIO()
    buf.write(f"# {head}\n# mode={mode}\n# {ik_note}\n# active bounds (row active_bounds): {note}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["quantity", "unit"] + [f"{s}_{c}" for s in serves for c in ("ours", "paper", "diff")])
    for key in df.index:
        unit = "deg" if key.startswith("theta") else _SUMMARY_LABELS[key][1]
        w.writerow([key, unit] + [_table1_cells(key, df.loc[key, (s, "ours")], df.loc[key, (s, "paper")])
                                  [c] for s in serves for c in ("ours", "paper", "diff")])
    w.writerow(["active_bounds", "-"] + [_csv_bounds(rows[s]) if c == "ours" else "" for s in serves
                                         for c in ("ours", "paper", "diff")])
    w.writerow(["mode", "-"] + [mode if c == "ours" else "" for s in serves for c in ("ours", "paper", "diff")])
    atomic_write_text(out / "table1.csv", buf.getvalue())
    # LaTeX
    cols = "l" + "rrr" * len(serves)
    lines = [f"% {head}", r"\begin{table}[htbp]", r"\centering",
             rf"\caption{{Final joint angles (degrees): servelib, \emph{{{mode}}} mode, beside the paper's "
             r"Table~1 ($\Delta$ = ours $-$ paper), with the achieved face normals and head positions.}",
             r"\label{tab:joint_angles_servelib}", rf"\begin{{tabular}}{{{cols}}}", r"\toprule",
             "Joint & " + " & ".join(rf"\multicolumn{{3}}{{c}}{{{s.capitalize()} (Final)}}" for s in serves)
             + r" \\",
             " & " + " & ".join(r"ours & paper & $\Delta$" for _ in serves) + r" \\", r"\midrule"]
    for j in range(N_JOINTS):
        key = f"theta_{j + 1}"
        lines.append(rf"$\theta_{{{j + 1}}}$ & " + " & ".join(
            f"{_fmt(df.loc[key, (s, 'ours')])}{_mark(marks, key, s, 1)} & {_fmt(df.loc[key, (s, 'paper')])} & "
            f"{_fmt(df.loc[key, (s, 'diff')])}" for s in serves) + r" \\")
    lines.append(r"\midrule")
    for key, (label, unit, _) in _SUMMARY_LABELS.items():
        tl = label.replace("_", r"\_").replace(".", r"$\cdot$", 1) if "n_rkt" in label else label.replace("_", r"\_")
        lines.append(f"{tl} ({unit}) & " + " & ".join(
            rf"\multicolumn{{3}}{{c}}{{{_cell(key, df.loc[key, (s, 'ours')])}{_mark(marks, key, s, 1)}}}"
            for s in serves) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}",
              r"\par\smallskip\footnotesize " + _tex_text(_bound_note(rows, serves, latex=True)) + ".",
              r"\par Active bounds: " + "; ".join(_tex_text(ln) for ln in bound_lines) + ".",
              r"\end{table}", ""]
    atomic_write_text(out / "table1.tex", "\n".join(lines))
    # Markdown
    md = [f"<!-- {head} -->", f"**Table 1, servelib {mode} mode** (deg; diff = ours - paper). {ik_note}.", "",
          "| joint | " + " | ".join(f"{s} ours | {s} paper | {s} diff" for s in serves) + " |",
          "|---|" + "---:|" * (3 * len(serves))]
    for j in range(N_JOINTS):
        key = f"theta_{j + 1}"
        md.append(f"| theta_{j + 1} | " + " | ".join(
            f"{_fmt(df.loc[key, (s, 'ours')])}{_mark(marks, key, s)} | {_fmt(df.loc[key, (s, 'paper')])} | "
            f"{_fmt(df.loc[key, (s, 'diff')])}" for s in serves) + " |")
    md += ["", "| quantity | unit | " + " | ".join(serves) + " |", "|---|---|" + "---:|" * len(serves)]
    for key, (label, unit, _) in _SUMMARY_LABELS.items():
        md.append(f"| {label} | {unit} | " + " | ".join(_cell(key, df.loc[key, (s, 'ours')]) + _mark(marks, key, s)
                                                      for s in serves) + " |")
    md.append("| mode | - | " + " | ".join(mode for _ in serves) + " |")
    md += ["", f"{note}.", "", "Active bounds:", ""] + [f"- {ln}" for ln in bound_lines]
    atomic_write_text(out / "table1.md", "\n".join(md) + "\n")
    return out / "table1.csv", out / "table1.tex", out / "table1.md"


#: Columns of the law table: (results key path under serves.<serve>.laws.<law>, header, unit, digits).
LAW_COLUMNS = (("T", "T", "s", 3), ("cost", "own cost", "-", ".4g"), ("iterations", "iterations", "1", 0),
               ("trunk_peak", "peak trunk |tau1..3|", "N m", 0),
               ("anatomical_peak.shoulder_internal_rotation", "shoulder IR moment at MER", "N m", 1),
               ("shoulder_ir_ratio", "IR at MER / Elliott et al. 2003 at MER (the player's group)", "1", 2),
               ("anatomical_peak.shoulder_horizontal_adduction_pct_bw_height", "peak horizontal adduction (+ adduction)", "% BW height", 1),
               ("shoulder_hadd_ratio", "peak horizontal adduction / Elliott et al. 2003 peak (the player's group)", "1", 2),
               ("anatomical_peak.wrist_flexion", "peak wrist flexion moment", "N m", 1),
               ("anatomical_peak.wrist_radial_deviation", "peak radial-deviation moment", "N m", 1),
               ("speed_ratio_max", "largest speed / Fleisig mean", "1", 2),
               ("sequence", "peak-speed times torso, arm, hand, racket", "ms before impact", 0),
               ("goals_met", "goals met (IR band at MER, trunk, speeds, sequence, no joint at its cap at impact)", "-", 0))


def _law_cell(L: dict, key: str):
    if key == "speed_ratio_max":
        return max(L["speed_ratio_fleisig"].values())
    if key == "sequence":
        return " / ".join(f"{1e3 * (L['T'] - L['sequence_time'][b]):.0f}" for b in ("torso", "arm", "hand", "racket"))
    if key == "goals_met":
        g = L["goals"]
        return "".join("-" if g[k] is None else "y" if g[k] else "n" for k in ("shoulder_ir_in_band", "trunk_within_bound",
                                                       "speeds_within_band", "proximal_to_distal",
                                                       "no_joint_at_cap_at_impact"))
    v = L
    for part in key.split("."):
        v = v[part]
    return "n/a" if v is None else v  # a value at an event the chain cannot show (MER without an elbow)


def write_laws_table(results: dict, out_dir, *, provenance: dict | None = None) -> tuple:
    """Write ``laws.csv`` and ``laws.md`` into ``out_dir`` (atomic): one row per serve and law of
    ``results["serves"][serve]["laws"]`` (:meth:`servelib.laws.compare.LawComparison.as_dict`),
    the columns of :data:`LAW_COLUMNS`. Reads results only. Returns ``(csv_path, md_path)``."""
    serves = [s for s in SERVES if s in results.get("serves", {}) and "laws" in results["serves"][s]]
    if not serves:
        raise InputError("results must hold serves.<serve>.laws to write the law table")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mode = results.get("mode", "")
    head = f"Trajectory laws side by side (servelib.laws.compare); mode={mode}; {stamp(provenance or {})}"
    buf = io.StringIO()
    buf.write(f"# {head}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["serve", "law"] + [f"{k} ({u})" for k, _, u, _ in LAW_COLUMNS])
    md = [f"<!-- {head} -->", "", "| serve | law | " + " | ".join(f"{h} ({u})" for _, h, u, _ in LAW_COLUMNS) + " |",
          "|---|---|" + "---|" * len(LAW_COLUMNS)]
    for s in serves:
        for law, L in results["serves"][s]["laws"].items():
            vals = [_law_cell(L, k) for k, _, _, _ in LAW_COLUMNS]
            w.writerow([s, law] + [_csv_value(f"laws.{k} ({u})", v) if isinstance(v, float) else v
                                   for v, (k, _, u, _) in zip(vals, LAW_COLUMNS)])
            md.append(f"| {s} | {law} | " + " | ".join(
                (f"{v:{d}}" if isinstance(d, str) else f"{v:.{d}f}")
                if isinstance(v, (float, int)) and not isinstance(v, bool) else str(v)
                for v, (_, _, _, d) in zip(vals, LAW_COLUMNS)) + " |")
    if any(" n/a |" in line for line in md):
        md += ["", "n/a: the chain has no elbow (one rigid shoulder-to-wrist arm), so it has no maximal external "
                   "rotation, the event of Elliott et al. 2003's moments (servelib.anatomy.has_elbow); the goal "
                   "letter of the IR band is then '-' (not evaluable) and the plausibility verdict uses the other goals."]
    atomic_write_text(out / "laws.csv", buf.getvalue())
    atomic_write_text(out / "laws.md", "\n".join(md) + "\n")
    return out / "laws.csv", out / "laws.md"
