"""`servelib reproduce` end to end: every artifact paper/README.md lists, determinism, CLI errors."""

import filecmp
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from servelib.io import verify_set

REPO = Path(__file__).resolve().parent.parent


def _listed_artifacts() -> list[str]:
    """Files named in paper/README.md's tables: `figures/<label>.{pdf,png}`, `tables/...`, etc."""
    text = (REPO / "paper" / "README.md").read_text()
    names = set()
    for m in re.finditer(r"`((?:figures|tables)/[A-Za-z0-9_]+)\.\{([a-z,]+)\}`", text):
        names.update(f"{m.group(1)}.{ext}" for ext in m.group(2).split(","))
    for m in re.finditer(r"^\| `([a-z_]+\.(?:json|md))` \|", text, re.M):
        names.add(m.group(1))
    for m in re.finditer(r"`(ballFlight|impactPostures|TSweep)`", text):
        names.update({f"figures/{m.group(1)}.pdf", f"figures/{m.group(1)}.png"})
    return sorted(names)


def _reproduce(tmp: Path, *args) -> subprocess.CompletedProcess:
    # relative folders, so that the recorded command line is the same in both runs
    return subprocess.run([sys.executable, "-m", "servelib.cli", "reproduce", "--out", "paper",
                           "--recordings", "rec", *args], capture_output=True, text=True, cwd=tmp)


def _tracked_copy(dest: Path) -> Path:
    """The repository's tracked files as they are in the working tree (``git ls-files``), copied
    to ``dest`` and committed there: a clean clone of what is checked in (or about to be)."""
    names = subprocess.run(["git", "-C", str(REPO), "ls-files", "-z"], capture_output=True, check=True).stdout
    for name in names.decode().split("\0"):
        if name and (REPO / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dest / name)
    git = ["git", "-C", str(dest), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-qm", "tracked files"], check=True)
    return dest


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """Three `servelib reproduce` processes, two at a time: in a copy of the tracked files, both
    modes with the default folders (started from a subfolder, so the defaults must resolve from
    the checkout's root); and one paper-mode run of this checkout into a temporary folder. Returns
    (copy, temporary folder); the copy's paper/ is the first run's."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs git and a git checkout")
    clone = _tracked_copy(tmp_path_factory.mktemp("clone"))
    b = tmp_path_factory.mktemp("run_b")
    env = {**os.environ, "PYTHONPATH": str(clone)}
    env.pop("SERVELIB_DATA", None)
    runs = [([sys.executable, "-m", "servelib.cli", "reproduce"], clone / "tests", env),
            ([sys.executable, "-m", "servelib.cli", "reproduce", "--mode", "physics"], clone / "tests", env),
            ([sys.executable, "-m", "servelib.cli", "reproduce", "--out", "paper", "--recordings", "rec"], b,
             {**env, "PYTHONPATH": str(REPO)})]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd, env=e)
             for cmd, cwd, e in runs[:2]]
    _, err = procs[0].communicate()
    assert procs[0].returncode == 0, err
    procs.append(subprocess.Popen(runs[2][0], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  cwd=runs[2][1], env=runs[2][2]))
    for p in procs[1:]:
        _, err = p.communicate()
        assert p.returncode == 0, err
    return clone, b


def test_reproduce_on_a_clean_clone_agrees_with_the_committed_set(two_runs):
    """`servelib reproduce` (both modes, default folders) in a clean copy regenerates the committed
    set within every stated tolerance (`servelib check`'s comparison: every number of results.json,
    series.parquet, Table 1, the laws table, the ledger's statuses and the figures' plotted data);
    a change to code or data that moves a result beyond its tolerance ships with the regenerated
    paper/. Where every content file came out byte for byte (the ordinary case), the environment
    record is kept too, so `git status` is clean."""
    from servelib import check

    clone, _ = two_runs
    assert not (clone / "tests" / "paper").exists()  # the defaults are the checkout's, not the folder's
    for mode, sub in (("paper", "paper"), ("physics", "paper/physics")):
        rows = check.compare_sets(REPO / sub, clone / sub, mode)
        bad = [(r.quantity, r.committed, r.regenerated, r.tolerance) for r in rows if r.verdict in ("differs", "missing")]
        assert not bad, f"{mode}: regenerate paper/ (servelib reproduce) and commit it: {bad[:10]}"
    st = subprocess.run(["git", "-C", str(clone), "status", "--porcelain", "--untracked-files=all"],
                        capture_output=True, text=True, check=True).stdout.splitlines()
    changed = {ln[3:] for ln in st}
    for sub, others in (("paper", ("paper/physics/", "paper/robustness/", "paper/laws/")), ("paper/physics", ())):
        content = {n for n in changed if n.startswith(sub + "/") and not n.startswith(others)
                   and Path(n).name not in ("MANIFEST.json", "ENVIRONMENT.json")}
        if not content:
            assert f"{sub}/ENVIRONMENT.json" not in changed, "an unchanged set keeps the environment that made it"
    for d in ("paper", "paper/physics", "recordings", "recordings/physics"):
        assert verify_set(clone / d).complete, d


def test_every_listed_artifact_exists_and_is_not_empty(two_runs):
    _, a = two_runs
    listed = _listed_artifacts()
    # the paper's figure labels and Table 1 must be among them
    for label in ("BodyFigure1", "flatServe3D", "sliceServe3D", "kickServe3D", "Angle7To10",
                  "torque7", "torque8", "torque9", "torque10"):
        assert f"figures/{label}.pdf" in listed and f"figures/{label}.png" in listed
    assert {"tables/table1.tex", "tables/table1.csv", "tables/table1.md", "results.json", "claims.md"} <= set(listed)
    missing = [n for n in listed if not (a / "paper" / n).is_file() or (a / "paper" / n).stat().st_size == 0]
    assert not missing
    for rrd in ("serve_flat.rrd", "serve_slice.rrd", "serve_kick.rrd", "serve_all.rrd"):
        assert (a / "rec" / rrd).stat().st_size > 0
    # nothing staged is left behind
    assert not list(a.glob(".servelib-stage-*"))


def test_two_runs_give_identical_bytes(two_runs):
    """Two runs of the same code and data (one in the copy, one here) write the same bytes in
    every artifact: figures (PDF and PNG), tables, claims, results.json and the manifest."""
    a, b = two_runs
    names = json.loads((b / "paper" / "MANIFEST.json").read_text())["files"]
    assert len(names) >= 25
    for n in [*names, "MANIFEST.json"]:
        assert filecmp.cmp(a / "paper" / n, b / "paper" / n, shallow=False), n
    prov = json.loads((b / "paper" / "results.json").read_text())["provenance"]
    assert set(prov) == {"inputs_sha256", "code_sha256", "data", "command", "environment"}
    assert prov["data"]["source"] == "repository" and prov["data"]["committed"] is True
    assert prov["command"] == "servelib reproduce --mode paper --serve all"
    # the machine goes to one record, not into the content files
    env = json.loads((b / "paper" / prov["environment"]).read_text())
    assert env["inputs_sha256"] == prov["inputs_sha256"] and "numpy" in env["packages"] and env["python"]
    assert env["blas"] and all("kernel" in x and "threads" in x for x in env["blas"])
    assert str(REPO) not in (b / "paper" / "results.json").read_text()  # no absolute paths


def test_results_say_their_mode_and_hold_the_schema(two_runs):
    _, a = two_runs
    from servelib import resultset

    r = resultset.load_results(a / "paper")
    assert r["mode"] == "paper"
    assert (a / "paper" / "results.json").stat().st_size < 300_000   # the scalars a reader looks up
    flat = r["serves"]["flat"]
    for key in ("spin", "speed", "aim_point", "impact_point", "launch_velocity", "landing_point", "net_clearance",
                "racket_velocity", "face_normal", "q_final_deg", "T", "kkt_residual", "solver_agreement",
                "tau_peak", "t", "q", "tau", "tau_in", "tau_g"):
        assert key in flat, key
    assert set(flat["launch_velocity"]) == {"paper", "physics", "physics_mode"}
    # Table 1 states its mode
    assert "paper mode" in (a / "paper" / "tables" / "table1.md").read_text()


@pytest.mark.parametrize("args, word", [(["--mode", "bogus"], "--mode"), (["--serve", "lob"], "--serve"),
                                        (["--frobnicate"], "unrecognized")])
def test_bad_arguments_exit_2_with_one_line(tmp_path, args, word):
    p = _reproduce(tmp_path, *args)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and word in lines[0]
    assert not (tmp_path / "paper").exists() and not (tmp_path / "rec").exists()


def test_failing_stage_leaves_no_partial_artifact(tmp_path):
    """A malformed data file makes a stage fail: exit 2, one line, nothing written."""
    import shutil

    data = tmp_path / "data"
    shutil.copytree(REPO / "data", data)
    (data / "trajectory.toml").write_text((data / "trajectory.toml").read_text().replace(
        'unit = "deg", origin = "assumption"', 'unit = "rad", origin = "assumption"', 1))
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "reproduce", "--out", str(tmp_path / "paper"),
                        "--recordings", str(tmp_path / "rec")], capture_output=True, text=True, cwd=tmp_path,
                       env={**__import__("os").environ, "SERVELIB_DATA": str(data)})
    assert p.returncode == 2, p.stderr
    err = [ln for ln in p.stderr.splitlines() if ln.startswith("servelib: error")]
    assert len(err) == 1 and "trajectory.toml" in err[0]
    assert not (tmp_path / "paper").exists() and not (tmp_path / "rec").exists()
    assert not list(tmp_path.glob(".servelib-stage-*"))


def test_recorded_ball_leaves_from_the_recorded_racket_head(two_runs):
    """In serve_all.rrd (court frame) the impact marker sits at results.json's impact point (the
    racket head at impact), and the ball at contact one ball radius from it along the face normal:
    the ball and the body are drawn in one frame."""
    from rerun.chunk import RrdReader

    from servelib.aero.coefficients import BallParams

    _, a = two_runs
    r = json.loads((a / "paper" / "results.json").read_text())
    store = RrdReader(a / "rec" / "serve_all.rrd").store()

    def series(entity, component):
        rows = []
        for ch in store.stream().filter(content=entity, is_static=False, components=component).to_chunks():
            if ch.entity_path == entity:
                b = ch.to_record_batch()
                rows += zip(b.column("sample").to_numpy(), b.column(component).to_pylist())
        return [v for _, v in sorted(rows, key=lambda x: x[0])]

    R = BallParams.from_data().radius
    for s in ("flat", "slice", "kick"):
        ball = np.array(series(f"/world/{s}/ball", "Points3D:positions")[0][0])
        head = np.array(series(f"/world/{s}/events/impact", "Points3D:positions")[-1][0])
        p, n = np.array(r["serves"][s]["impact_point"]), np.array(r["serves"][s]["face_normal"])
        # rerun stores float32 positions: 1e-5 m at ~20 m from the origin
        np.testing.assert_allclose(head, p, rtol=0, atol=1e-5)
        assert np.linalg.norm(ball - p) == pytest.approx(R, abs=1e-5)
        assert abs((ball - p) @ n) / R > np.cos(np.deg2rad(2.0))  # along the (target) face normal


def test_provenance_is_a_digest_of_code_and_data(data_copy):
    """One byte of a data file changes the data and inputs digests, not the code digest; a
    SERVELIB_DATA folder is recorded as such, without its path."""
    import hashlib

    from servelib.provenance import provenance

    a = provenance("servelib reproduce")
    assert a["data"]["source"] == "SERVELIB_DATA" and a["data"]["committed"] is False
    assert str(data_copy) not in json.dumps(a)
    p = data_copy / "court.toml"
    p.write_bytes(p.read_bytes() + b"\n")
    b = provenance("servelib reproduce")
    assert b["code_sha256"] == a["code_sha256"]
    assert b["data"]["sha256"] != a["data"]["sha256"] and b["inputs_sha256"] != a["inputs_sha256"]
    # the inputs digest is SHA-256 over the two digests (recomputed here with hashlib)
    want = hashlib.sha256(f"code {b['code_sha256']}\ndata {b['data']['sha256']}\n".encode()).hexdigest()
    assert b["inputs_sha256"] == want
    # the data digest of one file, recomputed from the file's bytes
    from servelib.provenance import tree_digest

    one = data_copy / "one"
    one.mkdir()
    (one / "x.toml").write_bytes(b"a = 1\n")
    h = hashlib.sha256(b"x.toml\x006\x00a = 1\n").hexdigest()
    assert tree_digest(one, "*.toml") == (h, ["x.toml"])


def test_paper_mode_does_not_need_the_physics_solve(monkeypatch):
    """If the physics-mode launches fail (a solver that does not converge), the paper-mode run
    still completes, and results.json says the side-by-side physics launch is not available."""
    from servelib import aero, pipeline
    from servelib.errors import SolverError

    real = aero.serve_launches

    def launches(mode, serves=aero.SERVES, *a, **k):
        if mode == "physics":
            raise SolverError("shooting for the physics launch did not converge (test)")
        return real(mode, serves, *a, **k)

    monkeypatch.setattr(aero, "serve_launches", launches)
    res = pipeline.run("paper", ("flat",))
    out = pipeline.results_dict(res)
    assert res.launches["physics"] is None
    assert out["not_available"] == {"physics_mode_launches": "shooting for the physics launch did not converge (test)"}
    assert out["serves"]["flat"]["launch_velocity"]["physics_mode"] is None
    # the paper side is what it always is: the published vector (data/paper.toml) as launched
    from servelib.params import load

    v = load("paper").array("serve.flat.launch_velocity", "m/s", (3,))
    np.testing.assert_allclose(out["serves"]["flat"]["launch_velocity"]["paper"], v, atol=5e-3)
    with pytest.raises(SolverError):
        pipeline.run("physics", ("flat",))  # the physics mode itself does need it
