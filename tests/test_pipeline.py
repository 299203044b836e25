"""The pipeline's results.json object against independent recomputation from its own arrays:
finite differences of the forward kinematics along the sampled swing, a cubic fitted to the samples
and Pinocchio's rnea on it, the closed-form vacuum parabola, and the data files' inputs."""

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

from servelib import artifacts, pipeline, urdf
from servelib.dynamics import BodyParams
from servelib.errors import InputError
from servelib.kinematics import ChainModel, forward_kinematics
from servelib.params import load

SERVES = ("flat", "slice", "kick")
P = np.polynomial.polynomial


@pytest.fixture(scope="module", params=pipeline.MODES)
def results(request, pipeline_run):
    """results.json as the file holds it (through JSON, so only what the file carries is used)."""
    r = json.loads(json.dumps(pipeline.results_dict(pipeline_run(request.param)), allow_nan=False))
    assert r["mode"] == request.param
    return r


def _model(r):
    """The default chain with its hip at the height results.json reports."""
    m = ChainModel.from_data()
    return dataclasses.replace(m, r_hip_B=np.array([m.r_hip_B[0], m.r_hip_B[1], r["hip_height"]]))


def _arrays(r):
    return np.array(r["t"]), np.array(r["q"])


@pytest.mark.parametrize("serve", SERVES)
def test_samples_run_from_the_preparation_posture_to_the_impact_posture(results, serve):
    r = results["serves"][serve]
    t, q = _arrays(r)
    n = int(load("pipeline").number("sampling.samples", "1"))
    assert q.shape == (n, 12)
    # uniform samples on [0, T]: linspace rounding only (1e-15 s)
    np.testing.assert_allclose(t, np.linspace(0.0, r["T"], n), rtol=0, atol=1e-15)
    # q(0) = theta^I of data/trajectory.toml; q(T) = the IK posture (Table 1 column). Rounding of
    # deg <-> rad and of the cubic's sum (|q| <= 3 rad): 1e-12 deg.
    q_I = load("trajectory").array("preparation.q_initial", "deg", (12,))
    np.testing.assert_allclose(np.rad2deg(q[0]), q_I, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(q[-1]), r["q_final_deg"], rtol=0, atol=1e-12)


@pytest.mark.parametrize("serve", SERVES)
def test_ball_leaves_from_the_racket_head_along_the_face_normal(results, serve):
    r = results["serves"][serve]
    m = _model(r)
    _, q = _arrays(r)
    st = forward_kinematics(m, q[-1])
    # head at impact, court frame = body frame + server position: FK rounding (1e-13 m)
    np.testing.assert_allclose(st.r_head_W + m.server_position_C, r["impact_point"], rtol=0, atol=1e-12)
    # the reported normal_dot is the achieved face normal . target normal
    assert st.n_rkt_W @ np.array(r["face_normal"]) == pytest.approx(r["normal_dot"], abs=1e-15)
    assert r["normal_dot"] > load("paper").number("claims.normal_dot_min", "1")


@pytest.mark.parametrize("serve", SERVES)
def test_head_velocity_at_impact_is_the_racket_velocity_by_finite_differences(results, serve):
    """racket_velocity (the impact model's target) = d/dt of the FK head position at t = T,
    (a) by a 7-point one-sided difference on the 2 ms samples themselves, (b) by a central
    difference of FK along the cubic fitted to the samples (the swing law of Sec. 4.1)."""
    r = results["serves"][serve]
    m = _model(r)
    t, q = _arrays(r)
    v_target = np.array(r["racket_velocity"])
    head = forward_kinematics(m, q).r_head_W
    dt = t[1] - t[0]
    c7 = np.array([10, -72, 225, -400, 450, -360, 147]) / 60.0  # backward, O(dt^6)
    v7 = (c7[:, None] * head[-7:]).sum(0) / dt
    # truncation ~ dt^6 |r^(7)| / 7: measured 8e-6 .. 2e-5 m/s at |v| ~ 35 m/s; bound 1e-4 m/s
    assert np.linalg.norm(v7 - v_target) < 1e-4
    # the samples are a cubic in t to rounding (fit residual 3e-15 rad), so the fit is the swing
    C = P.polyfit(t, q, 3)
    assert np.abs(P.polyval(t, C).T - q).max() < 1e-12
    h = 1e-6  # s: truncation h^2 |r'''| ~ 1e-9, rounding eps |r| / h ~ 1e-9 m/s
    r2 = forward_kinematics(m, P.polyval(np.array([r["T"] - h, r["T"] + h]), C).T).r_head_W
    v_c = (r2[1] - r2[0]) / (2 * h)
    assert np.linalg.norm(v_c - v_target) < 1e-7
    # the reported KKT residual is |J qd(T) - v_target|, so it bounds the same difference
    assert r["kkt_residual"] < 1e-9


@pytest.mark.parametrize("serve", SERVES)
def test_torques_are_pinocchio_rnea_on_the_sampled_swing(results, serve, tmp_path):
    """tau = rnea(q, qd, qdd) with qd, qdd the derivatives of the cubic fitted to the samples, through
    the URDF export loaded by Pinocchio; tau = tau_in + tau_g; tau_g = Pinocchio's gravity torque."""
    r = results["serves"][serve]
    m = _model(r)
    t, q = _arrays(r)
    tau, tau_in, tau_g = (np.array(r[k]) for k in ("tau", "tau_in", "tau_g"))
    C = P.polyfit(t, q, 3)
    qd, qdd = P.polyval(t, P.polyder(C)).T, P.polyval(t, P.polyder(C, 2)).T
    body = BodyParams.from_data(m)
    pm = pin.buildModelFromXML(urdf.chain_to_urdf(m, body))
    mp = urdf.joint_mapping(m, body)
    pm.gravity.linear = np.array(mp["gravity"])
    pd = pm.createData()
    idx = np.array([pm.idx_qs[pm.getJointId(j["urdf_joint"])] for j in mp["joints"]])
    sign = np.array([j["sign"] for j in mp["joints"]], float)
    off = np.array([j["offset"] for j in mp["joints"]])
    ref, ref_g = np.empty_like(q), np.empty_like(q)
    x = np.empty((3, 12))
    for i in range(len(t)):
        x[:, idx] = sign * q[i] + off, sign * qd[i], sign * qdd[i]
        ref[i] = sign * pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        ref_g[i] = sign * pin.computeGeneralizedGravity(pm, pd, x[0])[idx]
    # measured 1.6e-15 (tau) and 8e-16 (tau_g) of the peak: the fit, the exact path and rnea differ
    # by rounding only; 1e-12 leaves room for other BLAS builds and still catches any modelling change
    peak = np.abs(ref).max()
    assert np.abs(tau - ref).max() <= 1e-12 * peak
    assert np.abs(tau_g - ref_g).max() <= 1e-12 * np.abs(ref_g).max()
    # the split adds up: rounding of one sum (measured 9e-17 of the peak)
    assert np.abs(tau - (tau_in + tau_g)).max() <= 1e-15 * peak
    # tau_peak summarises the same arrays
    np.testing.assert_array_equal([r["tau_peak"][f"theta{j}"] for j in range(1, 13)], np.abs(tau).max(0))


def test_paper_mode_ball_flies_the_vacuum_parabola_of_the_published_vector(results):
    """Paper mode launches the published vector (data/paper.toml) from the impact point in vacuum:
    the landing point is the closed-form parabola's."""
    if results["mode"] != "paper":
        pytest.skip("physics mode flies with drag and Magnus (tests/test_aero.py)")
    paper, g = load("paper"), load("ball").number("gravity.g", "m/s^2")
    for s in SERVES:
        x = results["serves"][s]
        assert x["launch_model"] == "vacuum"
        v = paper.array(f"serve.{s}.launch_velocity", "m/s", (3,))
        r0 = np.array(x["impact_point"])
        T = (v[2] + np.sqrt(v[2] ** 2 + 2 * g * r0[2])) / g
        # the integrator's landing event against the closed form: 1e-9 m in tests/test_aero.py
        np.testing.assert_allclose(x["landing_point"], [*(r0[:2] + v[:2] * T), 0.0], rtol=0, atol=1e-9)
        assert x["speed"] == pytest.approx(np.linalg.norm(v), rel=1e-12)  # 3-component norm rounding


def test_bad_mode_and_serves_name_the_input_and_the_choices():
    with pytest.raises(InputError, match=r"mode must be one of \('paper', 'physics'\), got 'fast'"):
        pipeline.run("fast")
    for bad in ((), ("lob",), ("flat", "smash")):
        with pytest.raises(InputError, match=r"serves must be a non-empty subset of \('flat', 'slice', 'kick'\)"):
            pipeline.run("paper", bad)
    with pytest.raises(InputError, match="mode must be one of"):
        artifacts.default_folders("fast")


@pytest.mark.parametrize("key,good,bad", [("head_path_samples", "100000", "100001"), ("head_path_samples", "2", "1"),
                                          ("samples", "3", "2")])
def test_sampling_ranges_in_the_data_file(data_copy, key, good, bad):
    import re

    from servelib.errors import DataFileError

    path = data_copy / "pipeline.toml"
    text = path.read_text()
    pat = re.compile(rf"(?m)^({key} = \{{ value = )\d+")
    assert pat.search(text)
    path.write_text(pat.sub(rf"\g<1>{good}", text))
    assert getattr(pipeline.PipelineConfig.from_data(), key) == int(good)
    path.write_text(pat.sub(rf"\g<1>{bad}", text))
    with pytest.raises(DataFileError, match=f"sampling.{key}"):
        pipeline.PipelineConfig.from_data()
