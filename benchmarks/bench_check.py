"""What `servelib check`'s tolerances cover, and what the check costs.

1. Spread between machines: the pipeline of one mode (every law compared, as `servelib reproduce`
   runs it) under each OpenBLAS kernel this CPU can run (``OPENBLAS_CORETYPE``) and with 2 BLAS
   threads, each in its own process, at full float64 precision (before any rounding to written
   digits). For every family of ``data/replication.toml`` it prints, against the default kernel,
   the largest absolute and relative difference and the largest difference over the family's
   tolerance (a ratio above 1 would mean the tolerance does not cover that machine).
2. Cost: wall time of ``servelib check --mode M`` against ``servelib reproduce --mode M`` (into a
   temporary folder), interleaved in one run, median of ``--repeat`` rounds, and their ratio.

Information only: nothing is asserted. Run: ``python benchmarks/bench_check.py [--mode paper]
[--repeat 1] [--no-timing]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from timing import median_times

def dump(mode: str, out: str) -> None:
    """Child process: the results object of ``mode`` at full precision, as JSON."""
    from threadpoolctl import threadpool_limits

    from servelib import pipeline
    from servelib.laws import LAWS

    limits = int(os.environ.get("BENCH_THREADS", "1"))
    with threadpool_limits(limits=limits, user_api="blas"):
        res = pipeline.results_dict(pipeline.run(mode, compare=tuple(LAWS), replay=False))
    Path(out).write_text(json.dumps(res))


def _flat(obj, path=""):
    """``(path, value)`` of every number; a list of numbers comes as one array."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flat(v, f"{path}.{k}" if path else k)
    elif isinstance(obj, list):
        try:
            arr = np.asarray(obj, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is not None and arr.dtype == float:
            yield path, arr
        else:
            for v in obj:
                yield from _flat(v, path)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield path, np.asarray(float(obj))


def _series_path(path: str) -> str | None:
    """``series.<serve>.<key>`` when ``path`` is a per-sample series (``servelib.resultset``)."""
    from servelib.resultset import NESTED, SERIES

    parts = path.split(".")
    if len(parts) >= 3 and parts[0] == "serves":
        if parts[-1] in SERIES:
            return f"series.{parts[1]}.{parts[-1]}"
        for i, p in enumerate(parts):
            if p in NESTED:
                return f"series.{parts[1]}." + ".".join(parts[i:])
    return None


def spread(ref: dict, other: dict, prec) -> dict:
    """Per family: the number of values, the largest |difference|, the largest relative one and
    the largest |difference| / tolerance, each measured as ``servelib check`` compares (a series
    relative to its largest magnitude, every other number on its own)."""
    a, b = dict(_flat(ref)), dict(_flat(other))
    out: dict = {}
    for path, x in a.items():
        y = b.get(path)
        if y is None or x.shape != y.shape:
            out.setdefault("(structure)", {"n": 0})["n"] += 1
            continue
        series = _series_path(path)
        fam = prec.family(series or path)
        fin = np.isfinite(x) & np.isfinite(y)
        if not fin.any():
            continue
        x, y = x[fin], y[fin]
        e = out.setdefault(fam.name, {"n": 0, "abs": 0.0, "rel": 0.0, "ratio": 0.0, "at": ""})
        e["n"] += x.size
        d = np.abs(x - y)
        scale = np.full(x.shape, np.abs(x).max()) if series else np.abs(x)
        if d.max() > e["abs"]:
            e["abs"], e["at"] = float(d.max()), path
        big = scale > 1e-9
        if fam.compare == "number":
            if big.any():
                e["rel"] = max(e["rel"], float((d[big] / scale[big]).max()))
            tol = fam.abs + fam.rel * scale
            e["ratio"] = max(e["ratio"], float((d / np.where(tol > 0, tol, np.inf)).max()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", default="paper", choices=("paper", "physics"))
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--no-timing", action="store_true")
    ap.add_argument("--dump", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.dump:
        dump(a.mode, a.dump)
        return
    from servelib.precision import Precision

    from servelib.check import OPENBLAS_KERNELS, runnable_kernels

    prec = Precision.from_data()
    runnable = runnable_kernels()
    machines = [("default", {})] + [(k, {"OPENBLAS_CORETYPE": k}) for k in runnable]
    machines.append(("2 threads", {"OPENBLAS_NUM_THREADS": "2", "BENCH_THREADS": "2"}))
    skipped = [k for k in OPENBLAS_KERNELS if k not in runnable]
    with tempfile.TemporaryDirectory() as tmp:
        res = {}
        for name, extra in machines:
            out = Path(tmp) / f"{name}.json"
            env = {**os.environ, **extra}
            subprocess.run([sys.executable, __file__, "--mode", a.mode, "--dump", str(out)], check=True, env=env)
            res[name] = json.loads(out.read_text())
        print(f"{a.mode} mode: spread against the default kernel (full precision; ratio = largest |difference| / "
              f"tolerance of data/replication.toml){'; not runnable here: ' + ', '.join(skipped) if skipped else ''}")
        print(f"{'machine':12s} {'family':11s} {'n':>7s} {'max |diff|':>11s} {'max rel':>9s} {'ratio':>8s}  at")
        for name, _ in machines[1:]:
            for fam, e in spread(res["default"], res[name], prec).items():
                print(f"{name:12s} {fam:11s} {e['n']:7d} {e.get('abs', 0):11.2e} {e.get('rel', 0):9.1e} "
                      f"{e.get('ratio', 0):8.3f}  {e.get('at', '')}")
        if a.no_timing:
            return
        folder = Path(tmp) / "set"
        cli = [sys.executable, "-m", "servelib.cli"]

        def reproduce():
            subprocess.run([*cli, "reproduce", "--mode", a.mode, "--out", str(folder), "--recordings",
                            str(Path(tmp) / "rec")], check=True, capture_output=True)

        def check():
            subprocess.run([*cli, "check", "--mode", a.mode, "--against", str(folder), "--report",
                            str(Path(tmp) / "report")], check=True, capture_output=True)

        t_rep, t_chk = median_times([reproduce, check], a.repeat)
        print(f"\nwall time, {a.mode} mode, median of {a.repeat} (after one untimed run each):")
        print(f"  servelib reproduce  {t_rep:7.1f} s")
        print(f"  servelib check      {t_chk:7.1f} s")
        print(f"  ratio check/reproduce = {t_chk / t_rep:.2f}")


if __name__ == "__main__":
    main()
