"""Benchmark and measurements of the predictive law on arm14: a 1.85 m man's flat serve.

For the design of ``servelib serve --chain arm14`` (ball speed ``--speed`` m/s, flat, to the T of the
deuce court) it solves the predictive law (servelib.laws.predictive) at ``--nodes`` swing intervals
and at twice as many, and the torque law on the same design, each timed (medians of ``--repeat``
rounds; the ratio predictive / torque is measured in the same run). It prints

* solver status, iterations, max collocation defect and dynamics residual, cost, T, follow-through;
* the change of the peak |tau| per joint between the two meshes (mesh refinement);
* the order and timing (ms before impact) of the peak angular speeds of the segments
  (servelib.laws.compare.segment_speeds, peak_time) up to impact, against Fleisig, Nicholls,
  Elliott & Escamilla 2003 (upper torso 58 ms before impact in men);
* the racket-head speed shares at impact, per joint ``J_j qd_j . v / |v|^2``, against Elliott,
  Marshall & Noffal 1995 (J Appl Biomech 11:433-442: internal rotation 54 %, wrist 31 %, elbow
  extension -14 %, shoulder linear velocity +10 %);
* the anatomical moments at maximal external rotation (servelib.anatomy) against Elliott, Fleisig,
  Nicholls & Escamilla 2003 (men: internal rotation 64.9 N m, elbow varus 67.6 N m);
* which joints sit on a range bound at impact, and the generators' activations there.

Information only: nothing is asserted. Run: ``python benchmarks/bench_predictive.py [--nodes N]
[--speed V] [--repeat R]`` (``OPENBLAS_NUM_THREADS=1`` recommended on a shared machine).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from timing import median_time

from servelib import anatomy, body, hipdrive, laws, serve, trajectory
from servelib.errors import SolverError
from servelib.kinematics import forward_kinematics, head_jacobian
from servelib.laws.compare import peak_time, segment_speeds, sequence_of
from servelib.laws.predictive import PredictiveSettings
from servelib.params import load


def design(speed: float):
    req = serve.ServeRequest.from_dict({"ball": {"speed": speed}, "player": {"height": 1.85, "sex": "male"},
                                        "model": {"chain": "arm14"}})
    model, side = serve.chain_for(req)
    launch = serve.solve_ball(req, model, side)
    P = serve.solve_posture(req, model, launch, serve.ik_params_for(req.player, model))
    return P, body.player_body(req.player, P.model), trajectory.TrajectoryParams.for_model(P.model, sex="male")


def report(P, pb, r, label):
    i = r.info
    print(f"{label}: status {r.status}, {r.iterations} IPOPT iterations, max defect {i['max_defect']:.1e}, "
          f"dynamics residual {i['dynamics_residual']:.1e} (of capacity), effort {r.cost:.4f} s, "
          f"acceleration term {i['regularisation']:.4f}, T = {r.T * 1e3:.1f} ms, follow-through "
          f"{i['T_follow'] * 1e3:.1f} ms, solve {i['seconds']:.1f} s")
    model = P.model
    t = np.linspace(0.0, r.T, 401)
    q, qd, qdd = r.evaluate(t)
    sp = segment_speeds(model, q, qd, sequence=sequence_of(model))
    peaks = {b: (t[-1] - peak_time(t, y)) * 1e3 for b, y in sp.items()}
    order = sorted(peaks, key=lambda b: -peaks[b])
    print("  peak segment speed, ms before impact: " + ", ".join(
        f"{b} {peaks[b]:.0f} ({np.rad2deg(sp[b].max()):.0f} deg/s)" for b in order)
        + "; Fleisig et al. 2003: upper torso 58 ms (men)")
    st = forward_kinematics(model, q[-1])
    J = head_jacobian(model, st)
    v = J @ qd[-1]
    share = (J * qd[-1]).T @ v / (v @ v)
    print("  racket-head speed shares at impact (per joint, %): " + ", ".join(
        f"{j + 1} {100 * share[j]:+.0f}" for j in range(model.n_joints) if abs(share[j]) >= 0.005)
        + f"; shoulder linear (joints 1-5) {100 * share[:5].sum():+.0f}, internal rotation (8) "
          f"{100 * share[7]:+.0f}, elbow (9) {100 * share[8]:+.0f}, wrist (11, 12) {100 * share[10:12].sum():+.0f}; "
          "Elliott, Marshall & Noffal 1995: IR 54, wrist 31, elbow -14, shoulder linear +10")
    s = laws.LawSettings.from_data(model)
    k = anatomy.mer_sample(model, q, s.er_min_elbow_flexion, branch_low=s.er_branch_low)
    hip = r.hip
    am = anatomy.anatomical_moments(model, pb, q[k:k + 1], qd[k:k + 1], qdd[k:k + 1],
                                    None if hip is None else hip.a_root(t[k:k + 1], r.T))
    lit = load("literature")
    print(f"  at MER (t = {t[k] * 1e3:.0f} ms, {(r.T - t[k]) * 1e3:.0f} ms before impact): internal-rotation moment "
          f"{am.shoulder_internal_rotation[0]:.1f} N m (Elliott et al. 2003 men "
          f"{lit.number('elliott2003.men.shoulder_internal_rotation_moment', 'N m'):g}), elbow varus "
          f"{am.elbow_varus[0]:.1f} N m ({lit.number('elliott2003.men.elbow_varus_moment', 'N m'):g})")
    N1 = i["nodes"][0]
    act = {int(j) + 1: (i["a_pos"][N1, a], i["a_neg"][N1, a]) for a, j in enumerate(i["free"])}
    print(f"  at impact: joints on a range bound {i['at_range_at_impact']}, generators >= 0.99 active "
          f"{i['saturated_at_impact']}, speed_bound reached anywhere: {i['speed_bound_hit']}; activations (+, -): "
          + ", ".join(f"{j} ({a:.2f}, {b:.2f})" for j, (a, b) in act.items()))
    print("  joint speed at impact, deg/s (w_max): " + ", ".join(
        f"{int(j) + 1} {np.rad2deg(qd[-1, j]):+.0f} ({np.rad2deg(i['actuators'].max_speed[j]):.0f})" for j in i["free"]))
    return np.abs(i["tau"][: N1 + 1]).max(axis=0)


def main(nodes: int, speed: float, repeat: int) -> None:
    P, pb, tp = design(speed)
    hip = hipdrive.drive_for(P.model)
    v = P.racket.v_racket_W
    print(f"arm14, 1.85 m man, flat serve {speed:g} m/s: racket-head speed at impact {np.linalg.norm(v):.2f} m/s")

    def pred(n):
        ps = PredictiveSettings.from_data(swing_nodes=n, follow_nodes=max(1, n // 4))
        return laws.plan("predictive", P.model, tp.q_initial, P.ik.q, v, traj=tp, body=pb, hip=hip, predictive=ps)

    def torque():
        return laws.plan("torque", P.model, tp.q_initial, P.ik.q, v, traj=tp, body=pb, hip=hip)

    runs = []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        runs.append((pred(nodes), time.perf_counter() - t0, time.process_time() - c0))
    r1, t_pred, c_pred = runs[-1][0], float(np.median([s for _, s, _ in runs])), float(np.median([c for *_, c in runs]))
    pk1 = report(P, pb, r1, f"predictive, {nodes} + {max(1, nodes // 4)} intervals")
    try:
        r2 = pred(2 * nodes)
    except SolverError as exc:
        print(f"predictive, {2 * nodes} intervals: no solution ({str(exc).splitlines()[0][:160]}); "
              "no mesh-refinement measurement")
    else:
        pk2 = report(P, pb, r2, f"predictive, {2 * nodes} + {max(1, 2 * nodes // 4)} intervals")
        rel = np.abs(pk2 - pk1) / np.maximum(pk2, 1e-9)
        print("  mesh refinement, peak |tau| up to impact (N m) coarse -> fine (change): " + ", ".join(
            f"{j + 1} {pk1[j]:.1f} -> {pk2[j]:.1f} ({100 * rel[j]:.1f} %)" for j in r1.info["free"]))
    t_torque = median_time(torque, repeat, warmup=True)
    c0 = time.process_time()
    torque()
    c_torque = time.process_time() - c0
    print(f"time per solve: predictive ({nodes} intervals) median {t_pred:.1f} s wall ({c_pred:.1f} s CPU), torque law "
          f"median {t_torque:.2f} s wall ({c_torque:.2f} s CPU); ratio {t_pred / t_torque:.1f} wall, "
          f"{c_pred / c_torque:.1f} CPU")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=20)
    ap.add_argument("--speed", type=float, default=50.0)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    main(a.nodes, a.speed, a.repeat)
