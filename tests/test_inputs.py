"""Physically impossible inputs are refused with a servelib error that names the input and its
allowed range: data-file values (one table row per case, each a copy of data/ with one value
changed), malformed data files, API arguments of kinematics / dynamics / trajectory / IK, and
command-line arguments. (The aerodynamic, ball and court ranges are in tests/test_aero.py.)"""

from __future__ import annotations

import re

import numpy as np
import pytest

from servelib import dynamics, ik, kinematics, params, pipeline, trajectory
from servelib.errors import DataFileError, InputError


def _set_value(folder, stem: str, key: str, literal: str) -> None:
    """Replace the ``value`` of ``key`` (``table.sub.leaf``) in ``folder/<stem>.toml`` by ``literal``."""
    path = folder / f"{stem}.toml"
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    table, leaf = key.rsplit(".", 1)
    current = ""
    for i, ln in enumerate(lines):
        m = re.match(r"\s*\[([^\]]+)\]\s*$", ln)
        if m:
            current = m.group(1).strip()
            continue
        if current == table and re.match(rf"\s*{re.escape(leaf)}\s*=\s*\{{", ln):
            new, n = re.subn(r"value = (\[[^\]]*\]|\"[^\"]*\"|[^,]+),", f"value = {literal},", ln, count=1)
            assert n == 1, ln
            lines[i] = new
            path.write_text("".join(lines), encoding="utf-8")
            params._load_cached.cache_clear()
            return
    raise AssertionError(f"{key} not in {path.name}")


def _read_all():
    """Every reader this table covers, in the pipeline's order."""
    model = kinematics.ChainModel.from_data()
    dynamics.BodyParams.from_data(model)
    trajectory.TrajectoryParams.from_data()
    ik.IKParams.from_data()
    pipeline.PipelineConfig.from_data()


DATA_CASES = [
    # (file, key, new value, message pattern)
    ("kinematics", "lengths.torso", "0.0", r"kinematics.toml: key 'lengths.torso' = 0 m is outside the allowed range \(0.0, 2.0\] m"),
    ("kinematics", "lengths.racket", "-0.1", r"'lengths.racket' = -0.1 m is outside the allowed range \(0.0, 2.0\]"),
    ("kinematics", "lengths.distal_arm", "3.0", r"'lengths.distal_arm' = 3 m is outside the allowed range \(0.0, 2.0\]"),
    ("kinematics", "lengths.hip_height", "0.0", r"'lengths.hip_height' = 0 m is outside the allowed range \(0.0, 2.5\]"),
    ("kinematics", "frames.server_position", "1.0", r"'frames.server_position' must have shape \(3,\), got \(\)"),
    ("kinematics", "lengths.hand", "[0.1]", r"'lengths.hand' must be a number"),
    ("body", "subject.mass", "10.0", r"body.toml: key 'subject.mass' = 10 kg is outside the allowed range \[30.0, 200.0\]"),
    ("body", "subject.stature", "0.0", r"'subject.stature' = 0 m is outside the allowed range \[1.0, 2.5\]"),
    ("body", "de_leva.trunk.mass_fraction", "0.0", r"'de_leva.trunk.mass_fraction' = 0 1 is outside the allowed range \(0.0, 1.0\]"),
    ("body", "de_leva.hand.length", "0.0", r"'de_leva.hand.length' = 0 m is outside the allowed range \(0.0, 1.0\]"),
    ("body", "de_leva.forearm.radii", "[0.1, 0.1, 0.5]", r"'de_leva.forearm.radii' = \[0.1, 0.1, 0.5\] gives principal moments that are not those of a rigid body"),
    ("body", "de_leva.upper_arm.radii", "[0.0, 0.3, 0.3]", r"'de_leva.upper_arm.radii' .* not those of a rigid body"),
    ("body", "de_leva.head.radii", "[0.3, -0.1, 0.3]", r"'de_leva.head.radii' has values outside the allowed range \[0.0, 1.0\]"),
    ("body", "lumping.shoulder_girdle_mass", "0.0", r"'lumping.shoulder_girdle_mass' = 0 kg is outside the allowed range \(0.0, 5.0\]"),
    ("body", "lumping.shoulder_girdle_radius", "0.0", r"'lumping.shoulder_girdle_radius' = 0 m is outside the allowed range \(0.0, 0.2\]"),
    ("body", "racket.twistweight", "0.0", r"'racket.twistweight' = 0 kg m\^2 is outside the allowed range \(0.0, 0.01\]"),
    ("body", "racket.swingweight", "0.012", r"racket swingweight 0.012 kg m\^2 gives a centroidal .* not above the twistweight"),
    ("body", "racket.mass", "0.0", r"'racket.mass' = 0 kg is outside the allowed range \[0.2, 0.5\]"),
    ("body", "de_leva.trunk.com_fraction", "1.5", r"'de_leva.trunk.com_fraction' = 1.5 1 is outside the allowed range \[0.0, 1.0\]"),
    ("trajectory", "swing_time.sweep_n", "3.7", r"trajectory.toml: key 'swing_time.sweep_n' must be an integer, got 3.7"),
    ("trajectory", "swing_time.sweep_n", "41.0", r"'swing_time.sweep_n' must be an integer, got 41.0"),
    ("trajectory", "swing_time.sweep_n", "1", r"'swing_time.sweep_n' = 1 1 is outside the allowed range \[2, 10000\]"),
    ("trajectory", "swing_time.T_min", "0.9", r"swing_time.T_min \(0.9 s\) must be below swing_time.T_max"),
    ("trajectory", "swing_time.sweep_min", "0.9", r"swing_time.sweep_min \(0.9 s\) must be below swing_time.sweep_max"),
    ("trajectory", "swing_time.T_max", "-0.3", r"'swing_time.T_max' = -0.3 s is outside the allowed range \[0.01, 5.0\]"),
    ("trajectory", "physiology.joints.elbow_extension", "7", r"'physiology.joints.elbow_extension' must be a non-empty list of joint numbers 1..12, got 7"),
    ("trajectory", "physiology.joints.wrist_flexion", "[9.5, 10]", r"'physiology.joints.wrist_flexion' must be a list of integers"),
    ("trajectory", "physiology.joints.trunk_tilt", "[1, 13]", r"'physiology.joints.trunk_tilt' has values outside the allowed range \[1, 12\]"),
    ("literature", "fleisig2003.peak_speed.pooled.elbow_extension", "-1.0", r"'fleisig2003.peak_speed.pooled.elbow_extension' = -1 deg/s is outside"),
    ("trajectory", "preparation.q_initial", "10.0", r"'preparation.q_initial' must have shape \(12,\), got \(\)"),
    ("trajectory", "preparation.q_initial", "[0.0, 0.0]", r"'preparation.q_initial' must have shape \(12,\), got \(2,\)"),
    ("pipeline", "sampling.samples", "3.7", r"pipeline.toml: key 'sampling.samples' must be an integer, got 3.7"),
    ("pipeline", "sampling.samples", "2", r"'sampling.samples' = 2 1 is outside the allowed range \[3, 100000\]"),
    ("pipeline", "sampling.head_path_samples", "\"many\"", r"'sampling.head_path_samples' must be an integer, got 'many'"),
    ("pipeline", "sampling.snapshot_s", "0.5", r"'sampling.snapshot_s' must have shape \(6,\), got \(\)"),
    ("pipeline", "recipe.time_step", "0.0", r"'recipe.time_step' = 0 s is outside the allowed range \[1e-06, 0.05\]"),
    ("ik", "starts.count", "2.5", r"ik.toml: key 'starts.count' must be an integer, got 2.5"),
    ("ik", "starts.count", "0", r"'starts.count' = 0 1 is outside the allowed range \[1, 1000\]"),
    ("ik", "starts.seed", "-1", r"'starts.seed' = -1 1 is outside the allowed range \[0, 4294967295\]"),
    ("ik", "tolerance.slsqp_maxiter", "true", r"'tolerance.slsqp_maxiter' must be an integer, got True"),
    ("ik", "fixed.joints", "[11.0, 12.5]", r"'fixed.joints' must be a list of integers"),
    ("ik", "fixed.joints", "11", r"'fixed.joints' must be a list of integers, got 11"),
    ("ik", "hip.lower", "0.0", r"'hip.lower' = 0 m is outside the allowed range \(0.0, 3.0\]"),
]


@pytest.mark.parametrize("stem, key, literal, pattern", DATA_CASES,
                         ids=[f"{c[0]}:{c[1]}={c[2]}" for c in DATA_CASES])
def test_impossible_data_value_is_a_data_file_error(data_copy, stem, key, literal, pattern):
    _set_value(data_copy, stem, key, literal)
    with pytest.raises(DataFileError, match=pattern):
        _read_all()


def test_the_committed_data_pass_every_reader():
    params._load_cached.cache_clear()
    _read_all()  # the limit case of the table above: nothing raises


@pytest.mark.parametrize("content, pattern", [
    (b"[lengths]\ntorso = { value = 0.5\xff, unit = 'm' }\n", r"kinematics.toml: not UTF-8 text \(byte \d+"),
    (b"\xff\xfe[\x00l\x00", r"kinematics.toml: not UTF-8 text"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", r"kinematics.toml: (not UTF-8 text|malformed TOML)"),
    (b"\xef\xbb\xbf[lengths]\n", r"kinematics.toml: malformed TOML"),
    (b"[lengths\ntorso = 1\n", r"kinematics.toml: malformed TOML"),
    (b"", r"kinematics.toml: missing key"),
    (b"lengths = 3\n", r"kinematics.toml: key 'lengths' must be a table with value, unit, origin, source"),
], ids=["latin1-byte", "utf16", "binary", "bom", "broken-table", "empty", "scalar-table"])
def test_a_file_that_is_not_utf8_toml_is_a_data_file_error(data_copy, content, pattern):
    (data_copy / "kinematics.toml").write_bytes(content)
    params._load_cached.cache_clear()
    with pytest.raises(DataFileError, match=pattern):
        kinematics.ChainModel.from_data()


def test_a_folder_in_place_of_a_data_file(data_copy):
    (data_copy / "pipeline.toml").unlink()
    (data_copy / "pipeline.toml").mkdir()
    with pytest.raises(DataFileError, match=r"pipeline.toml: not a file"):
        pipeline.PipelineConfig.from_data()
    with pytest.raises(DataFileError, match=r"pipeline.toml: cannot read the data file"):
        params.read_data_file(data_copy / "pipeline.toml")


# ---------------------------------------------------------------------------------------------
# API inputs


@pytest.fixture(scope="module")
def world():
    params._load_cached.cache_clear()
    m = kinematics.ChainModel.from_data()
    tp = trajectory.TrajectoryParams.from_data()
    return {"m": m, "b": dynamics.BodyParams.from_data(m), "tp": tp, "ik": ik.IKParams.from_data(),
            "qF": np.array(tp.q_initial) + np.r_[np.full(10, 0.1), 0.0, 0.0], "v": np.array([0.0, 30.0, 5.0])}


API_CASES = [
    ("forward_kinematics q (11,)", lambda w: kinematics.forward_kinematics(w["m"], np.zeros(11)),
     r"q must have shape \(\.\.\., 12\) \(joint angles in rad\), got \(11,\)"),
    ("forward_kinematics q nan", lambda w: kinematics.forward_kinematics(w["m"], np.full(12, np.nan)), r"q must be finite"),
    ("forward_kinematics q text", lambda w: kinematics.forward_kinematics(w["m"], "abc"), r"q must be numeric, got 'abc'"),
    ("inverse_dynamics shapes", lambda w: dynamics.inverse_dynamics(w["m"], w["b"], np.zeros((5, 12)), np.zeros((4, 12)),
                                                                     np.zeros((5, 12))),
     r"q, qd and qdd must have the same shape, got \(5, 12\), \(4, 12\), \(5, 12\)"),
    ("inverse_dynamics qd inf", lambda w: dynamics.inverse_dynamics(w["m"], w["b"], np.zeros(12), np.full(12, np.inf),
                                                                     np.zeros(12)), r"qd must be finite"),
    ("BodyParams negative masses", lambda w: dynamics.BodyParams(
        masses=-np.ones(5), com_local=w["b"].com_local, inertia_local=w["b"].inertia_local, g=w["b"].g, subject="x"),
     r"masses must be > 0 kg"),
    ("BodyParams triangle inequality", lambda w: dynamics.BodyParams(
        masses=w["b"].masses, com_local=w["b"].com_local, inertia_local=np.array([np.diag([1.0, 1.0, 3.0])] * 5),
        g=w["b"].g, subject="x"), r"inertia_local\[0\] must be .* triangle inequality"),
    ("paper recipe h < 0", lambda w: dynamics.inverse_dynamics_paper(
        w["m"], w["b"], lambda t: np.zeros((np.size(t), 12)), np.linspace(0, 0.3, 5), h=-1.0),
     r"h = -1 s is outside the allowed range \(0.0, 0.03\] s"),
    ("plan_swing T < 0", lambda w: trajectory.plan_swing(w["m"], w["tp"].q_initial, w["qF"], w["v"], -0.3, w["tp"]),
     r"T = -0.3 s is outside the allowed range \(0.0"),
    ("plan_swing T = 0", lambda w: trajectory.plan_swing(w["m"], w["tp"].q_initial, w["qF"], w["v"], 0.0, w["tp"]),
     r"T = 0 s is outside the allowed range \(0.0"),
    ("plan_swing v (2,)", lambda w: trajectory.plan_swing(w["m"], w["tp"].q_initial, w["qF"], w["v"][:2], 0.3, w["tp"]),
     r"v_target must have shape \(3,\)"),
    ("plan_swing q_final nan", lambda w: trajectory.plan_swing(w["m"], w["tp"].q_initial, np.full(12, np.nan), w["v"],
                                                               0.3, w["tp"]), r"q_final must be finite"),
    ("plan_swing grip moved", lambda w: trajectory.plan_swing(w["m"], w["tp"].q_initial, np.zeros(12), w["v"], 0.3,
                                                              w["tp"]),
     r"q_final must equal q_initial on the frozen \(grip\) joints"),
    ("solve_kkt T < 0", lambda w: trajectory.solve_kkt(np.zeros((3, 12)), np.zeros(12), np.zeros(3), -1.0),
     r"T = -1 s is outside the allowed range \(0.0, inf\] s"),
    ("solve_kkt J (2, 12)", lambda w: trajectory.solve_kkt(np.zeros((2, 12)), np.zeros(12), np.zeros(3), 0.3),
     r"J must have shape \(3, 12\), got \(2, 12\)"),
    ("TrajectoryParams T_min < 0", lambda w: trajectory.TrajectoryParams.from_data(T_min=-1.0),
     r"T_min = -1 s is outside the allowed range \(0.0, inf\] s"),
    ("IK target (2,)", lambda w: ik.solve_impact_posture(w["m"], np.zeros(2), np.array([0, 0, 1.0]), w["ik"]),
     r"r_head_target_B must have shape \(3,\), got \(2,\)"),
    ("IK normal zero", lambda w: ik.solve_impact_posture(w["m"], np.array([0.3, 0.5, 2.5]), np.zeros(3), w["ik"]),
     r"n_target_W must be a unit vector .* got norm 0"),
    ("IK hip < 0", lambda w: ik.model_at_hip(w["m"], -1.0), r"hip_height = -1 m is outside the allowed range"),
    ("IK hip nan", lambda w: ik.model_at_hip(w["m"], float("nan")), r"hip_height must be finite"),
    ("IKParams no start", lambda w: ik.IKParams.from_data(n_starts=0), r"n_starts must be an integer >= 1, got 0"),
]


@pytest.mark.parametrize("name, call, pattern", API_CASES, ids=[c[0] for c in API_CASES])
def test_impossible_api_input_is_an_input_error(world, name, call, pattern):
    with pytest.raises(InputError, match=pattern):
        call(world)


# ---------------------------------------------------------------------------------------------
# command-line arguments (in-process: the parser and the checks before any stage)


CLI_CASES = [
    (["reproduce", "--mode", "bogus"], r"argument --mode: invalid choice: 'bogus'"),
    (["reproduce", "--serve", "lob"], r"argument --serve: invalid choice: 'lob'"),
    (["reproduce", "--out", ""], r"argument --out: must be a folder name, got an empty string"),
    (["reproduce", "--recordings", ""], r"argument --recordings: must be a folder name"),
    (["reproduce", "--out", "a\0b"], r"argument --out: must not contain a NUL"),
    (["reproduce", "--frobnicate"], r"unrecognized arguments: --frobnicate"),
    (["reproduce", "--out", "x", "--recordings", "x"], r"--out and --recordings must be different folders"),
    (["model"], r"one of the arguments --urdf --mjcf is required"),
    ([], r"the following arguments are required: command"),
]


@pytest.mark.parametrize("argv, pattern", CLI_CASES, ids=[" ".join(c[0]) or "none" for c in CLI_CASES])
def test_bad_command_line_is_exit_2_with_one_line(tmp_path, monkeypatch, capsys, argv, pattern):
    from servelib import cli

    monkeypatch.chdir(tmp_path)
    try:
        status = cli.main(argv)
    except SystemExit as exc:
        status = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and re.search(pattern, err[0]), err
    assert list(tmp_path.iterdir()) == []

