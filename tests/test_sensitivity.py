"""servelib.sensitivity: the Sobol' machinery on the Ishigami function (analytic indices), Dask =
serial bit for bit, resuming from the chunk cache, bad input, and the committed default study."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from servelib import io, provenance, sensitivity as sa
from servelib.errors import InputError

ROOT = Path(__file__).resolve().parent.parent


def ishigami(X, a=7.0, b=0.1):
    return np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])


def ishigami_indices(a=7.0, b=0.1):
    """Analytic first and total indices (Ishigami & Homma 1990; Sobol' & Levitan 1999)."""
    pi = math.pi
    V1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    V2 = a**2 / 8
    V13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    V = V1 + V2 + V13
    return np.array([V1, V2, 0.0]) / V, np.array([V1 + V13, V2, V13]) / V


def test_ishigami_sobol_indices():
    dists = [sa.Distribution(f"x{i}", "uniform", (-math.pi, math.pi), "1", ("paper",), "test") for i in range(3)]
    prob = sa.problem(dists)
    U = sa.sample_unit("sobol", prob, 4096, seed=1)
    r = sa.analyze("sobol", prob, U, ishigami(sa.transform(U, dists)), seed=1)
    S1, ST = ishigami_indices()
    assert np.max(np.abs(r["S1"] - S1)) < 0.05, r["S1"]
    assert np.max(np.abs(r["ST"] - ST)) < 0.05, r["ST"]
    # Morris screening ranks x1, x2 above x3... and x3 above nothing: mu* of x3 > 0 but sigma large
    Um = sa.sample_unit("morris", prob, 200, seed=1)
    m = sa.analyze("morris", prob, Um, ishigami(sa.transform(Um, dists)), seed=1)
    assert m["mu_star"][1] > m["mu_star"][2] and m["sigma"][2] > 0


def test_distributions_transform():
    d = sa.Distribution("x", "truncnormal", (1.0, 0.1, 0.7, 1.3), "1", ("paper",), "t")
    v = d.ppf(np.linspace(0.001, 0.999, 999))
    assert v.min() >= 0.7 and v.max() <= 1.3 and abs(np.median(v) - 1.0) < 1e-3
    n = sa.Distribution("x", "normal", (2.0, 0.5), "1", ("paper",), "t")
    assert abs(n.ppf(0.8413447460685429) - 2.5) < 1e-9
    lo, hi = sa.wilson(8, 10)
    assert abs(lo - 0.4902) < 1e-3 and abs(hi - 0.9433) < 1e-3  # Wilson 1927, z = 1.96


def _small_inputs(n=20):
    d = sa.load_distributions("paper")
    U = sa.sample_unit("sobol", sa.problem(d), 2, seed=7)[:n]
    return sa.to_inputs(U, d, "paper")


def test_dask_equals_serial_and_resume(tmp_path, monkeypatch):
    X = _small_inputs()
    serial = sa.run_chunks("paper", "paper", X, chunk=5, cache=None)
    client, cluster = sa.connect(None, 2)
    try:
        st = sa.RunStats()
        dask = sa.run_chunks("paper", "paper", X, chunk=5, cache=tmp_path / "c", client=client, stats=st)
    finally:
        client.close()
        cluster.close()
    assert st.computed == 4 and st.cached == 0
    assert dask.equals(serial)  # bit for bit, column by column
    # a run stopped after two chunks, then resumed: only the other two are computed
    cache = tmp_path / "r"
    real = sa.evaluate_chunk
    calls = []

    def dying(*a):
        if len(calls) == 2:
            raise KeyboardInterrupt  # the run is killed while computing its third chunk
        calls.append(1)
        return real(*a)

    monkeypatch.setattr(sa, "evaluate_chunk", dying)
    with pytest.raises(KeyboardInterrupt):
        sa.run_chunks("paper", "paper", X, chunk=5, cache=cache)
    assert len(list(cache.glob("*.parquet"))) == 2
    monkeypatch.setattr(sa, "evaluate_chunk", real)
    st = sa.RunStats()
    resumed = sa.run_chunks("paper", "paper", X, chunk=5, cache=cache, stats=st)
    assert (st.cached, st.computed) == (2, 2)
    assert resumed.equals(serial)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "servelib.cli", "sensitivity", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


BAD_FILES = {
    "unknown distribution": ('dist = { value = "uniform"', 'dist = { value = "lognormal"', "lognormal"),
    "negative spread": ("[2.78, 0.08, 2.60, 2.95]", "[2.78, -0.08, 2.60, 2.95]", "spread"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_distribution_file_exit_2(tmp_path, case):
    old, new, word = BAD_FILES[case]
    text = (ROOT / "data" / "uncertainty.toml").read_text()
    assert old in text
    f = tmp_path / "u.toml"
    f.write_text(text.replace(old, new, 1))
    out = tmp_path / "out"
    r = _cli("--n", "2", "--mode", "physics", "--out", str(out), "--inputs", str(f), cwd=tmp_path)
    assert r.returncode == 2 and word in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()


@pytest.mark.parametrize("args,word", [(("--n", "6"), "power of two"),
                                       (("--n", "2", "--scheduler", "tcp://127.0.0.1:9"), "unreachable")])
def test_bad_arguments_exit_2(tmp_path, args, word):
    out = tmp_path / "out"
    r = _cli(*args, "--mode", "paper", "--out", str(out), "--cache", str(tmp_path / "c"), cwd=tmp_path)
    assert r.returncode == 2 and word in r.stderr, r.stderr
    assert not out.exists()


def test_committed_study_is_current():
    """paper/robustness (written by `servelib sensitivity --mode physics --out paper/robustness`) is
    stamped with the data it was computed from: it must be the current data."""
    m = io.read_manifest(ROOT / "paper" / "robustness")
    if m is None:
        pytest.skip("paper/robustness not generated in this checkout (see README, Robustness)")
    assert m["set"]["provenance"]["data"]["sha256"] == provenance.data_identity()["sha256"]
    t = pq.read_table(ROOT / "paper" / "robustness" / "samples.parquet")
    assert t.num_rows > 0


def test_a_study_larger_than_memory_is_refused_with_an_n_that_fits(monkeypatch):
    # The refusal names the memory needed and the largest power of two that fits; that n passes the
    # same check, and twice it does not.
    import re

    laws = ("paper", "min_jerk")
    d = len(sa.load_distributions("physics"))
    per = sa.bytes_per_sample("physics", laws, d)
    rows = sa.sample_count("sobol", 1, d)
    assert rows == d + 2  # Saltelli without second order: n (d + 2)
    available = 5000 * rows * per  # room for n = 5000, so 4096 is the largest power of two
    with pytest.raises(InputError) as exc:
        sa.check_memory("sobol", 2**14, "physics", laws, d, available=available)
    msg = str(exc.value)
    assert "--n 16384" in msg and "GB" in msg
    fits = int(re.search(r"largest --n that fits is (\d+)", msg).group(1))
    assert fits == 4096
    assert sa.check_memory("sobol", fits, "physics", laws, d, available=available) == fits
    with pytest.raises(InputError):
        sa.check_memory("sobol", 2 * fits, "physics", laws, d, available=available)


def test_the_command_refuses_a_study_larger_than_memory_before_writing(tmp_path, monkeypatch, capsys):
    from servelib import cli

    monkeypatch.setattr(sa, "available_memory", lambda: 10_000_000)
    out = tmp_path / "out"
    status = cli.main(["sensitivity", "--n", str(2**16), "--mode", "paper", "--out", str(out),
                       "--cache", str(tmp_path / "c")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and "memory available" in err[0] and "--n" in err[0], err
    assert not out.exists() and not (tmp_path / "c").exists()


def test_a_corrupted_cached_chunk_is_computed_again(tmp_path):
    # A same-size corruption of a cached chunk is found by its digest; the chunk is recomputed and
    # the result equals the uncorrupted run.
    X = sa.to_inputs(sa.sample_unit("sobol", sa.problem(sa.load_distributions("paper")), 2, 0),
                     sa.load_distributions("paper"), "paper")
    X = {k: v[:5] for k, v in X.items()}
    cache = tmp_path / "c"
    first = sa.run_chunks("paper", "paper", X, chunk=5, cache=cache)
    (f,) = cache.glob("*.parquet")
    data = bytearray(f.read_bytes())
    i = len(data) // 2
    data[i] ^= 0xFF
    f.write_bytes(bytes(data))
    st = sa.RunStats()
    again = sa.run_chunks("paper", "paper", X, chunk=5, cache=cache, stats=st)
    assert (st.computed, st.cached) == (1, 0)
    assert again.equals(first)
    st = sa.RunStats()
    sa.run_chunks("paper", "paper", X, chunk=5, cache=cache, stats=st)
    assert (st.computed, st.cached) == (0, 1)  # the replaced entry is read back


def test_the_chunk_key_changes_with_every_input_of_the_record(tmp_path, monkeypatch):
    # Each thing a chunk's table depends on, changed in turn, gives another cache key: every input
    # (one sample's value), the mode, the law, the data, the code and a package version.
    import shutil

    from servelib import batch

    X = {k: np.full(3, float(v)) for k, v in batch.nominal_inputs().items()}
    base = sa.chunk_key("paper", "paper", X)
    keys = {base}
    for k in batch.INPUTS:
        Y = {n: v.copy() for n, v in X.items()}
        Y[k][1] = np.nextafter(Y[k][1], np.inf)  # the smallest change of one sample's value
        keys.add(sa.chunk_key("paper", "paper", Y))
    keys.add(sa.chunk_key("physics", "paper", X))
    keys.add(sa.chunk_key("paper", "min_jerk", X))
    keys.add(sa.chunk_key("paper", "paper", {n: v[:2] for n, v in X.items()}))
    assert len(keys) == 1 + len(batch.INPUTS) + 3
    with pytest.raises(InputError, match="unknown"):
        sa.chunk_key("paper", "paper", {**X, "extra": X["e_A"]})
    data = tmp_path / "data"
    shutil.copytree(ROOT / "data", data)
    f = data / "ball.toml"
    f.write_text(f.read_text() + "\n# edited\n")
    monkeypatch.setenv("SERVELIB_DATA", str(data))
    assert sa.chunk_key("paper", "paper", X) not in keys
    monkeypatch.delenv("SERVELIB_DATA")
    assert sa.chunk_key("paper", "paper", X) == base
    monkeypatch.setattr(provenance, "code_digest", lambda: "another code")
    assert sa.chunk_key("paper", "paper", X) not in keys
    monkeypatch.undo()
    real = provenance.package_versions
    monkeypatch.setattr(provenance, "package_versions", lambda *a: {**real(*a), "numpy": "0.0"})
    assert sa.chunk_key("paper", "paper", X) not in keys
