"""Benchmark of ``servelib serve`` (servelib.serve), all timings measured in one run.

Requests: the three worked designs of notebooks/06_design_a_serve (a 2.0 m man's 60 m/s flat serve
down the T, a 1.75 m left-hander's kick to the ad court, a 1.70 m woman's 45 m/s slice). Prints the
median time of

* ``pipeline.run("physics", ("flat",))``: the pipeline's own stages for one serve, the reference
  of the ratios (1x);
* ``serve.solve`` per request (ball, impact, IK, trajectory, inverse dynamics; no files);
* ``serve.design`` without figures and recording (``servelib serve --no-figures --no-recording``
  in-process: solve + results.json + manifest, published);
* ``serve.design`` with figures and ``serve.rrd`` (``servelib serve`` in-process);
* the command ``python -m servelib.cli serve ... --no-figures --no-recording`` as a new process
  (interpreter start and imports included);

with their ratios to the reference and to the goals (0.5 s without figures, 3 s with figures and
recording per request). Information only: nothing is asserted.
Run: ``python benchmarks/bench_serve.py [--repeat R] [--chain arm14] [--law torque]`` (a request the
chain cannot serve, e.g. the kick on arm14 under the torque law's speed caps, is reported and
skipped).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path


from servelib import pipeline, serve
from servelib.errors import ServelibError
from timing import median_time

GOAL_NO_FIGURES = 0.5  # s per request
GOAL_WITH_FIGURES = 3.0  # s per request

REQUESTS = {
    "flat 60 m/s, 2.0 m man, T": {"ball": {"speed": 60}, "aim": {"target": "T"},
                                  "player": {"height": 2.0, "mass": 90}},
    "kick 40 m/s, 1.75 m left-hander, ad": {"ball": {"speed": 40, "topspin_rpm": 3500, "sidespin_rpm": 1500},
                                            "aim": {"target": "T", "court": "ad"},
                                            "player": {"height": 1.75, "mass": 70, "hand": "left"}},
    "slice 45 m/s, 1.70 m woman, wide": {"ball": {"speed": 45, "topspin_rpm": 800, "sidespin_rpm": 2500},
                                         "aim": {"target": "wide"},
                                         "player": {"height": 1.70, "mass": 60, "sex": "female"}},
}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="repetitions per timing (median taken)")
    ap.add_argument("--chain", default="paper12", help="chain of every request (data/chains/)")
    ap.add_argument("--law", default="paper", help="trajectory law of every request")
    args = ap.parse_args(argv)
    reqs = {}
    for k, v in REQUESTS.items():
        req = serve.ServeRequest.from_dict({**v, "model": {"chain": args.chain, "law": args.law}})
        try:
            serve.solve(req)  # warm-up: imports, caches, the first OSQP set-up
        except ServelibError as exc:
            print(f"{k}: refused on {args.chain} with {args.law}: {exc}")
            continue
        reqs[k] = req
    ref = median_time(lambda: pipeline.run("physics", ("flat",)), args.repeat)
    print(f"reference pipeline.run('physics', ('flat',)): {ref * 1e3:.0f} ms (1x)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, req in reqs.items():
            t_solve = median_time(lambda: serve.solve(req), args.repeat)
            out = Path(tmp) / "o"
            t_nofig = median_time(lambda: serve.design(req, out, figures=False, recording=False), args.repeat)
            t_fig = median_time(lambda: serve.design(req, out), max(1, args.repeat // 2))
            rows.append((name, t_solve, t_nofig, t_fig))
        cmd = [sys.executable, "-m", "servelib.cli", "serve", "--out", str(Path(tmp) / "cli"), "--speed", "60",
               "--target", "T", "--height", "2.0", "--mass", "90", "--no-figures", "--no-recording",
               "--chain", args.chain, "--law", args.law]
        env = dict(os.environ)
        t_cli = median_time(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env), args.repeat)
    print(f"{'request':38s} {'solve':>9s} {'no figures':>11s} {'figures+rrd':>12s}   ratios to the reference / goal")
    for name, a, b, c in rows:
        print(f"{name:38s} {a * 1e3:7.0f}ms {b * 1e3:9.0f}ms {c * 1e3:10.0f}ms   "
              f"{a / ref:.2f}x, {b / ref:.2f}x, {c / ref:.2f}x / no figures {b / GOAL_NO_FIGURES:.2f} "
              f"of {GOAL_NO_FIGURES:g} s, with figures {c / GOAL_WITH_FIGURES:.2f} of {GOAL_WITH_FIGURES:g} s")
    print(f"command 'servelib serve --no-figures --no-recording' in a new process: {t_cli * 1e3:.0f} ms "
          f"({t_cli / ref:.2f}x the reference, {t_cli / GOAL_NO_FIGURES:.2f} of the {GOAL_NO_FIGURES:g} s goal; "
          "interpreter start and imports included)")


if __name__ == "__main__":
    main()
