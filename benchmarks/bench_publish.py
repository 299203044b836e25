"""Benchmark of servelib.io's publishing: one transactional publication against plain durable writes.

Run ``python benchmarks/bench_publish.py [--files N] [--repeat N] [--dir DIR]``. Prints medians (ms)
and ratios to a reference timed in the same run:

* reference: the same files written one by one with ``atomic_write_bytes`` (each fsynced and
  renamed into place, its folder fsynced), straight into a folder, no transaction;
* publish: ``Publisher`` over the previous set (stage, fsync, manifest, backups, journal, swap,
  roll forward), the entry checks of the old manifest and the journal included;
* read_manifest and verify_set of the published folder (the entry checks; every SHA-256).

The files go to ``--dir`` (default: a folder on /dev/shm when there is one, so that the ratios
show servelib's work rather than the disk's fsync latency).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from timing import median_times

from servelib import io


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=15)
    ap.add_argument("--dir", default="/dev/shm" if Path("/dev/shm").is_dir() else None)
    a = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="servelib-bench-publish-", dir=a.dir))
    try:
        names = [f"figures/f{i:04d}.png" if i % 2 else f"tables/t{i:04d}.csv" for i in range(a.files)]
        rounds = {"n": 0}

        def content():
            rounds["n"] += 1
            return {n: (n * 40 + str(rounds["n"])).encode() for n in names}

        def reference():
            for n, b in content().items():
                io.atomic_write_bytes(root / "plain" / n, b)

        def publish():
            with io.Publisher(root / "set", "--out").open() as pub:
                for n, b in content().items():
                    io.atomic_write_bytes(pub.new / n, b)
                pub.commit({"bench": True})

        publish()
        t_ref, t_pub = median_times([reference, publish], a.repeat)
        t_read, t_verify = median_times([lambda: io.read_manifest(root / "set"),
                                         lambda: io.verify_set(root / "set")], a.repeat)
        assert io.verify_set(root / "set").complete
        print(f"{a.files} files in {root.parent}, median of {a.repeat}:")
        print(f"  reference (atomic_write_bytes each)   {t_ref * 1e3:8.1f} ms")
        print(f"  publish (Publisher transaction)       {t_pub * 1e3:8.1f} ms   ratio {t_pub / t_ref:5.2f}")
        print(f"  read_manifest (entry checks)          {t_read * 1e3:8.2f} ms   ratio {t_read / t_ref:5.3f}")
        print(f"  verify_set (sizes and SHA-256)        {t_verify * 1e3:8.2f} ms   ratio {t_verify / t_ref:5.3f}")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
