"""Throughput of servelib.batch one sample at a time and batched, Dask scaling, memory per chunk, and the
cost of a Sobol' study, in one run.

A "serve" is one (sample, serve) pair: a sample of the inputs of data/uncertainty.toml evaluated for
the flat, slice and kick serves is three serves. Prints

1. (wall-clock and CPU-time rates: on a shared machine the CPU time is the one-core figure) one
   sample at a time (:func:`servelib.batch.run_batch` with N = 1, ``--loop-samples`` of them: the
   cost of one serve through the same functions) and the batched path (``run_batch`` on chunks of
   ``study.chunk`` samples) on ``--serves`` serves, for both modes and both closed-form laws, in
   serves/s, and their ratio (one at a time is the reference, 1x); with the stage split of the
   batched path (ball and aim / rest);
2. Dask: the batched path (peak torques only) on ``--dask-serves`` serves on a LocalCluster of 1
   and of 2 worker processes (127.0.0.1, no dashboard), and the ratio 2 workers / 1 worker; the
   machine's load average before each run (the machine is shared: read the ratio with it);
3. memory: peak RSS growth of one chunk (``study.chunk`` samples) through run_batch + ledger, so
   the memory of a study is that bound plus its output table (bytes per sample printed);
4. a Sobol' study's cost: seconds per sample of :func:`servelib.sensitivity.evaluate_chunk` (batched
   path + the ledger on every sample), and the extrapolated time of a 1e5-serve study on 2 workers.

Information only: nothing is asserted. Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_batch.py``
(``--serves 10000 --dask-serves 100000`` for the full sizes; smaller values for a quick look).
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np

from servelib import batch, sensitivity as sa


def samples(mode, n, seed=0):
    d = sa.load_distributions(mode)
    U = np.random.default_rng(seed).random((n, len(d)))
    return sa.to_inputs(U, d, mode)


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def loop_rate(ctx, X, k):
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(k):
        batch.run_batch(ctx, {key: X[key][i:i + 1] for key in batch.INPUTS})
    return 3 * k / (time.perf_counter() - t0), 3 * k / (time.process_time() - c0)


def batch_rate(ctx, X, chunk):
    n = len(X["T"])
    t0, c0 = time.perf_counter(), time.process_time()
    tb = cb = 0.0
    for a in range(0, n, chunk):
        part = {k: v[a:a + chunk] for k, v in X.items()}
        t1, c1 = time.perf_counter(), time.process_time()
        batch._ball_batch(ctx, batch._check_samples(part)[0], len(part["T"]))
        tb += time.perf_counter() - t1
        cb += time.process_time() - c1
        batch.run_batch(ctx, part)
    total, ctotal = time.perf_counter() - t0 - tb, time.process_time() - c0 - cb
    # the ball stage ran twice (once alone, to time it): subtract one
    return 3 * n / total, 3 * n / ctotal, cb / ctotal


def peaks_task(mode, law, part):
    ctx = batch.context(mode, law)
    out = batch.run_batch(ctx, part)
    return np.stack([np.max(np.abs(o.tau), axis=1) for o in out.values()], axis=1)


def dask_time(mode, law, X, chunk, workers):
    client, cluster = sa.connect(None, workers)
    try:
        client.run(batch.context, mode, law)  # build the context on every worker first
        n = len(X["T"])
        parts = [{k: v[a:a + chunk] for k, v in X.items()} for a in range(0, n, chunk)]
        t0 = time.perf_counter()
        futs = client.map(peaks_task, [mode] * len(parts), [law] * len(parts), parts, pure=False)
        client.gather(futs)
        return time.perf_counter() - t0
    finally:
        client.close()
        cluster.close()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--serves", type=int, default=10_000)
    ap.add_argument("--loop-samples", type=int, default=10)
    ap.add_argument("--dask-serves", type=int, default=100_000)
    ap.add_argument("--dask-mode", default="paper")
    args = ap.parse_args()
    chunk = sa.study_settings()["chunk"]
    print(f"[{load()}]")
    print("1. one sample at a time vs batched (serves/s; ratio to one at a time)")
    for mode in batch.MODES:
        for law in batch.BATCH_LAWS:
            ctx = batch.context(mode, law)
            X = samples(mode, max(args.serves // 3, args.loop_samples))
            lr, lc = loop_rate(ctx, X, args.loop_samples)
            br, bc, ball_share = batch_rate(ctx, X, chunk)
            print(f"   {mode:8s} {law:9s} wall: one {lr:7.1f}/s batched {br:7.1f}/s ratio {br / lr:5.1f}x | "
                  f"CPU time: one {lc:7.1f}/s batched {bc:7.1f}/s ratio {bc / lc:5.1f}x "
                  f"(ball+aim stage {100 * ball_share:.0f}% of batched CPU) [{load()}]")
    print(f"2. Dask on {args.dask_serves} serves, {args.dask_mode} mode, law paper (peak torques only)")
    X = samples(args.dask_mode, args.dask_serves // 3, seed=1)
    times = {}
    for w in (1, 2):
        print(f"   [{load()}] before {w} worker(s)")
        times[w] = dask_time(args.dask_mode, "paper", X, chunk, w)
        print(f"   {w} worker(s): {times[w]:.1f} s, {3 * len(X['T']) / times[w]:.0f} serves/s")
    print(f"   ratio 2 workers / 1 worker: {times[1] / times[2]:.2f}x")
    print("3. memory of one chunk")
    ctx = batch.context("physics", "paper")
    Xc = samples("physics", chunk, seed=2)
    r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tab = sa.evaluate_chunk("physics", "paper", Xc)
    r1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    per = tab.nbytes / tab.num_rows
    print(f"   peak RSS growth over a chunk of {chunk} samples: {(r1 - r0) / 1024:.0f} MiB (process peak "
          f"{r1 / 1024:.0f} MiB); output {per:.0f} B per sample -> 1e6 serves: "
          f"{per * 1e6 / 3 / 2**20:.0f} MiB of table")
    print("4. Sobol' study cost")
    Xs = samples("physics", 64, seed=3)
    t0 = time.perf_counter()
    sa.evaluate_chunk("physics", "paper", Xs)
    per_sample = (time.perf_counter() - t0) / 64
    t0 = time.perf_counter()
    batch.run_batch(ctx, Xs)
    per_sample_batch = (time.perf_counter() - t0) / 64
    est = 1e5 / 3 * per_sample / (2 * min(1.0, times[1] / times[2] / 2) if times else 1)
    print(f"   {per_sample * 1e3:.1f} ms per sample with the ledger ({per_sample_batch * 1e3:.1f} ms without); "
          f"a 1e5-serve study (33,334 samples) on 2 workers: ~{est / 60:.1f} min (extrapolated)")


if __name__ == "__main__":
    main()
