"""Benchmark of a squad (servelib.squad, ``servelib serve --squad players.csv``), all timings
measured in one run.

Squad: 10 players (statures 1.65-2.00 m, men and women, right- and left-handed) x the three default
serves of ``data/serve.toml`` [squad] (flat, slice, kick) = 30 requests, without figures and
recordings. Prints the median wall time of

* one design (``serve.design`` of the first player's flat serve, no figures, in this process): the
  reference of the ratios (1x);
* the whole squad on ``--workers`` processes (default 2; ``servelib.squad.design_squad``: the worker
  processes started and their imports included, the squad's table and figure written, the set
  published);

with the squad's ratio to the reference, to 30 references (the serial bound) and to the goal
(30 s on paper12). Information only: nothing is asserted.
Run: ``python benchmarks/bench_squad.py [--repeat R] [--workers N] [--chain arm14] [--law torque]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from servelib import serve, squad
from servelib.errors import ServelibError
from timing import median_time

GOAL = 30.0  # s for the 30 designs on paper12, 2 cores

PLAYERS = [  # name, height m, mass kg, sex, hand
    ("p01", 1.85, 80, "male", "right"), ("p02", 1.70, 60, "female", "right"), ("p03", 2.00, 95, "male", "left"),
    ("p04", 1.65, 56, "female", "left"), ("p05", 1.91, 86, "male", "right"), ("p06", 1.78, 66, "female", "right"),
    ("p07", 1.80, 75, "male", "left"), ("p08", 1.74, 63, "female", "right"), ("p09", 1.96, 92, "male", "right"),
    ("p10", 1.68, 58, "female", "left"),
]


def jobs(chain: str, law: str) -> list:
    rows = [{"name": n, "height": str(h), "mass": str(m), "sex": s, "hand": hd} for n, h, m, s, hd in PLAYERS]
    out = squad.player_jobs(rows, None)
    for j in out:
        j.tables["model"] = {"chain": chain, "law": law}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of the squad (median taken)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes of the squad")
    ap.add_argument("--chain", default="paper12", help="chain of every request (data/chains/)")
    ap.add_argument("--law", default="paper", help="trajectory law of every request")
    args = ap.parse_args(argv)
    js = jobs(args.chain, args.law)
    first = serve.ServeRequest.from_dict(dict(js[0].tables))
    with tempfile.TemporaryDirectory() as tmp:
        try:
            serve.solve(first)  # warm-up: imports, caches
        except ServelibError as exc:
            print(f"the reference request is refused on {args.chain} with {args.law}: {exc}")
            return
        ref = median_time(lambda: serve.design(first, Path(tmp) / "one", figures=False, recording=False),
                          max(3, args.repeat), warmup=True)
        times, last = [], None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            last = squad.design_squad(js, Path(tmp) / "squad", workers=args.workers, figures=False, recording=False)
            times.append(time.perf_counter() - t0)
    t = float(statistics.median(times))
    n = len(js)
    per = sorted(r["seconds"] for r in last.rows)
    print(f"reference: one design without figures ({js[0].name}, in-process): {ref * 1e3:.0f} ms (1x)")
    print(f"squad: {len(PLAYERS)} players x {len(squad.DEFAULT_SERVES)} serves = {n} requests on {args.workers} "
          f"workers, no figures or recordings: median {t:.1f} s of {args.repeat} "
          f"({', '.join(f'{x:.1f}' for x in times)} s)")
    print(f"  {t / ref:.1f}x the reference; {t / (n * ref):.2f} of {n} serial references; "
          f"{t / GOAL:.2f} of the {GOAL:g} s goal")
    print(f"  designed {n - last.refused}, refused {last.refused}; per design in the workers: median "
          f"{statistics.median(per) * 1e3:.0f} ms, max {per[-1] * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
