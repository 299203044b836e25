"""The URDF export: Pinocchio loads it, and its frames and masses are servelib's."""

import json
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from servelib import dynamics as dy
from servelib import kinematics as kin
from servelib import urdf
from servelib.errors import InputError


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "serve.urdf"
    assert urdf.write_urdf(path) == path
    return path


def test_pinocchio_frames_equal_servelib_forward_kinematics(written):
    model = kin.ChainModel.from_data()
    pm = pin.buildModelFromUrdf(str(written))
    pd = pm.createData()
    mapping = json.loads(urdf.mapping_path(written).read_text())
    assert [j["paper_joint"] for j in mapping["joints"]] == list(range(1, 13))
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(5, 12))
    st = kin.forward_kinematics(model, q)
    for i in range(len(q)):
        x = np.empty(pm.nq)
        for j in mapping["joints"]:  # q_urdf = sign * theta + offset
            x[pm.idx_qs[pm.getJointId(j["urdf_joint"])]] = j["sign"] * q[i, j["paper_joint"] - 1] + j["offset"]
        pin.forwardKinematics(pm, pd, x)
        for n in range(1, 13):
            M = pd.oMi[pm.getJointId(urdf.joint_name(n))]
            assert np.allclose(M.rotation, st.R_joint[i, n - 1], atol=1e-12)
            assert np.allclose(M.translation, st.o_joint[i, n - 1], atol=1e-12)


def test_masses_and_inertias_reach_pinocchio(written):
    model = kin.ChainModel.from_data()
    body = dy.BodyParams.from_data(model)
    pm = pin.buildModelFromUrdf(str(written))
    assert pm.nq == 12 and pm.nv == 12
    for k, b in enumerate(kin.BODIES):
        n = kin.BODY_FRAME_JOINT[b]
        Y = pm.inertias[pm.getJointId(urdf.joint_name(n))]
        assert Y.mass == pytest.approx(body.masses[k], rel=1e-14)
        assert np.allclose(Y.lever, body.com_local[k], atol=1e-15)
        assert np.allclose(Y.inertia, body.inertia_local[k], atol=1e-15)
    massless = [n for n in range(1, 13) if n not in kin.BODY_FRAME_JOINT.values()]
    assert all(pm.inertias[pm.getJointId(urdf.joint_name(n))].mass == 0.0 for n in massless)
    assert sum(Y.mass for Y in pm.inertias) == pytest.approx(body.total_mass, rel=1e-14)


@pytest.mark.parametrize("R", [np.eye(3), np.diag([-1.0, 1.0, -1.0]), kin.rodrigues(np.array([0.0, 1.0, 0.0]), np.pi / 2),
                               kin.rodrigues(np.array([0.0, 1.0, 0.0]), -np.pi / 2),
                               kin.rodrigues(np.array([0.6, 0.0, 0.8]), 2.5)])
def test_rpy_reproduces_the_rotation(R):
    r, p, y = urdf.rpy_from_matrix(R)
    assert np.allclose(pin.rpy.rpyToMatrix(r, p, y), R, atol=1e-12)


def test_write_is_atomic_and_rejects_missing_folders(tmp_path):
    p = tmp_path / "a.urdf"
    urdf.write_urdf(p, convention="palm_up")
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a.urdf", "a.urdf.mapping.json"]
    assert 'convention "palm_up"' in p.read_text()
    with pytest.raises(InputError, match="does not exist"):
        urdf.write_urdf(tmp_path / "missing" / "b.urdf")
    with pytest.raises(InputError, match="must name a file"):
        urdf.write_urdf(tmp_path)


def test_cli_urdf_gives_servelibs_gravity_and_inertial_torques(tmp_path):
    """`servelib model --urdf` output, loaded by Pinocchio with the mapping beside it: its gravity
    torque (and a full rnea) at postures equal servelib.dynamics' on the default chain."""
    out = tmp_path / "cli.urdf"
    r = subprocess.run([sys.executable, "-m", "servelib.cli", "model", "--urdf", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    pm = pin.buildModelFromUrdf(str(out))
    mapping = json.loads(urdf.mapping_path(out).read_text())
    pm.gravity.linear = np.array(mapping["gravity"])
    pd = pm.createData()
    j = mapping["joints"]
    idx = np.array([pm.idx_qs[pm.getJointId(x["urdf_joint"])] for x in j])
    sign, off = np.array([x["sign"] for x in j], float), np.array([x["offset"] for x in j])
    model = kin.ChainModel.from_data()
    body = dy.BodyParams.from_data(model)
    rng = np.random.default_rng(1)
    q = rng.uniform(-np.pi, np.pi, (4, 12))
    qd, qdd = 5 * rng.normal(size=q.shape), 50 * rng.normal(size=q.shape)
    zero = np.zeros_like(q)
    g_ours = dy.inverse_dynamics(model, body, q, zero, zero).tau
    tau_ours = dy.inverse_dynamics(model, body, q, qd, qdd).tau
    for i in range(len(q)):
        x = np.empty((3, pm.nq))
        x[:, idx] = sign * q[i] + off, sign * qd[i], sign * qdd[i]
        g_pin = sign * pin.computeGeneralizedGravity(pm, pd, x[0])[idx]
        tau_pin = sign * pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        # two recursions on the same numbers, read back from the URDF's printed floats: measured
        # 4e-16 of the peak; 1e-12 allows other BLAS builds and catches any wrong mass or frame
        assert np.abs(g_ours[i] - g_pin).max() <= 1e-12 * np.abs(g_pin).max()
        assert np.abs(tau_ours[i] - tau_pin).max() <= 1e-12 * np.abs(tau_pin).max()
    # the gravity the mapping asks for is data/body.toml's (9.81 m/s^2 down, data/ball.toml)
    np.testing.assert_array_equal(mapping["gravity"], [0.0, 0.0, -9.81])


def test_arm14_urdf_frames_and_masses_reach_pinocchio(tmp_path):
    """Another chain (data/chains/arm14.toml): joints joint_1..joint_14 with their labels in
    comments and in the mapping, its six bodies, and Pinocchio's joint frames equal servelib's."""
    path = tmp_path / "arm14.urdf"
    assert urdf.write_urdf(path, chain="arm14") == path
    model = kin.ChainModel.from_data(chain="arm14")
    body = dy.BodyParams.from_data(model)
    text = path.read_text()
    for n, lab in enumerate(model.labels, start=1):
        assert f"<!-- joint {n}: {lab} -->" in text
    mapping = json.loads(urdf.mapping_path(path).read_text())
    assert [j["urdf_joint"] for j in mapping["joints"]] == [f"joint_{n}" for n in range(1, 15)]
    pm = pin.buildModelFromUrdf(str(path))
    pd = pm.createData()
    for k, b in enumerate(model.bodies):
        assert pm.inertias[pm.getJointId(f"joint_{model.body_frame_joint[b]}")].mass == body.masses[k]
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, size=(5, 14))
    st = kin.forward_kinematics(model, q)
    for i in range(len(q)):
        x = np.empty(pm.nq)
        for j in mapping["joints"]:
            x[pm.idx_qs[pm.getJointId(j["urdf_joint"])]] = j["sign"] * q[i, j["joint"] - 1] + j["offset"]
        pin.forwardKinematics(pm, pd, x)
        for n in range(1, 15):
            M = pd.oMi[pm.getJointId(urdf.joint_name(n, model))]
            np.testing.assert_allclose(M.rotation, st.R_joint[i, n - 1], rtol=0, atol=1e-12)
            np.testing.assert_allclose(M.translation, st.o_joint[i, n - 1], rtol=0, atol=1e-12)
