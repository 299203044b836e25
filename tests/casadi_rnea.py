"""servelib.rnea: the one Newton-Euler recursion for numpy and CasADi, against servelib.dynamics,
servelib.kinematics and Pinocchio's rnea on the URDF export, at random states."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from servelib import dynamics, rnea, urdf
from servelib.kinematics import ChainModel, forward_kinematics, head_jacobian

CHAINS = {name: ChainModel.from_data(chain=name) for name in ("paper12", "arm14")}


def _states(n_joints, n, seed):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-2.0, 2.0, (n, n_joints)), rng.normal(0.0, 10.0, (n, n_joints)),
            rng.normal(0.0, 300.0, (n, n_joints)), rng.normal(0.0, 5.0, (n, 3)))


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_numpy_evaluation_equals_servelib_dynamics_and_kinematics(name):
    model = CHAINS[name]
    body = dynamics.BodyParams.from_data(model)
    q, qd, qdd, ar = _states(model.n_joints, 40, 3)
    tau, r_head, v_head = rnea.inverse_dynamics(model, body, q, qd, qdd, ar)
    ref = dynamics.inverse_dynamics(model, body, q, qd, qdd, ar).tau
    assert np.abs(tau - ref).max() <= 1e-9          # N m
    st = forward_kinematics(model, q)
    assert np.abs(r_head - st.r_head_W).max() <= 1e-12
    assert np.abs(v_head - np.einsum("nij,nj->ni", head_jacobian(model, st), qd)).max() <= 1e-10


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_casadi_function_equals_servelib_dynamics(name):
    model = CHAINS[name]
    body = dynamics.BodyParams.from_data(model)
    f = rnea.casadi_function(model, body)
    q, qd, qdd, ar = _states(model.n_joints, 5, 4)
    ref = dynamics.inverse_dynamics(model, body, q, qd, qdd, ar).tau
    for i in range(len(q)):
        tau = np.array(f(q[i], qd[i], qdd[i], ar[i])[0]).ravel()
        assert np.abs(tau - ref[i]).max() <= 1e-9


def test_casadi_jacobian_equals_the_mass_matrix():
    """d tau / d qdd of the symbolic graph is the mass matrix of servelib.dynamics (exact derivatives)."""
    import casadi

    model = CHAINS["arm14"]
    body = dynamics.BodyParams.from_data(model)
    f = rnea.casadi_function(model, body)
    n = model.n_joints
    q, qd, qdd = (casadi.SX.sym(s, n) for s in ("q", "qd", "qdd"))
    J = casadi.Function("J", [q, qd, qdd], [casadi.jacobian(f(q, qd, qdd, casadi.DM.zeros(3))[0], qdd)])
    x, v, a, _ = _states(n, 3, 5)
    for i in range(3):
        M = np.array(J(x[i], v[i], a[i]))
        assert np.abs(M - dynamics.mass_matrix(model, body, x[i])).max() <= 1e-10


pin = pytest.importorskip("pinocchio")


@pytest.mark.parametrize("name", sorted(CHAINS))
def test_numpy_evaluation_equals_pinocchio_rnea(name, tmp_path):
    model = CHAINS[name]
    body = dynamics.BodyParams.from_data(model)
    out = tmp_path / f"{name}.urdf"
    r = subprocess.run([sys.executable, "-m", "servelib.cli", "model", "--urdf", str(out), "--chain", name],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    mapping = json.loads(urdf.mapping_path(out).read_text())
    pm = pin.buildModelFromXML(out.read_text())
    pm.gravity.linear = np.asarray(mapping["gravity"], float)
    pd = pm.createData()
    idx = np.array([pm.idx_qs[pm.getJointId(j["urdf_joint"])] for j in mapping["joints"]])
    q, qd, qdd, _ = _states(model.n_joints, 20, 6)
    tau, _, _ = rnea.inverse_dynamics(model, body, q, qd, qdd)
    for i in range(len(q)):
        x = np.zeros((3, pm.nq))
        x[:, idx] = q[i], qd[i], qdd[i]
        ref = pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        assert np.abs(tau[i] - ref).max() <= 1e-9
