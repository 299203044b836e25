"""The MJCF export: MuJoCo 4 loads it, and mj_inverse on each serve's swing gives servelib's torques.

Also the hip placement of the exporters (``--serve``, ``--mode``), for MJCF and URDF alike.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from servelib import dynamics as dy
from servelib import kinematics as kin
from servelib import engines, mjcf, pipeline, urdf
from servelib.errors import InputError

mujoco = pytest.importorskip("mujoco", reason="MuJoCo (dev extra mujoco==4.0.*) is not installed")


@pytest.fixture(scope="module", params=pipeline.MODES)
def run(request, pipeline_run):
    return pipeline_run(request.param)


def _load(model, body):
    M = mujoco.MjModel.from_xml_string(mjcf.chain_to_mjcf(model, body))
    return M, mujoco.MjData(M)


def _index(mapping):
    j = mapping["joints"]
    return (np.array([x["address"] for x in j]), np.array([x["sign"] for x in j], float),
            np.array([x["offset"] for x in j], float))


def _to_mj(idx, sign, off, q, qd=None, qdd=None):
    """Paper-ordered rows -> MuJoCo-ordered rows, through the mapping."""
    out = [np.empty_like(q)]
    out[0][:, idx] = sign * q + off
    for x in (qd, qdd):
        if x is not None:
            y = np.empty_like(x)
            y[:, idx] = sign * x
            out.append(y)
    return out


def test_mj_inverse_equals_servelib_torques_on_every_swing(run):
    """mj_inverse (M qacc + bias - passive) at the 151 samples of each swing = servelib's exact
    virtual-power torques. Measured: 1e-15 to 4e-15 of the peak torque."""
    for s, r in run.serves.items():
        chain = engines.mujoco_chain(r.model, r.body)
        assert chain[0].nq == chain[0].nv == 12 and chain[0].nbody == 6
        tau = r.torques.tau
        err = np.abs(engines.mujoco_inverse(chain, r.q, r.qd, r.qdd) - tau).max() / np.abs(tau).max()
        assert err <= 1e-9, (run.mode, s, err)


def test_gravity_alone_equals_servelibs_tau_g(run):
    """At rest (qd = qdd = 0) MuJoCo's bias force is gravity alone; it equals servelib's torque at
    rest and, per sample, the gravitational part tau_g of the swing (Sec. 5.3)."""
    for s, r in run.serves.items():
        g_mj = engines.mujoco_gravity(engines.mujoco_chain(r.model, r.body), r.q)
        zero = np.zeros_like(r.q)
        g_ours = dy.inverse_dynamics(r.model, r.body, r.q, zero, zero).tau
        peak = np.abs(g_ours).max()
        assert np.abs(g_mj - g_ours).max() <= 1e-9 * peak, (run.mode, s)
        assert np.abs(g_ours - r.torques.tau_g).max() <= 1e-12 * peak


def test_frames_and_racket_head_equal_servelib_forward_kinematics(run):
    r = run.serves["kick"]
    M, d = _load(r.model, r.body)
    idx, sign, off = _index(mjcf.joint_mapping(r.model))
    (q,) = _to_mj(idx, sign, off, r.q[::15])
    for i in range(len(q)):
        d.qpos[:] = q[i]
        mujoco.mj_kinematics(M, d)
        st = r.chain
        row = 15 * i
        for k, b in enumerate(kin.BODIES):
            bid = mujoco.mj_name2id(M, mujoco.mjtObj.mjOBJ_BODY, b)
            assert np.allclose(d.xmat[bid].reshape(3, 3), st.R_body[row, k], atol=1e-12)
            assert np.allclose(d.xpos[bid], st.o_body[row, k], atol=1e-12)
        assert np.abs(d.site_xpos[0] - st.r_head_W[row]).max() <= 1e-12
    # the hip is the serve's, not the data's standing height
    assert np.allclose(M.body_pos[1], r.model.r_hip_B, atol=0)


def test_masses_reach_mujoco_unchanged():
    model = kin.ChainModel.from_data()
    body = dy.BodyParams.from_data(model)
    M, _ = _load(model, body)
    assert np.allclose(M.body_mass[1:], body.masses, rtol=1e-15, atol=0)
    assert M.body_mass.sum() == pytest.approx(body.total_mass, rel=1e-14)
    assert np.all(M.dof_damping == 0) and np.all(M.dof_armature == 0)
    np.testing.assert_array_equal(M.opt.gravity, body.g)


def test_cli_mjcf_places_the_hip_of_the_serve(tmp_path):
    """`servelib model --mjcf F --serve kick --mode physics` writes a file MuJoCo loads with that
    serve's IK hip and the mapping beside it; `--urdf` takes the same placement."""
    ref = urdf.serve_chain("kick", "physics")[0]
    out, out_u = tmp_path / "kick.xml", tmp_path / "kick.urdf"
    for flag, path in (("--mjcf", out), ("--urdf", out_u)):
        p = subprocess.run([sys.executable, "-m", "servelib.cli", "model", flag, str(path), "--serve", "kick",
                            "--mode", "physics"], capture_output=True, text=True)
        assert p.returncode == 0, p.stderr
    M = mujoco.MjModel.from_xml_path(str(out))
    mp = json.loads(urdf.mapping_path(out).read_text())
    assert mp["placement"] == {"serve": "kick", "mode": "physics", "r_hip_B": list(ref.r_hip_B)}
    np.testing.assert_array_equal(M.body_pos[1], ref.r_hip_B)
    mu = json.loads(urdf.mapping_path(out_u).read_text())
    assert mu["r_hip_B"] == list(ref.r_hip_B)
    assert f'<origin xyz="{" ".join(repr(float(v)) for v in ref.r_hip_B)}"' in out_u.read_text()
    # the serve's hip differs from the standing one of data/kinematics.toml
    assert abs(ref.r_hip_B[2] - kin.ChainModel.from_data().r_hip_B[2]) > 0.1


def test_placement_input_errors(tmp_path):
    with pytest.raises(InputError, match="serve must be one of"):
        mjcf.write_mjcf(tmp_path / "a.xml", serve="lob")
    with pytest.raises(InputError, match="give serve as well"):
        mjcf.write_mjcf(tmp_path / "a.xml", mode="physics")
    with pytest.raises(InputError, match="does not exist"):
        mjcf.write_mjcf(tmp_path / "missing" / "a.xml")
    assert list(tmp_path.iterdir()) == []
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "model", "--mjcf", str(tmp_path / "a.xml"),
                        "--mode", "physics"], capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "serve" in p.stderr


def test_quaternion_of_a_pre_rotation():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        R = kin.rodrigues(a, rng.uniform(-np.pi, np.pi))
        qt = mjcf.quat_from_matrix(R)
        Rm = np.empty(9)
        mujoco.mju_quat2Mat(Rm, qt)
        assert np.allclose(Rm.reshape(3, 3), R, atol=1e-14)


def test_keyframes_hold_the_swings_postures(tmp_path):
    """With a serve the MJCF carries keyframes swing_start and impact; MuJoCo's racket head at
    the impact keyframe is servelib's at q(T)."""
    _, _, r = urdf.serve_chain("slice", "paper")
    path = mjcf.write_mjcf(tmp_path / "slice.xml", serve="slice", mode="paper")
    M = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(M)
    assert M.nkey == 2
    mujoco.mj_resetDataKeyframe(M, d, mujoco.mj_name2id(M, mujoco.mjtObj.mjOBJ_KEY, "impact"))
    mujoco.mj_kinematics(M, d)
    assert np.abs(d.site_xpos[0] - r.chain.r_head_W[-1]).max() <= 1e-12
    mujoco.mj_resetDataKeyframe(M, d, mujoco.mj_name2id(M, mujoco.mjtObj.mjOBJ_KEY, "swing_start"))
    mujoco.mj_kinematics(M, d)
    assert np.abs(d.site_xpos[0] - r.chain.r_head_W[0]).max() <= 1e-12


def test_cli_mjcf_exports_the_arm14_chain(tmp_path):
    """`servelib model --mjcf F --chain arm14`: one MuJoCo body per chain body, hinges joint_1..14
    in chain order, the mapping names each joint's label; frames and mj_inverse equal servelib's.
    A serve's hip placement is the paper chain's only (one line on stderr, status 2)."""
    out = tmp_path / "arm14.xml"
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "model", "--mjcf", str(out), "--chain", "arm14"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    model = kin.ChainModel.from_data(chain="arm14")
    body = dy.BodyParams.from_data(model)
    M = mujoco.MjModel.from_xml_path(str(out))
    D = mujoco.MjData(M)
    mp = json.loads(urdf.mapping_path(out).read_text())
    assert mp["chain"] == "arm14" and [j["label"] for j in mp["joints"]] == list(model.labels)
    assert [M.body(i).name for i in range(1, M.nbody)] == list(model.bodies)
    assert [M.joint(i).name for i in range(M.njnt)] == [f"joint_{n}" for n in model.chain_order]
    np.testing.assert_array_equal(M.body_mass[1:], body.masses)
    rng = np.random.default_rng(4)
    q = rng.uniform(-np.pi, np.pi, (5, 14))
    q[:, 6] = rng.uniform(0.3, 2.8, 5)  # away from the hanging arm (joints 6 and 8 collinear)
    st = kin.forward_kinematics(model, q)
    a = np.array([j["address"] for j in mp["joints"]])
    for i in range(len(q)):
        D.qpos[a] = q[i]
        mujoco.mj_kinematics(M, D)
        np.testing.assert_allclose(D.xpos[1:], st.o_body[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(D.xmat[1:].reshape(-1, 3, 3), st.R_body[i], rtol=0, atol=1e-12)
    qd, qdd = rng.normal(0, 5, q.shape), rng.normal(0, 50, q.shape)
    tau = engines.mujoco_inverse(engines.mujoco_chain(model, body), q, qd, qdd)
    ours = dy.inverse_dynamics(model, body, q, qd, qdd).tau
    assert np.abs(tau - ours).max() <= 1e-9 * np.abs(ours).max()
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "model", "--mjcf", str(tmp_path / "b.xml"),
                        "--chain", "arm14", "--serve", "flat"], capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "chain" in p.stderr
