"""Cost of a prescribed hip acceleration in servelib.dynamics.inverse_dynamics, measured in one run.

Prints, for 1,500 and 15,000 random states of the chains paper12 and arm14, the median time of
``inverse_dynamics(..., a_root=None)`` (the reference, 1x) and of ``inverse_dynamics(...,
a_root=A)`` with a per-sample root acceleration ``A`` (N, 3), timed in turn within each repeat,
and their ratio (the root term is one more cross product per group of joints: goal <= 1.2x, printed
for comparison, not asserted). Run: ``python benchmarks/bench_root_acceleration.py [--repeat R]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from servelib import dynamics as dy
from servelib import kinematics as kin
from timing import median_times



def main(repeat: int = 15) -> None:
    for chain in ("paper12", "arm14"):
        model = kin.ChainModel.from_data(chain=chain)
        body = dy.BodyParams.from_data(model)
        nj = model.n_joints
        for n in (1500, 15000):
            rng = np.random.default_rng(0)
            q, qd, qdd = rng.uniform(-2, 2, (n, nj)), rng.normal(0, 5, (n, nj)), rng.normal(0, 50, (n, nj))
            a = rng.normal(0, 10, (n, 3))
            t0, t1 = median_times([lambda: dy.inverse_dynamics(model, body, q, qd, qdd),
                                    lambda: dy.inverse_dynamics(model, body, q, qd, qdd, a_root=a)], repeat)
            print(f"{chain:8s} N={n:6d}  a_root=None {1e3 * t0:8.2f} ms (1x)   a_root {1e3 * t1:8.2f} ms "
                  f"({t1 / t0:.2f}x; goal <= 1.2x)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    main(ap.parse_args().repeat)
