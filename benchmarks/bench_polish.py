"""Cost of the Newton-KKT polish of the impact-posture IK (:func:`servelib.ik.polish_kkt`).

Times the pipeline's paper-mode IK stage, :func:`servelib.ik.solve_serves` on the three paper-mode
launches (multistart SLSQP + polish of the kept start), with and without the polish, interleaved in
one run (``timing.median_times``), and prints both medians and their ratio; with the polish's
iterations and KKT residuals per serve. Information only: nothing is asserted.
Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_polish.py [--repeat 15]``.
"""

from __future__ import annotations

import argparse

from timing import median_times

from servelib import aero, ik
from servelib.kinematics import ChainModel


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=15)
    a = ap.parse_args()
    model = ChainModel.from_data()
    params = ik.IKParams.from_data()
    launches = aero.serve_launches("paper")
    polish = ik.polish_kkt

    def with_polish():
        ik.polish_kkt = polish
        return ik.solve_serves(model, launches, params)

    def without_polish():
        ik.polish_kkt = lambda prob, x: None
        try:
            return ik.solve_serves(model, launches, params)
        finally:
            ik.polish_kkt = polish

    t_with, t_without = median_times([with_polish, without_polish], a.repeat)
    print(f"ik.solve_serves, paper mode, 3 serves, median of {a.repeat}:")
    print(f"  with polish     {1e3 * t_with:8.2f} ms")
    print(f"  without polish  {1e3 * t_without:8.2f} ms")
    print(f"  ratio with/without = {t_with / t_without:.3f}")
    for s, p in with_polish().items():
        pol = p.ik.polish
        print(f"  {s:6s} polish: {pol.iterations} Newton iterations, |grad L| = {pol.stationarity:.2e}, "
              f"|c| = {pol.constraint:.2e}, last step {pol.step:.2e}, held {len(pol.held)} bound(s)")


if __name__ == "__main__":
    main()
