"""Benchmark and measurements of the anatomical chain arm14 against paper12, physics-mode serves.

For each physics-mode serve (aero.serve_launches("physics")) and both chains: the impact-posture IK
(ik.IKParams.for_model) and the torque law (servelib.laws, its own T) are timed (medians of
``--repeat`` rounds after a warm-up) and printed with their ratio to paper12's time on the same
serve, measured in the same run. Under the torque law on arm14 it prints the peak elbow-extension
speed (joint 9) and wrist-flexion speed (joint 11) against Fleisig, Nicholls, Elliott & Escamilla
2003 (Sports Biomech 2(1):51-64; data/literature.toml [fleisig2003.peak_speed]) and the peak
shoulder internal-rotation torque tau_8 (+ internal, ISB) against Elliott, Fleisig, Nicholls &
Escamilla 2003 (J Sci Med Sport 6(1):76-87; [elliott2003.men]).

Information only: nothing is asserted. Run: ``python benchmarks/bench_arm14.py [--repeat R]``
(single-threaded BLAS is recommended on a shared machine: ``OPENBLAS_NUM_THREADS=1``).
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import median_time

from servelib import dynamics, ik, laws, trajectory
from servelib.aero import serve_launches
from servelib.kinematics import ChainModel
from servelib.params import load


def main(repeat: int) -> None:
    launches = serve_launches("physics")
    lit = load("literature")
    ref = {k: lit.number(f"fleisig2003.peak_speed.{k}", "deg/s") for k in ("elbow_extension", "wrist_flexion")}
    ir_ref = lit.number("elliott2003.men.shoulder_internal_rotation_moment", "N m")
    times = {}
    for chain in ("paper12", "arm14"):
        m = ChainModel.from_data(chain=chain)
        p, tp = ik.IKParams.for_model(m), trajectory.TrajectoryParams.for_model(m)
        for s, L in launches.items():
            t_ik = median_time(lambda: ik.solve_serves(m, {s: L}, p), repeat, warmup=True)
            P = ik.solve_serves(m, {s: L}, p)[s]
            b = dynamics.BodyParams.from_data(P.model)
            st = laws.LawSettings.from_data(P.model, traj=tp)

            def torque():
                return laws.plan("torque", P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, traj=tp, body=b,
                                 settings=st)

            t_law = median_time(torque, repeat, warmup=True)
            times[chain, s] = (t_ik, t_law)
            if chain == "arm14":
                r = torque()
                t = np.linspace(0.0, r.T, 2001)
                q, qd, qdd = r.evaluate(t)
                tau = dynamics.inverse_dynamics(P.model, b, q, qd, qdd).tau
                pk = np.rad2deg(np.max(np.abs(qd), axis=0))
                print(f"arm14 {s:5s} torque law T = {r.T:.3f} s, hip {P.ik.hip_height:.3f} m: "
                      f"elbow extension (9) {pk[8]:.0f} deg/s = {pk[8] / ref['elbow_extension']:.2f} x "
                      f"{ref['elbow_extension']:g}; wrist flexion (11) {pk[10]:.0f} deg/s = "
                      f"{pk[10] / ref['wrist_flexion']:.2f} x {ref['wrist_flexion']:g}; peak internal-rotation "
                      f"tau_8 {np.max(tau[:, 7]):.1f} N m = {np.max(tau[:, 7]) / ir_ref:.2f} x {ir_ref:g}")
    print(f"\ntimings (median of {repeat}), ratio to paper12 on the same serve:")
    for s in launches:
        (a_ik, a_law), (b_ik, b_law) = times["paper12", s], times["arm14", s]
        print(f"  {s:5s} IK paper12 {1e3 * a_ik:6.1f} ms, arm14 {1e3 * b_ik:6.1f} ms ({b_ik / a_ik:.2f}x); "
              f"torque law paper12 {a_law:5.2f} s, arm14 {b_law:5.2f} s ({b_law / a_law:.2f}x)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    main(ap.parse_args().repeat)
