"""``results.json`` and ``series.parquet``: the numbers of a set, written and read back.

``results.json`` keeps the scalars a reader looks up (every number at the digits of its family in
``data/replication.toml``, round-off as a bound). The time series (:data:`SERIES`, the head path
and the segments' angular speeds, for the main swing and every compared law) go to one columnar
file, ``series.parquet``: one row per (serve, swing, sample), schema in ``paper/README.md``:

========================  =====================================================================
column                    meaning
========================  =====================================================================
``serve``                 ``flat`` | ``slice`` | ``kick``
``swing``                 ``main`` (the set's main law, ``results["law"]``) or a compared law
``sample``                0 .. N-1
``t``                     s from the start of the swing
``q_<j>``                 joint angle j (1-based, the chain's order), rad
``tau_<j>``, ``tau_in_<j>``, ``tau_g_<j>``  total, inertial, gravity torque of joint j, N m
``head_path.<k>``         racket-head path measures (``main`` rows only), m
``segment_speed.<k>``     segment angular speeds of a compared law, rad/s (null on ``main`` rows)
========================  =====================================================================

A compared law whose series equal the main swing's (the main law itself) is stored once, as
``main``. :func:`load_results` joins the two files into the object ``pipeline.results_dict``
returned (numbers at their written digits).
"""

from __future__ import annotations

import io as _io
import json
from pathlib import Path

import numpy as np

from servelib.errors import DataFileError
from servelib.io import atomic_write_bytes, atomic_write_text
from servelib.precision import BOUND_PREFIX, Precision, snap

RESULTS = "results.json"
SERIES_FILE = "series.parquet"
#: Per-sample arrays of a serve entry and of each law entry, (N,) or (N, n_joints).
SERIES = ("t", "q", "tau", "tau_in", "tau_g")
#: Per-sample dicts of arrays: the serve's head path, a law's segment speeds.
NESTED = ("head_path", "segment_speed")
MAIN = "main"


def _columns(prec: Precision, serve: str, entry: dict) -> dict:
    cols = {}
    for key in SERIES:
        if key not in entry:
            continue
        a = np.asarray(entry[key], dtype=float)
        digits = prec.family(f"series.{serve}.{key}").digits
        # each column on its own grid (relative to its own scale, as servelib check compares it)
        if a.ndim == 1:
            cols[key] = snap(a, digits)
        else:
            for j in range(a.shape[1]):
                cols[f"{key}_{j + 1}"] = snap(a[:, j], digits)
    for key in NESTED:
        for k, v in (entry.get(key) or {}).items():
            cols[f"{key}.{k}"] = snap(np.asarray(v, dtype=float), prec.family(f"series.{serve}.{key}.{k}").digits)
    return cols


def _same_series(a: dict, b: dict) -> bool:
    return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in SERIES if k in a or k in b)


def split(results: dict, prec: Precision | None = None) -> tuple[dict, "object"]:
    """``(scalars, table)``: the results object without its series (numbers written at their
    digits) and the series as a ``pyarrow.Table`` (module docstring)."""
    import pyarrow as pa

    prec = Precision.from_data() if prec is None else prec
    scalars = json.loads(json.dumps(results))  # a deep copy of JSON-ready data
    blocks = []
    main_law = results.get("law")
    for serve, entry in results.get("serves", {}).items():
        main = _columns(prec, serve, entry)
        blocks.append((serve, MAIN, main))
        for law, le in (entry.get("laws") or {}).items():
            if law == main_law and _same_series(le, entry):   # stored once: its extra series join main
                main.update({c: v for c, v in _columns(prec, serve, le).items() if c not in main})
            else:
                blocks.append((serve, law, _columns(prec, serve, le)))
        s = scalars["serves"][serve]
        for key in SERIES + NESTED:
            s.pop(key, None)
        for le in (s.get("laws") or {}).values():
            for key in SERIES + NESTED:
                le.pop(key, None)
    names = sorted({c for _, _, cols in blocks for c in cols}, key=_column_order)
    rows = {"serve": [], "swing": [], "sample": []}
    data = {c: [] for c in names}
    for serve, swing, cols in blocks:
        n = len(next(iter(cols.values()))) if cols else 0
        rows["serve"] += [serve] * n
        rows["swing"] += [swing] * n
        rows["sample"] += list(range(n))
        for c in names:
            data[c].append(cols[c] if c in cols else np.full(n, np.nan))
    arrays = {k: pa.array(v, type=pa.string() if k != "sample" else pa.int32()) for k, v in rows.items()}
    for c in names:
        v = np.concatenate(data[c]) if data[c] else np.zeros(0)
        arrays[c] = pa.array(v, type=pa.float64(), from_pandas=True)  # NaN -> null
    scalars = prec.round_tree(scalars)
    scalars["series"] = {"file": SERIES_FILE, "rows": "one per (serve, swing, sample); schema in README.md",
                         "main_swing": main_law}
    return scalars, pa.table(arrays)


def _split_column(name: str) -> tuple:
    """``(key, joint)`` of a column: ``("tau_in", 3)`` for ``tau_in_3``, ``(name, 0)`` otherwise."""
    base, _, j = name.rpartition("_")
    return (base, int(j)) if j.isdigit() and base in SERIES else (name, 0)


def column_key(name: str) -> str:
    """The results key a column holds (``tau_in`` for ``tau_in_3``, ``head_path.lateral`` as is):
    its family path is ``series.<serve>.<key>`` (data/replication.toml)."""
    return _split_column(name)[0]


def _column_order(name: str):
    key, j = _split_column(name)
    return (SERIES.index(key), j, "") if key in SERIES else (len(SERIES), 0, name)


def write(folder, results: dict, prec: Precision | None = None) -> list[Path]:
    """Write ``results.json`` and ``series.parquet`` into ``folder`` (atomically, each)."""
    import pyarrow.parquet as pq

    folder = Path(folder)
    scalars, table = split(results, prec)
    buf = _io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return [atomic_write_text(folder / RESULTS, json.dumps(scalars, indent=1, allow_nan=False) + "\n"),
            atomic_write_bytes(folder / SERIES_FILE, buf.getvalue())]


def load_series(folder) -> "object":
    """``series.parquet`` of a set as a ``pyarrow.Table`` (:class:`DataFileError` if missing)."""
    import pyarrow.parquet as pq

    path = Path(folder) / SERIES_FILE
    if not path.is_file():
        raise DataFileError(f"{path}: no series file (written by servelib reproduce next to results.json)")
    return pq.read_table(path)


def load_results(folder) -> dict:
    """``results.json`` of a set with its series joined back from ``series.parquet``: the object of
    ``servelib.pipeline.results_dict`` (numbers at their written digits; round-off as bounds)."""
    path = Path(folder) / RESULTS
    try:
        out = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise DataFileError(f"{path}: no results file") from exc
    table = load_series(folder).to_pydict()
    serve_col, swing_col = table["serve"], table["swing"]
    cols = [c for c in table if c not in ("serve", "swing", "sample")]
    groups: dict = {}
    for i, key in enumerate(zip(serve_col, swing_col)):
        groups.setdefault(key, []).append(i)

    def entry_series(idx):
        e: dict = {}
        for c in cols:
            v = [table[c][i] for i in idx]
            if all(x is None for x in v):
                continue
            key, j = _split_column(c)
            if "." in c:
                top, k = c.split(".", 1)
                e.setdefault(top, {})[k] = v
            elif j:
                e.setdefault(key, []).append(v)
            else:
                e[c] = v
        for k in SERIES:
            if k in e and k != "t":
                e[k] = [list(r) for r in zip(*e[k])]
        return e

    main_law = out.get("law")
    for serve, entry in out.get("serves", {}).items():
        main = entry_series(groups.get((serve, MAIN), []))
        seg = main.pop("segment_speed", None)
        entry.update(main)
        for law, le in (entry.get("laws") or {}).items():
            if (serve, law) in groups:
                le.update(entry_series(groups[(serve, law)]))
            elif law == main_law:
                le.update({k: main[k] for k in SERIES if k in main})
                if seg is not None:
                    le["segment_speed"] = seg
    out.pop("series", None)
    env = Path(folder) / "ENVIRONMENT.json"   # the run's package versions and Python, for readers of provenance
    if env.is_file() and isinstance(out.get("provenance"), dict):
        record = json.loads(env.read_text(encoding="utf-8"))
        for key in ("packages", "python"):
            if key in record:
                out["provenance"].setdefault(key, record[key])
    return out


def bounds_as_values(obj):
    """A copy of a results object with every round-off bound (``"< 1e-12"``) read as the number
    it bounds by (``1e-12``): the worst case a reader of the bound may assume."""
    if isinstance(obj, dict):
        return {k: bounds_as_values(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [bounds_as_values(v) for v in obj]
    if isinstance(obj, str) and obj.startswith(BOUND_PREFIX):
        try:
            return float(obj[len(BOUND_PREFIX):])
        except ValueError:
            return obj
    return obj
