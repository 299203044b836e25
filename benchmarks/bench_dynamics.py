"""Benchmark of servelib.dynamics against Pinocchio's rnea in a Python loop, measured in one run.

Prints, for 151, 1,500 and 15,000 samples of one serve and for a batch of 1,000 trajectories
(a sweep of T over [0.25, 0.35] s, 151 samples each), the median time of

* Pinocchio ``rnea`` called once per sample in a Python loop (the reference, 1x),
* ``inverse_dynamics`` (exact path, vectorised), and
* ``inverse_dynamics_paper`` (the paper's recipe: 27 forward-kinematics passes a sample),

and their ratios to the reference (Pinocchio and the exact path are timed in turn within each
repeat, so a slow spell of the machine hits both), plus the largest difference of the exact path from
``rnea`` relative to the peak torque. Performance goals (printed for comparison, not asserted): exact <= 1.0x per
serve and <= 0.8x on the batch; recipe <= 10x. No environment tweaks (allocator variables, thread counts) are needed or set.
Run: ``python benchmarks/bench_dynamics.py [--repeat R]``.
"""

from __future__ import annotations

import argparse

import numpy as np
import pinocchio as pin

from servelib import dynamics as dy
from servelib import kinematics as kin
from servelib import urdf
from servelib.params import load
from timing import median_times



def _cubic(T, n):
    """A cubic test swing from the Figure-1 angles to Table 1 Flat (data/paper.toml), s = t / T."""
    P = load("paper")
    qI = np.deg2rad(P.array("figure1.q", "deg", (12,)))
    dq = np.deg2rad(P.array("serve.flat.q_final", "deg", (12,))) - qI
    w = np.cos(1.3 * np.arange(12) + 0.4)
    w[10:] = 0.0
    c2, c3 = 3 * dq + w, -2 * dq - w
    T = np.atleast_1d(np.asarray(T, float))

    def q_of_t(t, T0=T[0]):
        s = np.asarray(t)[:, None] / T0
        return qI + c2 * s**2 + c3 * s**3

    s = np.linspace(0.0, 1.0, n)[None, :, None]
    Tb = T[:, None, None]
    q = qI + c2 * s**2 + c3 * s**3 + 0.0 * Tb
    qd = (2 * c2 * s + 3 * c3 * s**2) / Tb
    qdd = (2 * c2 + 6 * c3 * s) / Tb**2
    t = np.linspace(0.0, T[0], n)
    return q.reshape(-1, 12), qd.reshape(-1, 12), qdd.reshape(-1, 12), q_of_t, t


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=21)
    args = ap.parse_args(argv)
    model = kin.ChainModel.from_data()
    body = dy.BodyParams.from_data(model)
    pm = pin.buildModelFromXML(urdf.chain_to_urdf(model, body))
    pm.gravity.linear = np.asarray(body.g, float)
    pd = pm.createData()
    perm = np.array([pm.idx_qs[pm.getJointId(urdf.joint_name(n))] for n in range(1, 13)])

    def pin_loop(q, qd, qdd, out=None):
        qp, vp, ap_ = (np.ascontiguousarray(x[:, np.argsort(perm)]) for x in (q, qd, qdd))

        def run():
            for i in range(len(qp)):
                tau = pin.rnea(pm, pd, qp[i], vp[i], ap_[i])
                if out is not None:
                    out[i] = tau[perm]
        return run

    print(f"{'case':<28}{'samples':>9}{'pinocchio ms':>14}{'exact ms':>10}{'ratio':>8}{'recipe ms':>11}{'ratio':>8}"
          f"{'exact err':>11}")
    cases = [("one serve, T = 0.3 s", [0.3], n) for n in (151, 1500, 15000)]
    cases.append(("batch: 1000 T in [0.25,0.35]", np.linspace(0.25, 0.35, 1000), 151))
    for name, Ts, n in cases:
        q, qd, qdd, q_of_t, t = _cubic(Ts, n)
        rep = max(3, min(args.repeat, int(args.repeat * 3000 / len(q))))
        times = median_times([pin_loop(q, qd, qdd), lambda: dy.inverse_dynamics(model, body, q, qd, qdd)], rep)
        if len(Ts) == 1:  # the recipe on its own (its large temporaries would evict the others' caches)
            times += median_times([lambda: dy.inverse_dynamics_paper(model, body, q_of_t, t)], rep)
        t_pin, t_ex = times[:2]
        line = f"{name:<28}{len(q):>9}{t_pin * 1e3:>14.3f}{t_ex * 1e3:>10.3f}{t_ex / t_pin:>8.2f}"
        line += f"{times[2] * 1e3:>11.3f}{times[2] / t_pin:>8.2f}" if len(Ts) == 1 else " " * 19
        ref = np.empty_like(q)
        pin_loop(q, qd, qdd, ref)()
        err = np.abs(dy.inverse_dynamics(model, body, q, qd, qdd).tau - ref).max() / np.abs(ref).max()
        print(line + f"{err:>11.1e}", flush=True)


if __name__ == "__main__":
    main()
