"""Design the serves of a squad (floor 5, beside :mod:`servelib.serve`; ``servelib serve a.toml
b.toml ...`` and ``servelib serve --squad players.csv``).

A squad is a list of requests (:class:`Job`): several request files, or each player of a CSV file
(:data:`PLAYER_COLUMNS`, optionally :data:`OPTIONAL_COLUMNS`; README.md "Design a serve") times
each serve of the request files given beside it, or of the three default serves
(``data/serve.toml`` [squad]: flat, slice, kick, the speeds by the player's sex). :func:`design_squad`
designs every request on the machine's cores (:func:`servelib.parallel.pool`, one process each),
writes each design into ``OUT/<name>/`` as ``servelib serve`` does (``results.json``, ``figures/``,
``serve.rrd``), then ``OUT/squad.csv``, ``OUT/squad.md`` and the comparison figure
``OUT/squad.png``, published as one set (:class:`servelib.io.Publisher`). A request the designer
refuses is a row with its one-line reason; the others still design.
"""

from __future__ import annotations

import copy
import csv
import io as _io
import math
import re
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from servelib import parallel, serve
from servelib.errors import InputError, ServelibError
from servelib.params import load

#: The columns every squad CSV has (one player a row).
PLAYER_COLUMNS = ("name", "height", "mass", "sex", "hand")
#: The columns it may have: they override every serve of the player (``kind``: only the serves of
#: that kind).
OPTIONAL_COLUMNS = ("speed", "target", "court", "kind")
#: The default serves of a squad without request files (``data/serve.toml`` [squad]).
DEFAULT_SERVES = ("flat", "slice", "kick")
#: The columns of ``squad.csv`` before the literature ratios.
CSV_FIELDS = ("design", "player", "serve", "sex", "hand", "height_m", "mass_kg", "court", "target", "law",
              "speed_m_s", "speed_requested", "racket_head_speed_m_s", "bounce_x_m", "bounce_y_m", "T_s",
              "status", "plausible", "reasons")
NAME = re.compile(r"[A-Za-z0-9_.-]{1,64}")


@dataclass(frozen=True)
class Job:
    """One request of a squad: ``name`` its folder (``OUT/<name>/``, the design's label), ``player``
    and ``serve`` the row it fills, ``tables`` the request (:data:`servelib.serve.SCHEMA` tables),
    ``where`` what messages call it."""

    name: str
    player: str
    serve: str
    tables: dict
    where: str


# --------------------------------------------------------------------------------------------------
# The requests
# --------------------------------------------------------------------------------------------------
def default_serves(sex: str) -> dict:
    """``{kind: request tables}`` of the three default serves for a player of ``sex`` (``male`` /
    ``female``; another value picks the men's speeds and is refused by the request itself)."""
    d, out = load("serve"), {}
    col = 1 if sex == "female" else 0
    for k in DEFAULT_SERVES:
        top, side = d.array(f"squad.{k}_spin", "rpm", (2,), 0.0, 1e4)
        out[k] = {"ball": {"speed": float(d.array(f"squad.{k}_speed", "m/s", (2,), 1.0, 100.0)[col]),
                           "topspin_rpm": float(top), "sidespin_rpm": float(side)},
                  "aim": {"target": d.string(f"squad.{k}_target", tuple(serve.TARGETS))},
                  "label": {"kind": k}}
    return out


def _number(text: str):
    """A CSV cell as a float when it reads as one, else the text (the request names it if bad)."""
    try:
        v = float(text)
    except ValueError:
        return text
    return v if math.isfinite(v) else text


def read_players(path) -> list:
    """The rows of a squad CSV as dicts of stripped strings (empty optional cells dropped); an
    :class:`InputError` naming the file for an unreadable file, a missing or unknown column, a
    player name that is not 1-64 letters, digits, ``_ . -`` or given twice."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"--squad {p}: cannot read the file ({getattr(exc, 'strerror', None) or exc})") from None
    try:
        rows = list(csv.reader(ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")))
    except csv.Error as exc:
        raise InputError(f"--squad {p}: not a CSV file ({exc})") from None
    if not rows:
        raise InputError(f"--squad {p}: empty; the first line names the columns "
                         f"{', '.join(PLAYER_COLUMNS)} (optionally {', '.join(OPTIONAL_COLUMNS)})")
    head = [h.strip() for h in rows[0]]
    for h in head:
        if h not in PLAYER_COLUMNS + OPTIONAL_COLUMNS:
            raise InputError(f"--squad {p}: unknown column {h!r}; allowed: {', '.join(PLAYER_COLUMNS + OPTIONAL_COLUMNS)}")
    if len(set(head)) != len(head):
        raise InputError(f"--squad {p}: a column is named twice in {head}")
    missing = [c for c in PLAYER_COLUMNS if c not in head]
    if missing:
        raise InputError(f"--squad {p}: missing column {missing[0]!r}; required: {', '.join(PLAYER_COLUMNS)}")
    out, seen = [], set()
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(head):
            raise InputError(f"--squad {p}: line {i} has {len(r)} cells, the header {len(head)}")
        row = {h: v.strip() for h, v in zip(head, r) if v.strip() or h in PLAYER_COLUMNS}
        if not NAME.fullmatch(row["name"]) or not row["name"].strip("."):
            raise InputError(f"--squad {p}: line {i}: player name must be 1-64 letters, digits, '_', '.', '-', "
                             f"got {row['name']!r}")
        if row["name"] in seen:
            raise InputError(f"--squad {p}: line {i}: player {row['name']!r} is given twice")
        seen.add(row["name"])
        out.append(row)
    if not out:
        raise InputError(f"--squad {p}: no players below the header")
    return out


def check_name(name: str, where: str) -> str:
    """``name`` when it can name a design's folder (1-64 letters, digits, ``_ . -``, not only dots),
    else an :class:`InputError` naming ``where``."""
    if not isinstance(name, str) or not NAME.fullmatch(name) or not name.strip("."):
        raise InputError(f"{where}: a design's name must be 1-64 letters, digits, '_', '.', '-' (not only dots), "
                         f"got {name!r}")
    return name


def _kind_of(tables: dict) -> str | None:
    """The serve kind of a request (``label.kind``, else from its spin), ``None`` if it has none."""
    k = tables.get("label", {}).get("kind")
    if k:
        return k
    try:
        return serve.ServeRequest.from_dict(copy.deepcopy(tables)).kind
    except ServelibError:
        return None


def file_jobs(files: list) -> list:
    """One :class:`Job` per request file (tables as :func:`servelib.serve.request_tables` reads
    them), named by its ``label.name`` or else by the file's stem; two of one name are an error."""
    jobs, seen = [], {}
    for tables, where in files:
        lab = tables.setdefault("label", {})
        name = check_name(lab.get("name") or re.sub(r"[^A-Za-z0-9_.-]", "_", Path(where).stem)[:64], where)
        if name in seen:
            raise InputError(f"requests {seen[name]} and {where} are both named {name!r}: give each a label.name")
        seen[name] = where
        lab["name"] = name
        jobs.append(Job(name=name, player=str(tables.get("player", {}).get("name", "")) or "-",
                        serve=name, tables=tables, where=where))
    return jobs


def player_jobs(players: list, serves: list | None) -> list:
    """Each player (:func:`read_players`) times each serve: ``serves`` the ``(tables, where)`` of
    request files, or ``None`` for :func:`default_serves`. The player's columns override the
    request's ``[player]``, ``speed``/``target``/``court`` its keys; ``kind`` keeps the serves of
    that kind only. A design is named ``<player>_<serve>``."""
    jobs = []
    for row in players:
        pl = {"height": _number(row["height"]), "mass": _number(row["mass"]), "sex": row["sex"], "hand": row["hand"]}
        if serves is None:
            mine = [(t, f"the default {k} serve") for k, t in default_serves(row["sex"]).items()]
        else:
            mine = [(copy.deepcopy(t), where) for t, where in serves]
        named = []
        for tables, where in mine:
            lab = tables.setdefault("label", {})
            label = lab.get("name") or (lab.get("kind") if serves is None else Path(where).stem)
            named.append((re.sub(r"[^A-Za-z0-9_.-]", "_", str(label)), tables, where))
        if "kind" in row:
            keep = [x for x in named if _kind_of(x[1]) == row["kind"]]
            if not keep:
                kinds = sorted({_kind_of(x[1]) or "?" for x in named})
                jobs.append(Job(name=f"{row['name']}_{row['kind']}"[:64], player=row["name"], serve=row["kind"],
                                tables={"refused": f"player {row['name']}: kind {row['kind']!r} is none of the "
                                                   f"serves' kinds ({', '.join(kinds)})"}, where="the squad CSV"))
                continue
            named = keep
        for label, tables, where in named:
            tables["player"] = dict(pl)
            ball, aim = tables.setdefault("ball", {}), tables.setdefault("aim", {})
            if "speed" in row:
                ball["speed"] = _number(row["speed"])
            if "target" in row:
                aim.pop("point", None)
                aim["target"] = row["target"]
            if "court" in row:
                aim["court"] = row["court"]
            name = check_name(f"{row['name']}_{label}"[:64], where)
            tables["label"]["name"] = name
            jobs.append(Job(name=name, player=row["name"], serve=label, tables=tables,
                            where=f"player {row['name']}, {where}"))
    names = [j.name for j in jobs]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise InputError(f"two designs of the squad are named {dup!r}: give the request files distinct label.name")
    return jobs


# --------------------------------------------------------------------------------------------------
# One design (in a worker)
# --------------------------------------------------------------------------------------------------
def _one_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


def squad_row(d: serve.Design) -> dict:
    """The row of a design in ``squad.csv``: the request, speeds, bounce (fixed court frame), T, the
    literature ratios of the player's sex (``ratios``: ``{quantity: model / measured mean}`` for
    the rows the chain shows, with ``group``) and the verdict with its reasons."""
    r, req = d.result, d.request
    b = serve.to_paper_frame(r.launch.flight.bounce_point[:2], req.player)
    pl = serve.plausibility(d)
    lit = serve.literature_comparison(d)
    return {"sex": req.player.sex, "hand": req.player.hand, "height_m": req.player.height, "mass_kg": req.player.mass,
            "court": req.court, "target": req.target, "law": req.law, "kind": req.kind,
            "speed_m_s": float(req.speed), "speed_requested": req.speed_text(),
            "racket_head_speed_m_s": float(np.linalg.norm(r.posture.racket.v_racket_W)),
            "bounce_x_m": float(b[0]), "bounce_y_m": float(b[1]), "T_s": float(r.t[-1]),
            "status": "designed", "plausible": bool(pl["plausible"]), "reasons": list(pl["reasons"]),
            "ratios": {row["quantity"]: row["ratio"] for row in lit if row["ratio"] is not None},
            "groups": {row["quantity"]: row["group"] for row in lit if row["ratio"] is not None},
            "warnings": list(d.warnings), "summary": serve.summary_line(d)}


def design_job(job: Job, out, *, figures: bool, recording: bool, pdf: bool, provenance: dict,
               cross_check: bool = False) -> dict:
    """Solve ``job`` and write its design into ``out/<job.name>/`` (:func:`servelib.serve.write_design`);
    the design's :func:`squad_row`, or for a request the designer refuses a row ``status = "refused"``
    with its one-line ``reason`` (nothing left in its folder). Runs in a worker process."""
    from servelib.provenance import fixed as provenance_of_run

    t0 = time.perf_counter()
    row = {"design": job.name, "player": job.player, "serve": job.serve}
    folder = Path(out) / job.name
    try:
        if "refused" in job.tables:
            raise InputError(job.tables["refused"])
        req = serve.ServeRequest.from_dict(copy.deepcopy(job.tables), where=job.where)
        d = serve.solve(req, cross_check=cross_check)
        with provenance_of_run(provenance):
            serve.write_design(d, folder, figures=figures, recording=recording, provenance=provenance,
                               formats=("pdf", "png") if pdf else ("png",))
    except ServelibError as exc:
        shutil.rmtree(folder, ignore_errors=True)
        row.update(status="refused", reason=f"{job.where}: {_one_line(exc)}", plausible=None, reasons=[],
                   ratios={}, groups={}, warnings=[], seconds=time.perf_counter() - t0)
        return row
    row.update(squad_row(d), reason="", seconds=time.perf_counter() - t0)
    return row


# --------------------------------------------------------------------------------------------------
# The squad's tables and figure
# --------------------------------------------------------------------------------------------------
def ratio_columns(rows: list) -> list:
    """The literature quantities of the rows, in their first order of appearance."""
    return list(dict.fromkeys(q for r in rows for q in r.get("ratios", {})))


def squad_csv(rows: list) -> str:
    """``squad.csv``: one line per design (:data:`CSV_FIELDS`, then ``ratio: <quantity>`` per
    literature quantity, the model over the measured mean of the player's sex, empty where the chain
    does not show it or the design was refused); ``reasons``: the verdict's reasons, or the refusal."""
    qs = ratio_columns(rows)
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(list(CSV_FIELDS) + [f"ratio: {q}" for q in qs])
    for r in rows:
        cells = []
        for f in CSV_FIELDS:
            v = r.get(f, "")
            if f == "reasons":
                v = r["reason"] if r["status"] == "refused" else "; ".join(r["reasons"])
            elif f == "plausible":
                v = "" if v is None else ("yes" if v else "no")
            elif isinstance(v, float):
                v = f"{v:.6g}"
            cells.append(v)
        cells += [f"{r['ratios'][q]:.4g}" if q in r.get("ratios", {}) else "" for q in qs]
        w.writerow(cells)
    return buf.getvalue()


def _md(v) -> str:
    return str(v).replace("|", "/")


def squad_markdown(rows: list, title: str = "Squad") -> str:
    """``squad.md``: per player and serve the speed (as requested), the racket-head speed, the
    bounce, the literature ratios of the player's sex and the verdict with its reasons."""
    n_ok = sum(r["status"] == "designed" for r in rows)
    n_pl = sum(bool(r.get("plausible")) for r in rows)
    out = [f"# {title}", "", f"{len(rows)} requests: {n_ok} designed ({n_pl} plausible), {len(rows) - n_ok} refused.",
           "Ratios: the design's value over the measured mean of the player's sex (or pooled), "
           "`literature_comparison` of each design's results.json.", "",
           "| design | player | serve | speed | racket head (m/s) | bounce (x, y) m | T (s) | ratios to the literature | verdict |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["status"] == "refused":
            out.append(f"| {r['design']} | {r['player']} | {r['serve']} | - | - | - | - | - | "
                       f"refused: {_md(r['reason'])} |")
            continue
        ratios = ", ".join(f"{q} {v:.2f}" + (" (pooled)" if r["groups"].get(q) == "pooled" else "")
                           for q, v in r["ratios"].items())
        verdict = "plausible" if r["plausible"] else "NOT PLAUSIBLE: " + "; ".join(r["reasons"])
        out.append(f"| {r['design']} | {r['player']} ({r['sex']}, {r['hand']}, {r['height_m']:.2f} m, "
                   f"{r['mass_kg']:.0f} kg) | {r['kind']} to {r['target']}, {r['court']} | {_md(r['speed_requested'])} | "
                   f"{r['racket_head_speed_m_s']:.1f} | ({r['bounce_x_m']:.2f}, {r['bounce_y_m']:.2f}) | {r['T_s']:.3f} | "
                   f"{_md(ratios)} | {_md(verdict)} |")
    return "\n".join(out) + "\n"


#: Marker per literature quantity in ``squad.png`` (cycled).
MARKERS = ("o", "s", "^", "v", "D", "P", "p", "<", ">", "*", "h")
PLAUSIBLE_COLOR, IMPLAUSIBLE_COLOR, REFUSED_COLOR = "tab:green", "tab:red", "0.55"
#: The colour of a ratio below zero (the design's value of the other sign), drawn at its magnitude.
OPPOSITE_SIGN_COLOR = "0.35"


def squad_figure(rows: list):
    """The squad at a glance: per design (x, players and serves) its literature ratios (y, log
    scale, one marker per quantity; 1 = the measured mean of the player's sex, or the pooled one),
    green for a plausible design, red for one that is not, grey at its magnitude for a value of the
    opposite sign to the measured one (a moment at MER turning the other way); a refused request marked and labelled at the axis's
    foot. The plausibility band of the internal-rotation moment shaded (``data/laws.toml``)."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch
    from matplotlib.ticker import FormatStrFormatter

    from servelib.figures.style import figure

    qs = ratio_columns(rows)
    n = len(rows)
    fig, ax = figure(width="double", aspect=0.5)
    lim = serve.PlausibilityLimits.from_data()
    ax.axhline(1.0, color="0.3", lw=0.8)
    ax.axhspan(*lim.ir_band, color="0.92", zorder=0)
    vals = [abs(v) for r in rows for v in r.get("ratios", {}).values() if v]
    lo = min(vals + [lim.ir_band[0]]) / 1.5
    for i, r in enumerate(rows):
        if r["status"] == "refused":
            ax.plot([i], [lo * 1.2], marker="x", color=REFUSED_COLOR, ms=6, mew=1.5, ls="none")
            ax.text(i, lo * 1.45, "refused", rotation=90, ha="center", va="bottom", fontsize=5.5, color=REFUSED_COLOR)
            continue
        col = PLAUSIBLE_COLOR if r["plausible"] else IMPLAUSIBLE_COLOR
        for k, q in enumerate(qs):
            v = r["ratios"].get(q)
            if v:   # a value of the opposite sign to the measured one at its magnitude, grey
                c = col if v > 0 else OPPOSITE_SIGN_COLOR
                ax.plot([i], [abs(v)], marker=MARKERS[k % len(MARKERS)], color=c,
                        mfc=c if r["plausible"] else "none", ms=4, mew=0.9, ls="none", alpha=0.9)
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
    ax.tick_params(axis="y", which="minor", labelsize=5)
    ax.set_ylim(lo, max(vals + [lim.ir_band[1]]) * 1.5)
    ax.set_xlim(-0.6, n - 0.4)
    ax.set_xticks(range(n))
    ax.set_xticklabels([r["design"] for r in rows], rotation=45, ha="right", fontsize=5.5)
    ax.set_ylabel("design / measured mean (player's sex, or pooled)")
    ax.set_title(f"Squad: {n} requests beside the literature "
                 f"({sum(bool(r.get('plausible')) for r in rows)} plausible, "
                 f"{sum(r['status'] == 'refused' for r in rows)} refused)", fontsize=8)
    handles = [Line2D([], [], marker=MARKERS[k % len(MARKERS)], color="0.3", mfc="none", ls="none", ms=4)
               for k in range(len(qs))]
    handles += [Line2D([], [], marker="o", color=PLAUSIBLE_COLOR, ls="none", ms=4),
                Line2D([], [], marker="o", color=IMPLAUSIBLE_COLOR, mfc="none", ls="none", ms=4),
                Line2D([], [], marker="o", color=OPPOSITE_SIGN_COLOR, mfc="none", ls="none", ms=4),
                Line2D([], [], marker="x", color=REFUSED_COLOR, ls="none", ms=5), Patch(color="0.92")]
    labels = list(qs) + ["plausible design", "not plausible", "of the opposite sign (at |ratio|)", "refused",
                         f"{lim.ir_band[0]:g}-{lim.ir_band[1]:g} x the mean (the moments' band)"]
    ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=5.5, frameon=False)
    return fig


# --------------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SquadResult:
    """The rows of a squad (one per :class:`Job`, in order; :func:`design_job`), the files written
    and the wall time, s."""

    rows: list
    out: Path
    seconds: float

    @property
    def refused(self) -> int:
        return sum(r["status"] == "refused" for r in self.rows)


def design_squad(jobs: list, out, *, workers: int | None = None, figures: bool = True, recording: bool = True,
                 pdf: bool = False, cross_check: bool = False, command: str | None = None,
                 progress=None) -> SquadResult:
    """Design every job on ``workers`` processes (default: the cores) and publish ``out`` as one set:
    ``out/<name>/`` per design, ``squad.csv``, ``squad.md``, ``squad.png`` (module docstring)."""
    from servelib import io
    from servelib.figures.style import save_figure
    from servelib.io import atomic_write_text
    from servelib.provenance import fixed as provenance_of_run
    from servelib.provenance import provenance as make_provenance

    if out is None or not str(out).strip():
        raise InputError("--out must be a folder name")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out} is not a folder")
    if not jobs:
        raise InputError("a squad needs at least one request")
    t0 = time.perf_counter()
    prov = make_provenance(command)
    pub = io.Publisher(out, "--out").open(progress)
    try:
        kw = dict(figures=figures, recording=recording, pdf=pdf, provenance=prov, cross_check=cross_check)
        with parallel.pool(min(workers or parallel.cores(), len(jobs)), preload=("servelib.serve",)) as pool:
            futures = [pool.submit(design_job, j, pub.new, **kw) for j in jobs]
            rows = []
            for i, f in enumerate(futures, 1):
                rows.append(f.result())
                if progress:
                    r = rows[-1]
                    progress(f"[servelib] {i}/{len(jobs)} {r['design']}: "
                             f"{'refused' if r['status'] == 'refused' else 'designed'} ({r['seconds']:.1f} s)")
        with provenance_of_run(prov):
            atomic_write_text(pub.new / "squad.csv", squad_csv(rows))
            atomic_write_text(pub.new / "squad.md", squad_markdown(rows))
            fig = squad_figure(rows)
            save_figure(fig, pub.new, "squad", mode="physics", provenance=prov,
                        formats=("pdf", "png") if pdf else ("png",))
        pub.commit({"made_by": command or "servelib serve (squad)", "mode": "design", "kind": "squad",
                    "inputs_sha256": prov["inputs_sha256"]})
    finally:
        pub.close()
    return SquadResult(rows=rows, out=out, seconds=time.perf_counter() - t0)


def squad_jobs(files: list, squad_csv_path=None, args=None) -> list:
    """The jobs of ``servelib serve``: ``files`` the request files (each read with the command's flags
    overriding its keys, :func:`servelib.serve.request_tables`) and ``squad_csv_path`` the players."""
    import argparse

    tables = []
    for f in files:
        ns = argparse.Namespace(**{**(vars(args) if args is not None else {}), "request": f})
        tables.append((serve.request_tables(ns), Path(f).name))
    if squad_csv_path is None:
        return file_jobs(tables)
    if not files and args is not None:   # flags without files: they override the default serves
        flags = serve.request_tables(argparse.Namespace(**{**vars(args), "request": None}))
        if flags:
            raise InputError("--squad without request files designs the default serves; give the flags in a "
                             f"request file instead (got [{', '.join(flags)}])")
    return player_jobs(read_players(squad_csv_path), tables or None)


def main_progress(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
