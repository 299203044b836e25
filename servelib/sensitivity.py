"""Global sensitivity of the regenerated numbers to the inputs the paper leaves open.

``servelib sensitivity``: sample the distributions of ``data/uncertainty.toml`` (Saltelli's scheme
for Sobol' indices, or a Morris design for screening; SALib), evaluate every sample through
:mod:`servelib.batch` in chunks (serially, on a local Dask cluster or on an existing one), and write

* ``samples.parquet``: one row per (law, sample): the inputs, the peak torque per serve and joint
  (N m), the RMS of the impact posture against Table 1 (deg), the landing point (m), legality, the
  IK fallback flag, and each claim's truth value by :func:`servelib.ledger.evaluate_claims` on the
  sample's results;
* ``indices.csv``: first and total Sobol' indices (or Morris mu*, sigma) of every peak torque with
  their confidence intervals;
* ``robustness.md``: for each claim of Secs. 3-5 and each law, the fraction of the input space where
  the claim holds, with its Wilson score interval;
* ``sobolIndices.png``, ``torqueDistributions.png`` (:mod:`servelib.figures.robustness`);

as one set through :class:`servelib.io.Publisher` (manifest stamped with the code and data digest).

Determinism: the sampling is seeded (``study.seed``), chunks are fixed slices of the sample matrix and
each chunk's evaluation is deterministic (the IK fallback seeds its multistart from ``data/ik.toml``),
so a Dask run equals the serial run bit for bit. Each chunk's table is cached under a hash of the
code, the data, the mode, the law and the chunk's inputs, with the SHA-256 of its bytes beside it
(a chunk whose bytes do not match is computed again), so an interrupted study resumes where it
stopped. The study's size is checked against the memory available before anything is sampled
(:func:`check_memory`).
"""

from __future__ import annotations

import hashlib
import io as _io
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from servelib import batch, ledger
from servelib.errors import DataFileError, InputError
from servelib.params import TABLES, data_dir, read_data_file

METHODS = ("sobol", "morris")
DISTRIBUTIONS = {"uniform": 2, "normal": 2, "truncnormal": 4}
#: Claims judged in robustness.md: those of these sections of the paper.
SECTIONS = ("Sec. 3", "Sec. 4", "Sec. 5")
#: Seconds to wait for a scheduler given by address before calling it unreachable.
CONNECT_TIMEOUT = 3
#: Copies of a sample's rows the study may hold at once: the chunk tables and their concatenation,
#: and the column SALib's analysis converts to float (measured peak: about twice the tables).
MEMORY_HEADROOM = 2.0
#: Bytes per sample and law that no measured study comes near (:func:`bytes_per_sample`: about
#: 1.3 kB per law on the three serves): a study that fits at this size is not measured.
SAMPLE_BYTES_CEILING = 65536
#: Statuses of servelib.ledger that count as "the claim holds".
HOLDS = ("reproduced", "holds by construction")


@dataclass(frozen=True)
class Distribution:
    """One uncertain input: ``kind`` in :data:`DISTRIBUTIONS`, ``params`` in ``unit``, its source."""

    name: str
    kind: str
    params: tuple
    unit: str
    modes: tuple
    source: str

    def ppf(self, u):
        """Inverse CDF: unit-interval points ``u`` -> input values (``unit``)."""
        from scipy import stats

        u = np.asarray(u, float)
        p = self.params
        if self.kind == "uniform":
            return p[0] + u * (p[1] - p[0])
        if self.kind == "normal":
            return stats.norm.ppf(u, loc=p[0], scale=p[1])
        a, b = (p[2] - p[0]) / p[1], (p[3] - p[0]) / p[1]
        return stats.truncnorm.ppf(u, a, b, loc=p[0], scale=p[1])


def load_distributions(mode: str | None = None, path: str | os.PathLike | None = None) -> list[Distribution]:
    """The inputs of ``data/uncertainty.toml`` (or ``path``) that exist in ``mode`` (all if None).

    Raises :class:`DataFileError` for an unknown distribution, a wrong number of parameters, a
    spread <= 0, low >= high, or an unknown input name.
    """
    path = Path(path) if path is not None else data_dir() / "uncertainty.toml"
    d = read_data_file(path, TABLES["uncertainty"])
    names = []
    for k in d.keys("inputs."):
        n = k.split(".")[1]
        if n not in names:
            names.append(n)
    out = []
    for n in names:
        if n not in batch.INPUTS:
            raise DataFileError(f"{path.name}: inputs.{n} is not an input of the study; allowed {batch.INPUTS}")
        kind = d.string(f"inputs.{n}.dist")
        if kind not in DISTRIBUTIONS:
            raise DataFileError(f"{path.name}: inputs.{n}.dist = {kind!r} is not one of {tuple(DISTRIBUTIONS)}")
        e = d.entries.get(f"inputs.{n}.params")
        if e is None:
            raise DataFileError(f"{path.name}: missing key 'inputs.{n}.params'")
        p = e.value
        if (not isinstance(p, list) or len(p) != DISTRIBUTIONS[kind]
                or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in p)):
            raise DataFileError(f"{path.name}: inputs.{n}.params must be {DISTRIBUTIONS[kind]} finite numbers "
                                f"for a {kind} distribution, got {p!r}")
        p = tuple(float(x) for x in p)
        if kind == "uniform" and not p[0] < p[1]:
            raise DataFileError(f"{path.name}: inputs.{n}.params must have low < high, got {list(p)}")
        if kind in ("normal", "truncnormal") and not p[1] > 0:
            raise DataFileError(f"{path.name}: inputs.{n}.params spread (sd) must be > 0, got {p[1]}")
        if kind == "truncnormal" and not p[2] < p[3]:
            raise DataFileError(f"{path.name}: inputs.{n}.params must have low < high, got {list(p[2:])}")
        modes = d.entries.get(f"inputs.{n}.modes")
        modes = tuple(modes.value) if modes is not None else batch.MODES
        if mode is None or mode in modes:
            out.append(Distribution(n, kind, p, e.unit, modes, e.source))
    if not out:
        raise DataFileError(f"{path.name}: no input for mode {mode!r}")
    return out


def study_settings() -> dict:
    """``[study]`` of ``data/uncertainty.toml``."""
    from servelib.params import load

    d = load("uncertainty")
    return {"chunk": d.integer("study.chunk", "1", 1, 1_000_000), "seed": d.integer("study.seed", "1", 0, 2**32 - 1),
            "levels": d.integer("study.morris_levels", "1", 2, 100),
            "confidence": d.number("study.confidence", "1", 0.5, 0.999),
            "default_n": d.integer("study.default_n", "1", 1, 1_000_000)}


def problem(dists) -> dict:
    """SALib problem on the unit hypercube (inputs are transformed by :meth:`Distribution.ppf`)."""
    return {"num_vars": len(dists), "names": [d.name for d in dists], "bounds": [[0.0, 1.0]] * len(dists)}


def check_n(method: str, n: int) -> int:
    """``n`` as an int, checked: >= 2, a power of two for Saltelli's scheme."""
    if method not in METHODS:
        raise InputError(f"method must be one of {METHODS}, got {method!r}")
    if not isinstance(n, (int, np.integer)) or n < 2:
        raise InputError(f"--n must be an integer >= 2, got {n!r}")
    if method == "sobol" and n & (n - 1):
        raise InputError(f"--n must be a power of two for Saltelli's Sobol' sampling, got {n} "
                         f"(nearest: {2 ** round(math.log2(n))})")
    return int(n)


def sample_count(method: str, n: int, d: int) -> int:
    """Rows of the design for base size ``n`` and ``d`` inputs: Saltelli's ``n (d + 2)`` (first and
    total indices, no second order) or Morris's ``n (d + 1)`` (``n`` trajectories)."""
    return n * (d + 2) if method == "sobol" else n * (d + 1)


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable`` of ``/proc/meminfo``, else
    free physical pages), or None where neither can be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return None


def bytes_per_sample(mode: str, laws, d: int) -> int:
    """Memory one sample of the study holds until it is written: its unit row and input row (``U``:
    ``d`` floats, ``X``: one per input of :data:`servelib.batch.INPUTS`) and, per law, its row of the samples table (measured on a one-sample chunk of
    the nominal inputs, :func:`evaluate_chunk`), times :data:`MEMORY_HEADROOM`."""
    X = {k: np.array([float(v)]) for k, v in batch.nominal_inputs().items()}
    row = sum(evaluate_chunk(mode, law, X).nbytes for law in laws)
    return int(MEMORY_HEADROOM * ((d + len(batch.INPUTS)) * 8 + row))


def check_memory(method: str, n: int, mode: str, laws, d: int, available: int | None = None) -> int:
    """``n`` if the study of base size ``n`` fits in ``available`` bytes (default
    :func:`available_memory`), else :class:`InputError` naming the memory it needs, the memory there
    is and the largest ``n`` that fits (a power of two for Sobol')."""
    available = available_memory() if available is None else available
    if available is None or sample_count(method, n, d) * SAMPLE_BYTES_CEILING * len(laws) <= available:
        return n  # fits even at the ceiling: no need to measure a sample
    per = bytes_per_sample(mode, laws, d)
    need = sample_count(method, n, d) * per
    if need <= available:
        return n
    fits = available // (per * sample_count(method, 1, d))
    if method == "sobol":
        fits = 2 ** int(math.floor(math.log2(fits))) if fits >= 1 else 0
    advice = (f"the largest --n that fits is {fits}" if fits >= 2 else
              "no study of this size fits: free memory or run it on a larger machine (--scheduler)")
    raise InputError(f"--n {n} needs about {need / 1e9:.2f} GB for its {sample_count(method, n, d):,} samples "
                     f"({per:,} bytes each), more than the {available / 1e9:.2f} GB of memory available: {advice}")


def sample_unit(method: str, prob: dict, n: int, seed: int, levels: int = 4) -> np.ndarray:
    """Unit-hypercube design: Saltelli (``n (D + 2)`` rows, scrambled Sobol' sequence) or Morris
    (``n (D + 1)`` rows, ``levels`` grid levels)."""
    n = check_n(method, n)
    if method == "sobol":
        from SALib.sample import sobol as s

        return s.sample(prob, n, calc_second_order=False, scramble=True, seed=seed)
    from SALib.sample import morris as m

    return m.sample(prob, n, num_levels=levels, seed=seed)


def transform(U: np.ndarray, dists) -> np.ndarray:
    """Unit design ``U`` (n, D) -> input values (n, D) through each distribution's inverse CDF."""
    U = np.asarray(U, float)
    if U.ndim != 2 or U.shape[1] != len(dists):
        raise InputError(f"U must have shape (n, {len(dists)}), got {U.shape}")
    return np.column_stack([d.ppf(U[:, j]) for j, d in enumerate(dists)])


def to_inputs(U: np.ndarray, dists, mode: str) -> dict:
    """Unit design ``U`` (n, D) -> ``{input: (n,)}`` for every input of :data:`servelib.batch.INPUTS`
    (inputs absent from ``dists`` or from ``mode`` keep their nominal value)."""
    nom = batch.nominal_inputs()
    X = {k: np.full(U.shape[0], float(v)) for k, v in nom.items()}
    V = transform(U, dists)
    for j, d in enumerate(dists):
        X[d.name] = V[:, j]
    return X


def analyze(method: str, prob: dict, U: np.ndarray, Y: np.ndarray, seed: int, confidence: float = 0.95,
            levels: int = 4) -> dict:
    """Sobol' first/total indices with bootstrap intervals, or Morris mu*/sigma, of output ``Y`` (n,).

    Returns ``{"S1", "S1_conf", "ST", "ST_conf"}`` or ``{"mu_star", "mu_star_conf", "sigma"}``, each (D,)
    (``*_conf``: half-width of the ``confidence`` interval)."""
    Y = np.asarray(Y, float)
    if method == "sobol":
        from SALib.analyze import sobol as a

        r = a.analyze(prob, Y, calc_second_order=False, conf_level=confidence, seed=seed)
        return {k: np.asarray(r[k]) for k in ("S1", "S1_conf", "ST", "ST_conf")}
    from SALib.analyze import morris as a

    r = a.analyze(prob, U, Y, num_levels=levels, conf_level=confidence, seed=seed)
    return {k: np.asarray(r[k]) for k in ("mu_star", "mu_star_conf", "sigma")}


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval (Wilson 1927, JASA 22:209-212) of a binomial fraction ``k/n``."""
    from scipy import stats

    if n <= 0:
        return (float("nan"), float("nan"))
    z = stats.norm.ppf(0.5 + confidence / 2.0)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, centre - half), min(1.0, centre + half))


# --------------------------------------------------------------------------------------------------
# Chunks
# --------------------------------------------------------------------------------------------------
def _claims():
    return ledger.load_claims()


def evaluate_chunk(mode: str, law: str, X: dict) -> "pyarrow.Table":  # noqa: F821
    """Evaluate the samples ``X`` (``{input: (n,)}``) through :mod:`servelib.batch` and the ledger:
    one row per sample (columns in the module docstring)."""
    import pyarrow as pa

    # one BLAS thread, as in a Dask worker (which sets it so): a chunk gives the same bits in the
    # calling process and on any worker
    with threadpool_limits(limits=1, user_api="blas"):
        return _evaluate_chunk(pa, mode, law, X)


def _evaluate_chunk(pa, mode: str, law: str, X: dict):
    ctx = batch.context(mode, law)
    out = batch.run_batch(ctx, X)
    rms = batch.table1_rms(ctx, out)
    n = len(next(iter(X.values())))
    cols = {k: np.asarray(X[k], float) for k in batch.INPUTS}
    for s, o in out.items():
        peaks = np.max(np.abs(o.tau), axis=1)
        for j in range(12):
            cols[f"tau_peak.{s}.theta{j + 1}"] = peaks[:, j]
        cols[f"table1_rms.{s}"] = rms[s]
        cols[f"landing.{s}.x"] = o.landing_point[:, 0]
        cols[f"landing.{s}.y"] = o.landing_point[:, 1]
        cols[f"legal.{s}"] = np.asarray(o.legal, bool)
        cols[f"ik_fallback.{s}"] = np.asarray(o.ik_fallback, bool)
    claims = _claims()
    paths = batch.head_paths(ctx, out)
    truth: dict = {}
    for i in range(n):
        rows = ledger.evaluate_claims(batch.results_for_ledger(ctx, out, i, paths), claims)
        for r in rows:
            truth.setdefault(f"claim.{r.id}", []).append(None if r.status == "not reproducible" else r.status in HOLDS)
    for k, v in truth.items():
        cols[k] = pa.array(v, type=pa.bool_())
    return pa.table(cols)


def chunk_key(mode: str, law: str, X: dict) -> str:
    """Content hash of a chunk over everything its table depends on: the code and data digests, the
    versions of the numerical packages (:func:`servelib.provenance.package_versions`), the mode, the
    law and every input of the chunk (name, shape and bytes). ``X`` must hold exactly the inputs of
    :data:`servelib.batch.INPUTS`."""
    from servelib.provenance import code_digest, data_identity, json_key, package_versions

    if set(X) != set(batch.INPUTS):
        extra, missing = sorted(set(X) - set(batch.INPUTS)), sorted(set(batch.INPUTS) - set(X))
        raise InputError(f"a chunk's inputs must be exactly {batch.INPUTS}: unknown {extra}, missing {missing}")
    h = hashlib.sha256(f"{code_digest()}\n{data_identity()['sha256']}\n{json_key(package_versions())}\n"
                       f"{mode}\n{law}\n".encode())
    for k in sorted(X):
        v = np.ascontiguousarray(X[k], dtype="<f8")
        h.update(f"{k}{v.shape}".encode())
        h.update(v.tobytes())
    return h.hexdigest()


def _cached_chunk(mode, law, X, cache):
    """Worker task: the chunk's table as Parquet bytes (read from ``cache`` if present)."""
    import pyarrow.parquet as pq

    key = chunk_key(mode, law, X)
    f = Path(cache) / f"{key}.parquet" if cache else None
    if f is not None and f.exists():
        data = _verified(f)
        if data is not None:
            return key, data, False
    buf = _io.BytesIO()
    pq.write_table(evaluate_chunk(mode, law, X), buf)
    return key, buf.getvalue(), True


def default_cache() -> Path:
    """``SERVELIB_CACHE`` or ``<checkout>/.cache/sensitivity`` (ignored by git)."""
    env = os.environ.get("SERVELIB_CACHE")
    return Path(env) if env else Path(__file__).resolve().parent.parent / ".cache" / "sensitivity"


@dataclass
class RunStats:
    """Chunks computed and chunks read from the cache."""

    computed: int = 0
    cached: int = 0


def _verified(f: Path) -> bytes | None:
    """The bytes of the cached chunk ``f`` if their SHA-256 equals the one stored beside it
    (``f.sha256``), else None (the chunk is computed again and the cache entry replaced)."""
    try:
        data = f.read_bytes()
        stored = f.with_suffix(".sha256").read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    return data if hashlib.sha256(data).hexdigest() == stored else None


def _store(cache, key, data):
    """Cache a chunk's Parquet bytes with their digest (the digest written last: a chunk whose digest
    is missing or differs is never read)."""
    from servelib.io import atomic_write_bytes

    if cache:
        Path(cache).mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(Path(cache) / f"{key}.parquet", data)
        atomic_write_bytes(Path(cache) / f"{key}.sha256", (hashlib.sha256(data).hexdigest() + "\n").encode("ascii"))


def connect(scheduler: str | None, workers: int | None):
    """A Dask client: on ``scheduler`` (an address) or on a new LocalCluster of ``workers`` processes
    bound to 127.0.0.1 without dashboard. ``(None, None)`` for ``workers`` None and no scheduler."""
    if scheduler is None and workers is None:
        return None, None
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"--scheduler {scheduler!r} is unreachable ({type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else 'no answer'}); give the address "
                             "of a running Dask scheduler, e.g. tcp://127.0.0.1:8786") from None
    if not isinstance(workers, int) or workers < 1:
        raise InputError(f"--workers must be an integer >= 1, got {workers!r}")
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=40,
                           env={"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
    return Client(cluster), cluster


def run_chunks(mode: str, law: str, X: dict, *, chunk: int, cache=None, client=None, progress: bool = False,
               stats: RunStats | None = None):
    """Evaluate ``X`` in chunks of ``chunk`` rows (serially, or on ``client``); the rows in order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    n = len(next(iter(X.values())))
    parts = [{k: np.asarray(v[a:a + chunk]) for k, v in X.items()} for a in range(0, n, chunk)]
    stats = RunStats() if stats is None else stats
    results: list = [None] * len(parts)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(parts), desc=f"{mode}/{law} chunks", unit="chunk")

    def done(i, key, data, computed):
        if computed:
            _store(cache, key, data)
            stats.computed += 1
        else:
            stats.cached += 1
        results[i] = pq.read_table(pa.BufferReader(data))
        if bar is not None:
            bar.update(1)

    if client is None:
        for i, p in enumerate(parts):
            done(i, *_cached_chunk(mode, law, p, cache))
    else:
        from dask.distributed import as_completed

        futs = {client.submit(_cached_chunk, mode, law, p, str(cache) if cache else None, pure=False): i
                for i, p in enumerate(parts)}
        for f in as_completed(futs):
            done(futs[f], *f.result())
    if bar is not None:
        bar.close()
    return pa.concat_tables(results)


# --------------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------------
def peak_columns(table) -> list[str]:
    return [c for c in table.column_names if c.startswith("tau_peak.")]


def claim_fractions(table, confidence: float) -> dict:
    """``{claim id: (holds, evaluated, (lo, hi))}`` over the rows of ``table``."""
    out = {}
    for c in table.column_names:
        if not c.startswith("claim."):
            continue
        v = table.column(c).to_numpy(zero_copy_only=False)
        ev = np.array([x is not None for x in v])
        k = int(sum(bool(x) for x in v[ev]))
        m = int(ev.sum())
        out[c[len("claim."):]] = (k, m, wilson(k, m, confidence))
    return out


def study(method: str, n: int, mode: str, laws=batch.BATCH_LAWS, *, cache=None, client=None,
          progress: bool = False, uncertainty=None, stats: RunStats | None = None, chunk: int | None = None) -> dict:
    """Sample, evaluate and analyse: ``{"dists", "problem", "U", "tables": {law: Table},
    "indices": {law: {output: dict}}, "settings"}``."""
    st = study_settings()
    dists = load_distributions(mode, uncertainty)
    prob = problem(dists)
    U = sample_unit(method, prob, n, st["seed"], st["levels"])
    X = to_inputs(U, dists, mode)
    tables, indices = {}, {}
    for law in laws:
        t = run_chunks(mode, law, X, chunk=chunk or st["chunk"], cache=cache, client=client, progress=progress, stats=stats)
        tables[law] = t
        indices[law] = {c: analyze(method, prob, U, t.column(c).to_numpy(), st["seed"], st["confidence"],
                                   st["levels"]) for c in peak_columns(t)}
    return {"method": method, "n": n, "mode": mode, "dists": dists, "problem": prob, "U": U, "tables": tables,
            "indices": indices, "settings": st}


def robustness_markdown(res: dict, stamp: str) -> str:
    """``robustness.md``: per claim of Secs. 3-5 and per law, the fraction of samples where it holds."""
    claims = {c["id"]: c for c in ledger.load_claims()}
    laws_ = list(res["tables"])
    conf = res["settings"]["confidence"]
    fr = {law: claim_fractions(t, conf) for law, t in res["tables"].items()}
    nrows = {law: t.num_rows for law, t in res["tables"].items()}
    lines = [f"# Robustness of the claims ({res['mode']} mode)", "",
             f"<!-- {stamp} -->", "",
             f"Each claim of Secs. 3-5 of the paper (data/claims.toml, judged by servelib.ledger) evaluated on "
             f"every sample of a {res['method']} design (base n = {res['n']}, "
             f"{', '.join(f'{nrows[l]} samples for law {l}' for l in laws_)}) drawn from data/uncertainty.toml. "
             f"'Holds' = status reproduced or holds by construction. Interval: Wilson score interval at "
             f"{conf:.0%} for the binomial fraction (the design points are quasi-random, not independent draws, "
             "so the interval is indicative).", "",
             "Inputs: " + "; ".join(f"{d.name} {d.kind}{list(d.params)} {d.unit}" for d in res["dists"]), "",
             "| claim | where | " + " | ".join(f"holds, law {l} [{conf:.0%} CI]" for l in laws_) + " |",
             "|---|---|" + "---|" * len(laws_)]
    for cid in fr[laws_[0]]:
        where = claims.get(cid, {}).get("where", "")
        if not where.startswith(SECTIONS):
            continue
        cells = []
        for l in laws_:
            k, m, (lo, hi) = fr[l].get(cid, (0, 0, (float("nan"),) * 2))
            cells.append("not evaluated" if m == 0 else f"{k / m:.2f} [{lo:.2f}, {hi:.2f}] ({k}/{m})")
        lines.append(f"| {cid} | {where} | " + " | ".join(cells) + " |")
    lines += ["", "Total Sobol' index of the peak torques (largest input per joint, averaged over the serves):"
              if res["method"] == "sobol" else "Morris mu* of the peak torques (N m per unit of the input's probability scale; largest input per joint):", ""]
    for l in laws_:
        lines.append(f"- law {l}: " + "; ".join(driver_text(res, l, j) for j in range(1, 13)))
    fb = {l: float(np.mean([np.mean(t.column(c).to_numpy(zero_copy_only=False)) for c in t.column_names
                            if c.startswith("ik_fallback.")])) for l, t in res["tables"].items()}
    lines += ["", "IK fallback fraction (samples solved by the per-serve SLSQP): "
              + ", ".join(f"law {l}: {v:.3f}" for l, v in fb.items()), ""]
    return "\n".join(lines)


def driver_text(res, law, j) -> str:
    key = "ST" if res["method"] == "sobol" else "mu_star"
    names = res["problem"]["names"]
    vals = np.mean([res["indices"][law][f"tau_peak.{s}.theta{j}"][key] for s in batch.SERVES], axis=0)
    k = int(np.nanargmax(vals)) if np.any(np.isfinite(vals)) else 0
    return f"theta{j}: {names[k]} ({vals[k]:.2f})"


def indices_csv(res) -> str:
    rows = ["law,output,input," + ",".join(next(iter(next(iter(res["indices"].values())).values())).keys())]
    for law, d in res["indices"].items():
        for out, r in d.items():
            for i, name in enumerate(res["problem"]["names"]):
                rows.append(f"{law},{out},{name}," + ",".join(f"{float(r[k][i]):.6g}" for k in r))
    return "\n".join(rows) + "\n"


def write_study(res: dict, out, command: str | None = None) -> dict:
    """Write the study's set into ``out`` through :class:`servelib.io.Publisher` (one transaction)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from servelib import io, provenance
    from servelib.figures import robustness as fig

    prov = provenance.provenance(command)
    with io.Publisher(out, option="--out").open() as pub:
        tabs = [t.append_column("law", pa.array([law] * t.num_rows)) for law, t in res["tables"].items()]
        buf = _io.BytesIO()
        pq.write_table(pa.concat_tables(tabs), buf)
        io.atomic_write_bytes(pub.new / "samples.parquet", buf.getvalue())
        io.atomic_write_text(pub.new / "indices.csv", indices_csv(res))
        io.atomic_write_text(pub.new / "robustness.md", robustness_markdown(res, provenance.stamp(prov)))
        fig.sobol_indices(res, pub.new, prov)
        fig.torque_distributions(res, pub.new, prov)
        return pub.commit({"provenance": prov, "study": {"method": res["method"], "n": res["n"], "mode": res["mode"],
                                                         "laws": list(res["tables"])}})
