"""``servelib check``: regenerate the set and compare it with the committed one, quantity by quantity.

Reproduced means *within a stated tolerance*, not byte for byte: another BLAS kernel, another CPU
or a newer dependency moves an optimum by 1e-8 and a torque by 1e-4 N m. Every number of the set
is compared with its family's tolerance (``data/replication.toml``, each with its reason):

* ``results.json`` - every number, text and flag (the series of ``series.parquet`` per column,
  relative to the column's scale);
* ``tables/table1.csv`` and ``tables/laws.csv`` - every cell;
* ``claims.md`` - every claim's status and law columns (a status that flips always fails);
* ``figures/plotted.json`` - each figure's plotted data (point count exactly; points, extremes
  and axis limits relative to the axis span), not the bytes of the PDF or PNG.

The regenerated set is written (without drawing figures or recordings) into a temporary folder.
:func:`check` returns a :class:`Report`; :func:`write_report` writes it as Markdown and JSON. Exit
status of the command: 0 all agree, 1 some disagree (named), 2 bad input.
"""

from __future__ import annotations

import csv
import json
import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from servelib.errors import InputError
from servelib.precision import Family, Precision

MODES = ("paper", "physics")
#: OpenBLAS kernels (``OPENBLAS_CORETYPE``) that emulate another CPU, with the instruction-set flag
#: each needs (a kernel the CPU lacks stops OpenBLAS on an illegal instruction).
OPENBLAS_KERNELS = {"Prescott": None, "Nehalem": "ssse3", "SandyBridge": "avx", "Haswell": "avx2", "Zen": "avx2",
                    "SkylakeX": "avx512f"}


def runnable_kernels(names=tuple(OPENBLAS_KERNELS)) -> list:
    """The kernels of ``names`` this CPU can run (:func:`servelib.provenance.cpu_info`)."""
    from servelib.provenance import cpu_info

    flags = cpu_info()[1]
    return [k for k in names if OPENBLAS_KERNELS[k] is None or OPENBLAS_KERNELS[k] in flags]
#: The files of a set that ``servelib check`` reads.
COMPARED = ("results.json", "series.parquet", "tables/table1.csv", "tables/laws.csv", "claims.md",
            "figures/plotted.json")


@dataclass(frozen=True)
class Row:
    """One compared quantity."""

    mode: str
    source: str          # results.json, series.parquet, table1.csv, laws.csv, claims.md, plotted.json
    quantity: str        # its path (data/replication.toml's convention)
    family: str
    committed: object
    regenerated: object
    difference: float | None
    tolerance: float | None
    verdict: str         # "agrees" | "differs" | "missing" | "reported"

    def as_dict(self) -> dict:
        return {k: _jsonable(getattr(self, k)) for k in self.__dataclass_fields__}


@dataclass
class Report:
    rows: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    families: dict = field(default_factory=dict)
    #: Per mode: how this run's environment differs from the committed set's ENVIRONMENT.json
    #: (package versions, Python, BLAS kernels), and whether its inputs digest is this checkout's.
    environment: dict = field(default_factory=dict)

    @property
    def failures(self) -> list:
        return [r for r in self.rows if r.verdict in ("differs", "missing")]

    @property
    def ok(self) -> bool:
        return not self.failures

    def summary(self) -> str:
        n, bad = len(self.rows), self.failures
        modes = ", ".join(sorted({r.mode for r in self.rows}))
        if not bad:
            moved = sum(1 for r in self.rows if r.difference not in (None, 0.0) and r.verdict == "agrees")
            return (f"servelib check ({modes}): all {n} quantities agree within their tolerances "
                    f"({moved} moved within tolerance)")
        names = ", ".join(f"{r.mode}:{r.quantity}" for r in bad[:8]) + (" ..." if len(bad) > 8 else "")
        return f"servelib check ({modes}): {len(bad)} of {n} quantities disagree: {names}"


def _jsonable(v):
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


# --------------------------------------------------------------------------------------------------
# Flattening and pairing
# --------------------------------------------------------------------------------------------------
def flatten(obj, path: str = "") -> dict:
    """``{path: value}`` of a JSON object; lists of scalars are indexed ``path[i]`` (the family is
    the one of ``path``)."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{path}.{k}" if path else str(k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            sub = flatten(v, f"{path}[{i}]")
            out.update(sub)
        if not obj:
            out[path] = []
    else:
        out[path] = obj
    return out


def _family_path(path: str) -> str:
    import re

    return re.sub(r"\[\d+\]", "", path)


def _pair(rows: list, prec: Precision, mode: str, source: str, committed: dict, regenerated: dict,
          prefix: str = "") -> None:
    for key in list(committed) + [k for k in regenerated if k not in committed]:
        fam = prec.family(prefix + _family_path(key))
        name = prefix + key
        if key not in regenerated or key not in committed:
            rows.append(Row(mode, source, name, fam.name, committed.get(key, "(absent)"),
                            regenerated.get(key, "(absent)"), None, None, "missing"))
            continue
        c, r = committed[key], regenerated[key]
        ok, d, tol = fam.agree(c, r)
        verdict = "reported" if fam.compare == "report" else ("agrees" if ok else "differs")
        rows.append(Row(mode, source, name, fam.name, c, r, d, tol, verdict))


# --------------------------------------------------------------------------------------------------
# Readers of the compared files
# --------------------------------------------------------------------------------------------------
def _csv_cells(path: Path, key_cols: int) -> dict:
    rows = list(csv.reader(ln for ln in path.read_text(encoding="utf-8").splitlines() if not ln.startswith("#")))
    head, body = rows[0], rows[1:]
    out = {}
    for r in body:
        key = ".".join(r[:key_cols])
        for h, v in zip(head[key_cols:], r[key_cols:]):
            out[f"{key}|{h}"] = _cell_value(v)
    return out


def _cell_value(v: str):
    try:
        return float(v)
    except ValueError:
        return v


def _claims(path: Path) -> dict:
    """``{claim id|column: status}`` of claims.md's table (status and law columns)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    head = None
    out = {}
    for ln in lines:
        cells = [c.strip() for c in ln.strip().strip("|").split("|")]
        if cells and cells[0] == "id":
            head = cells
            continue
        if head and cells and cells[0].startswith("`") and len(cells) == len(head):
            for h, v in zip(head, cells):
                if h == "status" or h.startswith("under "):
                    out[f"{cells[0].strip('`')}|{h}"] = v.split(" (")[0]
    return out


def _series_rows(rows, prec: Precision, mode: str, committed: Path, regenerated: Path) -> None:
    from servelib.resultset import column_key, load_series

    a, b = load_series(committed).to_pydict(), load_series(regenerated).to_pydict()

    def groups(t):
        g = {}
        for i, key in enumerate(zip(t["serve"], t["swing"])):
            g.setdefault(key, []).append(i)
        return g

    ga, gb = groups(a), groups(b)
    cols = [c for c in a if c not in ("serve", "swing", "sample")]
    for key in list(ga) + [k for k in gb if k not in ga]:
        serve, swing = key
        for c in cols + [c for c in b if c not in a and c not in ("serve", "swing", "sample")]:
            fam = prec.family(f"series.{serve}.{column_key(c)}")
            name = f"series.{serve}.{swing}.{c}"
            if key not in gb or key not in ga or c not in a or c not in b or len(ga[key]) != len(gb[key]):
                rows.append(Row(mode, "series.parquet", name, fam.name, "present" if key in ga else "(absent)",
                                "present" if key in gb else "(absent)", None, None, "missing"))
                continue
            x = np.array([a[c][i] for i in ga[key]], dtype=float)
            y = np.array([b[c][i] for i in gb[key]], dtype=float)
            if np.all(np.isnan(x)) and np.all(np.isnan(y)):
                continue
            same_nan = np.array_equal(np.isnan(x), np.isnan(y))
            scale = float(np.nanmax(np.abs(x))) if np.any(np.isfinite(x)) else 0.0
            d = float(np.nanmax(np.abs(x - y))) if same_nan else math.inf
            tol = fam.abs + fam.rel * scale
            ok = same_nan and d <= tol * (1 + 1e-9)
            rows.append(Row(mode, "series.parquet", name, fam.name, f"max |x| {scale:.6g}", f"{len(y)} samples",
                            d, tol, "agrees" if ok else "differs"))


def _figure_rows(rows, prec: Precision, mode: str, committed: Path, regenerated: Path) -> None:
    a = json.loads(committed.read_text(encoding="utf-8"))["figures"]
    b = json.loads(regenerated.read_text(encoding="utf-8"))["figures"]
    for label in list(a) + [k for k in b if k not in a]:
        fam = prec.family(f"figure.{label}")
        if label not in a or label not in b:
            rows.append(Row(mode, "plotted.json", f"figure.{label}", fam.name, label in a, label in b, None, None,
                            "missing"))
            continue
        fa, fb = a[label], b[label]
        spans = [[abs(hi - lo) for lo, hi in lims] for lims in fa["limits"]]
        if len(fa["limits"]) != len(fb["limits"]):
            rows.append(Row(mode, "plotted.json", f"figure.{label}.axes", fam.name, len(fa["limits"]),
                            len(fb["limits"]), None, None, "differs"))
            continue
        worst, tol_w, where, problems = 0.0, 0.0, "", []
        for ax, (la, lb) in enumerate(zip(fa["limits"], fb["limits"])):
            for c, (pa, pb) in enumerate(zip(la, lb)):
                for va, vb in zip(pa, pb):
                    d, tol = abs(va - vb), fam.rel * spans[ax][c] + fam.abs
                    if d / max(tol, 1e-300) > worst / max(tol_w, 1e-300):
                        worst, tol_w, where = d, tol, f"axes {ax} limits"
        names = list(fa["artists"]) + [n for n in fb["artists"] if n not in fa["artists"]]
        for n in names:
            if n not in fa["artists"] or n not in fb["artists"]:
                problems.append(f"artist {n} {'absent' if n not in fb['artists'] else 'new'}")
                continue
            x, y = fa["artists"][n], fb["artists"][n]
            if x["n"] != y["n"]:
                problems.append(f"artist {n}: {x['n']} points, regenerated {y['n']}")
                continue
            ax = int(n.split(":", 1)[0])
            pairs = list(zip(x["min"], y["min"])) + list(zip(x["max"], y["max"]))
            pairs_c = [(c, pa, pb) for c, (pa, pb) in enumerate(pairs)]
            pts = [(c, p, q) for P, Q in zip(x["points"], y["points"]) for c, (p, q) in enumerate(zip(P, Q))]
            for c, p, q in [(c % len(x["min"]), p, q) for c, p, q in pairs_c] + pts:
                if p is None or q is None:
                    if p is not q:
                        problems.append(f"artist {n}: a missing value")
                    continue
                span = spans[ax][c] if c < len(spans[ax]) else abs(p)
                d, tol = abs(p - q), fam.rel * span + fam.abs
                if d / max(tol, 1e-300) > worst / max(tol_w, 1e-300):
                    worst, tol_w, where = d, tol, f"artist {n}"
        ok = not problems and worst <= tol_w * (1 + 1e-9)
        rows.append(Row(mode, "plotted.json", f"figure.{label}", fam.name,
                        f"{len(fa['artists'])} artists", "; ".join(problems[:3]) or f"largest at {where or '-'}",
                        worst, tol_w, "agrees" if ok else "differs"))


def compare_sets(committed: Path, regenerated: Path, mode: str, prec: Precision | None = None) -> list:
    """The rows comparing two sets of one mode (folders holding the :data:`COMPARED` files)."""
    prec = Precision.from_data() if prec is None else prec
    rows: list = []
    missing = [f for f in COMPARED if not (Path(committed) / f).is_file()]
    if missing:
        raise InputError(f"--against {committed}: not a complete {mode}-mode set of servelib reproduce "
                         f"(missing {', '.join(missing)}); regenerate it with servelib reproduce")
    ra = json.loads((committed / "results.json").read_text(encoding="utf-8"))
    rb = json.loads((regenerated / "results.json").read_text(encoding="utf-8"))
    for r in (ra, rb):
        r.pop("provenance", None)
        r.pop("series", None)
    _pair(rows, prec, mode, "results.json", flatten(ra), flatten(rb))
    _series_rows(rows, prec, mode, committed, regenerated)
    for name, keys, prefix in (("table1.csv", 1, "table1."), ("laws.csv", 2, "laws.")):
        a = _csv_cells(committed / "tables" / name, keys)
        b = _csv_cells(regenerated / "tables" / name, keys)
        if prefix == "table1.":   # family by quantity: table1.<quantity>
            a = {f"{k.split('|')[0]}|{k.split('|')[1]}": v for k, v in a.items()}
        _pair_csv(rows, prec, mode, name, a, b, prefix)
    ca, cb = _claims(committed / "claims.md"), _claims(regenerated / "claims.md")
    for key in list(ca) + [k for k in cb if k not in ca]:
        c, r = ca.get(key, "(absent)"), cb.get(key, "(absent)")
        rows.append(Row(mode, "claims.md", key, "status", c, r, None, None,
                        "agrees" if c == r else ("missing" if "(absent)" in (c, r) else "differs")))
    _figure_rows(rows, prec, mode, committed / "figures" / "plotted.json", regenerated / "figures" / "plotted.json")
    return rows


def _pair_csv(rows, prec, mode, source, a: dict, b: dict, prefix: str) -> None:
    for key in list(a) + [k for k in b if k not in a]:
        row_key, col = key.split("|", 1)
        fam_path = f"table1.{row_key}" if prefix == "table1." else f"laws.{col}"
        fam = prec.family(fam_path)
        name = f"{prefix}{row_key}.{col}"
        if key not in a or key not in b:
            rows.append(Row(mode, source, name, fam.name, a.get(key, "(absent)"), b.get(key, "(absent)"), None, None,
                            "missing"))
            continue
        if a[key] == "" and b[key] == "":
            continue
        ok, d, tol = fam.agree(a[key], b[key])
        verdict = "reported" if fam.compare == "report" else ("agrees" if ok else "differs")
        rows.append(Row(mode, source, name, fam.name, a[key], b[key], d, tol, verdict))


# --------------------------------------------------------------------------------------------------
# The check
# --------------------------------------------------------------------------------------------------
def committed_folder(mode: str, against=None) -> Path:
    """The committed set of ``mode``: ``against`` (for one mode; with ``paper`` and ``physics``
    sets beside each other, ``against/physics`` for the physics mode, as in ``paper/``), else the
    checkout's ``paper/`` / ``paper/physics/``."""
    from servelib.artifacts import default_folders

    if against is None:
        return default_folders(mode)[0]
    base = Path(against)
    if not base.is_dir():
        raise InputError(f"--against {against}: not a folder")
    if mode == "physics" and (base / "physics" / "results.json").is_file():
        return base / "physics"
    return base


def regenerate(mode: str, folder: Path, progress=None) -> dict:
    """Run the pipeline of ``mode`` as ``servelib reproduce`` does (one BLAS thread, every law
    compared) and write its content files into ``folder`` without drawing or recording. Returns
    the stage timings (s)."""
    from threadpoolctl import threadpool_limits

    from servelib import artifacts, pipeline
    from servelib.laws import LAWS
    from servelib.provenance import provenance

    with threadpool_limits(limits=1, user_api="blas"):
        res = pipeline.run(mode, progress=progress, compare=tuple(LAWS), replay=False)
        t0 = time.perf_counter()
        artifacts.write_artifacts(res, folder, folder / "recordings", provenance=provenance(
            artifacts.command_line(mode, pipeline.SERVES)), render=False, with_recordings=False)
    timings = dict(res.timings)
    timings["content files"] = time.perf_counter() - t0
    return timings


def check(modes=MODES, against=None, progress=None) -> Report:
    """Regenerate each mode of ``modes`` and compare it with its committed set (module docstring)."""
    modes = tuple(modes)
    if not modes or any(m not in MODES for m in modes):
        raise InputError(f"--mode must be one of {MODES + ('all',)}, got {modes!r}")
    if against is not None and len(modes) > 1 and not (Path(against) / "physics" / "results.json").is_file():
        raise InputError(f"--against {against}: holds no physics/ set; give --mode paper or --mode physics")
    prec = Precision.from_data()
    report = Report(families={f.name: {"reason": f.reason, "abs": f.abs, "rel": f.rel, "compare": f.compare,
                                       "digits": f.digits, "unit": f.unit} for f in prec.families})
    folders = {m: committed_folder(m, against) for m in modes}
    for m, f in folders.items():
        missing = [x for x in COMPARED if not (f / x).is_file()]
        if missing:
            raise InputError(f"{f}: not a complete {m}-mode set (missing {', '.join(missing)}); "
                             f"regenerate it with servelib reproduce{'' if m == 'paper' else ' --mode physics'}")
    with tempfile.TemporaryDirectory(prefix="servelib-check-") as tmp:
        for m in modes:
            t0 = time.perf_counter()
            new = Path(tmp) / m
            regenerate(m, new, progress)
            report.rows += compare_sets(folders[m], new, m, prec)
            report.environment[m] = environment_differences(folders[m], new)
            report.seconds[m] = time.perf_counter() - t0
    return report


def environment_differences(committed: Path, regenerated: Path) -> dict:
    """What differs between the environment records (``ENVIRONMENT.json``) of two sets: package
    versions (``{name: [committed, this run]}``), Python, the BLAS kernels, and whether the two
    sets were made from the same inputs (code and data digest). Information, never a verdict."""
    from servelib.provenance import ENVIRONMENT

    def read(folder):
        try:
            return json.loads((Path(folder) / ENVIRONMENT).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return {}

    a, b = read(committed), read(regenerated)
    pa_, pb = a.get("packages", {}), b.get("packages", {})
    return {"recorded": bool(a),
            "same_inputs": a.get("inputs_sha256") == b.get("inputs_sha256"),
            "packages": {k: [pa_.get(k), pb.get(k)] for k in sorted(set(pa_) | set(pb)) if pa_.get(k) != pb.get(k)},
            "python": [a.get("python"), b.get("python")] if a.get("python") != b.get("python") else None,
            "blas": [sorted({x.get("kernel") or "" for x in a.get("blas", [])}),
                     sorted({x.get("kernel") or "" for x in b.get("blas", [])})]}


def environment_lines(report: Report) -> list:
    """One line per mode: the environment this run differs in from the committed set's."""
    out = []
    for m, e in report.environment.items():
        if not e.get("recorded"):
            out.append(f"{m}: the committed set records no environment")
            continue
        parts = [] if e["same_inputs"] else ["made from other inputs (code or data) than this checkout's"]
        if e["packages"]:
            parts.append("packages " + ", ".join(f"{k} {a} -> {b}" for k, (a, b) in e["packages"].items()))
        if e["python"]:
            parts.append(f"Python {e['python'][0]} -> {e['python'][1]}")
        if e["blas"][0] != e["blas"][1]:
            parts.append(f"BLAS kernels {'/'.join(e['blas'][0])} -> {'/'.join(e['blas'][1])}")
        out.append(f"{m}: environment of the committed set and of this run: "
                   + ("; ".join(parts) if parts else "the same packages, Python, BLAS kernels and inputs"))
    return out


# --------------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    s = str(v)
    return s if len(s) <= 60 else s[:57] + "..."


def table_lines(report: Report, every: bool = False) -> list:
    """The replication table: every disagreement, and per (mode, source, family) the largest
    difference relative to its tolerance (``every``: every quantity)."""
    head = ["| mode | quantity | family | committed | regenerated | difference | tolerance | verdict |",
            "|---|---|---|---|---|---|---|---|"]

    def line(r):
        return (f"| {r.mode} | `{r.quantity}` | {r.family} | {_fmt(r.committed)} | {_fmt(r.regenerated)} | "
                f"{'' if r.difference is None else f'{r.difference:.3g}'} | "
                f"{'' if r.tolerance is None else f'{r.tolerance:.3g}'} | {r.verdict} |")

    if every:
        return head + [line(r) for r in report.rows]
    worst: dict = {}
    for r in report.rows:
        k = (r.mode, r.source, r.family)
        score = (r.difference or 0.0) / r.tolerance if r.tolerance else 0.0
        n, best, sc = worst.get(k, (0, r, -1.0))
        worst[k] = (n + 1, r if score > sc else best, max(sc, score))
    out = ["| mode | file | family | quantities | largest difference / tolerance | at |", "|---|---|---|---|---|---|"]
    for (m, src, fam), (n, r, sc) in worst.items():
        out.append(f"| {m} | {src} | {fam} | {n} | {max(sc, 0.0):.3g} | `{r.quantity}` |")
    bad = report.failures
    if bad:
        out += ["", "Disagreements:", ""] + head + [line(r) for r in bad]
    return out


def write_report(report: Report, folder) -> tuple[Path, Path]:
    """``check.md`` (summary, per-family table, every quantity) and ``check.json`` into ``folder``."""
    from servelib.io import atomic_write_text

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    md = ["# servelib check", "", report.summary(), "",
          "Each number of the regenerated set against the committed one, with the tolerance of its family "
          "(`data/replication.toml`):", ""]
    md += [f"- **{n}** ({f['compare']}; rel {f['rel']:g}, abs {f['abs']:g} {f['unit']}): {f['reason']}"
           for n, f in report.families.items()]
    md += ["", "## Environment", ""] + [f"- {ln}" for ln in environment_lines(report)]
    md += ["", "## Largest difference per family", ""] + table_lines(report)
    md += ["", "## Every quantity", ""] + table_lines(report, every=True)
    p_md = atomic_write_text(folder / "check.md", "\n".join(md) + "\n")
    p_js = atomic_write_text(folder / "check.json", json.dumps(
        {"summary": report.summary(), "ok": report.ok, "seconds": report.seconds, "families": report.families,
         "environment": report.environment,
         "rows": [r.as_dict() for r in report.rows]}, indent=1, allow_nan=False) + "\n")
    return p_md, p_js
