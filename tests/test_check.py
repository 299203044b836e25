"""`servelib check`: the committed set is reproduced within its stated tolerances under other
OpenBLAS kernels and BLAS thread counts (another machine, emulated), a changed input is caught and
named, and the comparison itself catches a moved number, a flipped status and a moved figure."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from servelib import check
from servelib.precision import Precision

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "paper"

# OpenBLAS kernels the suite emulates (those of them the CPU can run); benchmarks/bench_check.py
# runs every kernel of check.OPENBLAS_KERNELS.
KERNELS = ("Prescott", "Nehalem", "Haswell")


def _env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "SERVELIB_DATA"}
    return {**env, "PYTHONPATH": str(REPO), **extra}


def _start(args, env, report):
    return subprocess.Popen([sys.executable, "-m", "servelib.cli", "check", *args, "--report", str(report)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """`servelib check` of the committed set under each emulated machine, two processes at a time:
    paper mode under every kernel the CPU runs (one BLAS thread), both modes with two BLAS threads,
    and paper mode with data in which the lumped arm is 1e-3 longer. Returns {name: (rc, out, err, report)}."""
    tmp = tmp_path_factory.mktemp("check")
    jobs = [(f"kernel {k}", ["--mode", "paper"], _env(OPENBLAS_CORETYPE=k, OPENBLAS_NUM_THREADS="1"))
            for k in check.runnable_kernels(KERNELS)]
    jobs.append(("threads 2", ["--mode", "all"], _env(OPENBLAS_NUM_THREADS="2")))
    data = tmp / "data"
    shutil.copytree(REPO / "data", data)
    kin = data / "kinematics.toml"
    text = kin.read_text()
    old = 'distal_arm = { value = 0.57,'
    assert old in text
    kin.write_text(text.replace(old, 'distal_arm = { value = 0.57057,'))   # 0.57 m x (1 + 1e-3)
    jobs.append(("longer arm", ["--mode", "paper", "--against", str(PAPER)], _env(SERVELIB_DATA=str(data))))
    out, running = {}, []
    for name, args, env in jobs:
        report = tmp / name.replace(" ", "_")
        running.append((name, report, _start(args, env, report)))
        if len(running) == 2:
            n, r, p = running.pop(0)
            o, e = p.communicate()
            out[n] = (p.returncode, o, e, r)
    for n, r, p in running:
        o, e = p.communicate()
        out[n] = (p.returncode, o, e, r)
    return out


def test_check_passes_under_other_openblas_kernels_and_thread_counts(runs):
    """Every committed number agrees with its regeneration within its family's tolerance on every
    emulated machine (the property byte identity cannot give: the committed set is made on one)."""
    machines = [n for n in runs if n != "longer arm"]
    assert len(machines) >= 3
    for name in machines:
        rc, o, e, report = runs[name]
        assert rc == 0, f"{name}: servelib check failed:\n{o[-3000:]}\n{e[-2000:]}"
        js = json.loads((report / "check.json").read_text())
        assert js["ok"] and not [r for r in js["rows"] if r["verdict"] in ("differs", "missing")]
        n_rows = len(js["rows"])
        assert n_rows > 2000, (name, n_rows)   # every number of the set, not a sample
        assert "all" in o.splitlines()[-1] and "agree" in o.splitlines()[-1]


def test_both_modes_are_checked(runs):
    rc, o, e, report = runs["threads 2"]
    js = json.loads((report / "check.json").read_text())
    assert {r["mode"] for r in js["rows"]} == {"paper", "physics"}
    sources = {r["source"] for r in js["rows"]}
    assert {"results.json", "series.parquet", "table1.csv", "laws.csv", "claims.md", "plotted.json"} <= sources


def test_a_longer_arm_is_caught_and_named(runs):
    """With the lumped arm 1e-3 longer (a change the physics carries into the posture, the swing and
    the torques), the check fails, exit 1, naming what moved: the posture and the torques."""
    rc, o, e, report = runs["longer arm"]
    assert rc == 1, (o[-2000:], e[-2000:])
    js = json.loads((report / "check.json").read_text())
    bad = {r["quantity"] for r in js["rows"] if r["verdict"] == "differs"}
    assert any(q.startswith("serves.flat.q_final_deg") for q in bad), sorted(bad)[:20]
    assert any(".tau_peak" in q for q in bad), sorted(bad)[:20]
    assert any(q.startswith("table1.") for q in bad)
    assert "disagree" in o.splitlines()[-1]
    assert "serves.flat.q_final_deg" in o       # the table on stdout names them


# ------------------------------------------------------------------------------------------------
# The comparison itself, on copies of the committed set (no regeneration)
# ------------------------------------------------------------------------------------------------
@pytest.fixture()
def copy(tmp_path):
    dest = tmp_path / "set"
    shutil.copytree(PAPER, dest, ignore=shutil.ignore_patterns("physics", "laws", "robustness"))
    return dest


def _verdicts(rows):
    return {r.quantity: r.verdict for r in rows}


def test_an_identical_copy_agrees_everywhere(copy):
    rows = check.compare_sets(PAPER, copy, "paper")
    assert rows and all(r.verdict in ("agrees", "reported") for r in rows)
    assert all(r.difference in (None, 0.0) for r in rows)


def test_a_number_moved_beyond_its_tolerance_differs_and_within_it_agrees(copy):
    prec = Precision.from_data()
    r = json.loads((copy / "results.json").read_text())
    q = r["serves"]["flat"]["q_final_deg"]
    tol = prec.family("serves.flat.q_final_deg").tolerance(q[4])
    q[4] += 3 * tol
    q[5] += 0.3 * prec.family("serves.flat.q_final_deg").tolerance(q[5])
    (copy / "results.json").write_text(json.dumps(r))
    v = _verdicts(check.compare_sets(PAPER, copy, "paper"))
    assert v["serves.flat.q_final_deg[4]"] == "differs"
    assert v["serves.flat.q_final_deg[5]"] == "agrees"
    assert sum(x == "differs" for x in v.values()) == 1


def test_a_flipped_status_always_differs(copy):
    text = (copy / "claims.md").read_text()
    lines = text.splitlines()
    i = next(i for i, ln in enumerate(lines) if ln.startswith("| `") and "| reproduced |" in ln)
    lines[i] = lines[i].replace("| reproduced |", "| not reproduced |", 1)
    (copy / "claims.md").write_text("\n".join(lines) + "\n")
    bad = [r for r in check.compare_sets(PAPER, copy, "paper") if r.verdict == "differs"]
    assert len(bad) == 1 and bad[0].source == "claims.md" and bad[0].committed == "reproduced"
    assert bad[0].regenerated == "not reproduced"


def test_a_series_moved_beyond_its_tolerance_differs(copy):
    t = pq.read_table(copy / "series.parquet")
    col = t.column("tau_7").to_numpy(zero_copy_only=False).copy()
    prec = Precision.from_data()
    col[10] += 5 * prec.family("series.flat.tau").rel * abs(col).max()
    t = t.set_column(t.schema.get_field_index("tau_7"), "tau_7", pa.array(col))
    pq.write_table(t, copy / "series.parquet")
    bad = [r.quantity for r in check.compare_sets(PAPER, copy, "paper") if r.verdict == "differs"]
    assert bad and all(q.endswith(".tau_7") for q in bad)


def test_a_moved_plotted_point_differs(copy):
    p = json.loads((copy / "figures" / "plotted.json").read_text())
    fig = p["figures"]["torque7"]
    name = next(iter(fig["artists"]))
    ax = int(name.split(":", 1)[0])
    span = abs(fig["limits"][ax][1][1] - fig["limits"][ax][1][0])
    fig["artists"][name]["points"][0][1] += 0.01 * span   # 1 % of the y span: 25 pixels at 300 dpi
    (copy / "figures" / "plotted.json").write_text(json.dumps(p))
    bad = [r.quantity for r in check.compare_sets(PAPER, copy, "paper") if r.verdict == "differs"]
    assert bad == ["figure.torque7"]


def test_an_incomplete_set_is_bad_input(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "servelib.cli", "check", "--mode", "paper", "--against",
                           str(tmp_path), "--report", str(tmp_path / "r")], capture_output=True, text=True,
                          env=_env(), cwd=REPO)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "not a complete paper-mode set" in err[0] and "servelib reproduce" in err[0]
    assert not (tmp_path / "r").exists()
