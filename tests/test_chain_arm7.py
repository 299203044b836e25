"""A chain that exists only as a data file (tests/data/chains/arm7.toml, seven joints, six bodies) runs
through the chain reader, the dynamics, the exporters and the recording layout with no code of its
own: its forward kinematics equals a hand computation and Pinocchio's on the exported URDF, MuJoCo
and OpenSim load its exports and give the same body positions, its inverse dynamics equals
Pinocchio's RNEA, MuJoCo's mj_inverse and OpenSim's inverse dynamics at random states, its figures
and recording tabs follow its [presentation], and the impact-posture IK reaches the serves'
targets on its [limits] and [ik]."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from servelib import dynamics, engines, kinematics, opensim_export, recording, urdf
from servelib.params import data_dir
from chain_engines import assert_frames_equal_pinocchio

CHAIN_FILE = Path(__file__).resolve().parent / "data" / "chains" / "arm7.toml"
NJ = 7


@pytest.fixture(scope="module")
def data7(tmp_path_factory):
    """A data folder: a copy of data/ with the chain file added to its chains/, read instead of
    data/ (``SERVELIB_DATA``) by this process and the CLI runs below."""
    folder = tmp_path_factory.mktemp("data7") / "data"
    shutil.copytree(data_dir(), folder)
    shutil.copy(CHAIN_FILE, folder / "chains" / CHAIN_FILE.name)
    mp = pytest.MonkeyPatch()
    mp.setenv("SERVELIB_DATA", str(folder))
    yield folder
    mp.undo()


@pytest.fixture(scope="module")
def arm7(data7):
    model = kinematics.ChainModel.from_data(chain="arm7")
    return model, dynamics.BodyParams.from_data(model)


def _states(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, (n, NJ)), rng.normal(0.0, 6.0, (n, NJ)), rng.normal(0.0, 60.0, (n, NJ))


def _cli(*args):
    r = subprocess.run([sys.executable, "-m", "servelib.cli", *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


def test_loads_from_the_data_folder(data7, arm7):
    model, body = arm7
    assert "arm7" in kinematics.chain_names()
    assert model.n_joints == NJ and model.bodies == ("torso", "clavicle", "upper_arm", "forearm", "hand", "racket")
    assert model.inputs == "chain" and not model.anatomy
    assert model.presentation == kinematics.Presentation(symbol="q", export="chain", figures="chain")
    assert model.labels[3] == "shoulder internal rotation"
    assert body.masses.shape == (6,) and np.all(body.masses > 0)


def test_forward_kinematics_by_hand(arm7):
    """At trunk rotation a, shoulder-line rotation b, elevation 90 deg (arm horizontal) and the
    rest zero, the points follow from the file's lengths by hand."""
    model, _ = arm7
    L = model.lengths
    a, b = 0.3, -0.4
    q = np.array([a, b, np.pi / 2, 0.0, 0.0, 0.0, 0.0])
    st = kinematics.forward_kinematics(model, q)
    p = st.points()
    hip = np.array([0.0, 0.0, model.standing_hip])
    line = np.array([np.cos(a + b), np.sin(a + b), 0.0])   # the shoulder line turned by a + b about z
    sternum = hip + np.array([0.0, 0.0, L["torso"]])
    shoulder = sternum + L["clavicle"] * line
    # elevation 90 deg about -y of the turned frame swings the hanging arm (-z) onto the shoulder line
    elbow = shoulder + L["upper_arm"] * line
    wrist = elbow + L["forearm"] * line
    grip = wrist + L["hand"] * line
    for name, want in (("hip", hip), ("sternum", sternum), ("shoulder", shoulder), ("elbow", elbow),
                       ("wrist", wrist), ("grip", grip)):
        np.testing.assert_allclose(p[name], want, rtol=0, atol=1e-12, err_msg=name)
    # the same rotation turns the thumb (+x of the hand) from lateral to up: Ry(-90 deg) e_x = e_z,
    # and the racket points along the thumb at zero grip angle
    np.testing.assert_allclose(p["head"], grip + L["racket"] * np.array([0.0, 0.0, 1.0]), rtol=0, atol=1e-12)


pin = pytest.importorskip("pinocchio")


@pytest.fixture(scope="module")
def pin7(data7, arm7, tmp_path_factory):
    """Pinocchio's model of the URDF that ``servelib model --urdf FILE --chain arm7`` writes."""
    model, _ = arm7
    out = tmp_path_factory.mktemp("urdf7") / "arm7.urdf"
    _cli("model", "--urdf", str(out), "--chain", "arm7")
    mapping = json.loads(urdf.mapping_path(out).read_text())
    assert mapping["chain"] == "arm7"
    assert [j["joint"] for j in mapping["joints"]] == list(range(1, NJ + 1))
    assert [j["label"] for j in mapping["joints"]] == list(model.labels)
    assert [j["urdf_joint"] for j in mapping["joints"]] == [f"joint_{n}" for n in range(1, NJ + 1)]
    pm = pin.buildModelFromXML(out.read_text())
    pm.gravity.linear = np.asarray(mapping["gravity"], float)
    idx = np.array([pm.idx_qs[pm.getJointId(j["urdf_joint"])] for j in mapping["joints"]])
    return pm, pm.createData(), idx


def test_forward_kinematics_equals_pinocchio(arm7, pin7):
    model, _ = arm7
    pm, pd, idx = pin7
    q, _, _ = _states(6, 1)
    assert_frames_equal_pinocchio(pin, model, pm, pd, idx, q)


def test_inverse_dynamics_equals_pinocchio_rnea(arm7, pin7):
    model, body = arm7
    pm, pd, idx = pin7
    q, qd, qdd = _states(10, 2)
    T = dynamics.inverse_dynamics(model, body, q, qd, qdd)
    zero = np.zeros(pm.nv)
    for i in range(len(q)):
        x = np.zeros((3, pm.nq))
        x[:, idx] = q[i], qd[i], qdd[i]
        tau = pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        tau_g = pin.rnea(pm, pd, x[0], zero, zero)[idx]
        # round-off is ~1e-15 of the peak; 1e-9 catches any wrong mass, offset or axis
        assert np.abs(T.tau[i] - tau).max() <= 1e-9 * np.abs(tau).max()
        assert np.abs(T.tau_g[i] - tau_g).max() <= 1e-9 * np.abs(tau_g).max()


def test_mjcf_loads_in_mujoco_with_the_same_bodies(data7, arm7, tmp_path):
    mujoco = pytest.importorskip("mujoco")
    model, body = arm7
    out = tmp_path / "arm7.xml"
    _cli("model", "--mjcf", str(out), "--chain", "arm7")
    M = mujoco.MjModel.from_xml_path(str(out))
    D = mujoco.MjData(M)
    mp = json.loads(urdf.mapping_path(out).read_text())
    assert [M.body(i).name for i in range(1, M.nbody)] == list(model.bodies)
    assert [M.joint(i).name for i in range(M.njnt)] == [f"joint_{n}" for n in model.chain_order]
    np.testing.assert_array_equal(M.body_mass[1:], body.masses)
    q, qd, qdd = _states(5, 3)
    st = kinematics.forward_kinematics(model, q)
    a = np.array([j["address"] for j in mp["joints"]])
    for i in range(len(q)):
        D.qpos[a] = q[i]
        mujoco.mj_kinematics(M, D)
        np.testing.assert_allclose(D.xpos[1:], st.o_body[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(D.xmat[1:].reshape(-1, 3, 3), st.R_body[i], rtol=0, atol=1e-12)
    tau = engines.mujoco_inverse(engines.mujoco_chain(model, body), q, qd, qdd)
    ours = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    assert np.abs(tau - ours).max() <= 1e-9 * np.abs(ours).max()


def test_opensim_loads_with_the_same_positions(arm7, tmp_path):
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    model, body = arm7
    path = tmp_path / "arm7.osim"
    path.write_text(opensim_export.chain_to_osim(model, body, -np.full(NJ, 3.0), np.full(NJ, 3.0)))
    chain = engines.opensim_chain(path)
    m, state, _ = chain
    assert m.getNumCoordinates() == NJ
    assert opensim_export.coordinate_names(model) == [f"joint_{n}" for n in range(1, NJ + 1)]
    bs = m.getBodySet()
    for k, b in enumerate(model.bodies):
        assert bs.get(b).getMass() == body.masses[k]
    q, qd, qdd = _states(4, 4)
    st = kinematics.forward_kinematics(model, q)
    for k, point in enumerate(model.points):
        np.testing.assert_allclose(engines.opensim_marker(chain, point, q), st.o_body[:, k], rtol=0, atol=1e-12,
                                   err_msg=point)
    np.testing.assert_allclose(engines.opensim_marker(chain, "racket_head", q), st.r_head_W, rtol=0, atol=1e-12)
    tau = engines.opensim_inverse_dynamics(chain, q, qd, qdd)
    ours = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    assert np.abs(tau - ours).max() <= 1e-9 * np.abs(ours).max()


def test_recording_layout_names_its_joints(arm7):
    """The recording's tabs come from the file: symbols q1..q7, one key per label, two groups
    by bodies that together hold every joint."""
    model, _ = arm7
    lay = recording.chain_layout(model)
    assert not lay.paper and lay.name == "arm7"
    assert lay.symbols == tuple(f"q{j}" for j in range(1, NJ + 1))
    assert lay.keys[4] == "elbow_flexion"
    assert sorted(j for _, js, _ in lay.groups for j in js) == list(range(1, NJ + 1))


def test_figures_follow_the_files_presentation(arm7, tmp_path):
    """The figure set and the joint symbols come from the file (presentation.figures = "chain",
    symbol = "q"): Figure 1 needs the chain's own angles, the angle and torque figures are the
    per-joint ones with a panel per joint."""
    import matplotlib.pyplot as plt

    from servelib.errors import InputError
    from servelib.figures import body as fig_body
    from servelib.figures import dynamics as fig_dyn
    from servelib.figures import trajectory as fig_traj

    model, body = arm7
    with pytest.raises(InputError, match="q_deg"):
        fig_body.body_figure1(model)
    fig, _, _ = fig_body.body_figure1(model, np.array([20.0, -10.0, 100.0, 10.0, 30.0, -20.0, 50.0]))
    assert fig._suptitle.get_text().startswith(r"joint angles $q_1 \ldots q_{7}$ (deg):")
    assert {t.get_text() for t in fig.axes[0].texts} >= {f"$q_{{{n}}}$" for n in range(1, NJ + 1)}
    plt.close(fig)
    s = np.linspace(0.0, 1.0, 21)
    q, qd, qdd = _states(21, 5)
    label, fig = fig_traj.angle_figure({"flat": (s, q)}, model)
    assert label == "jointAngles" and sum(ax.has_data() for ax in fig.axes) == NJ
    plt.close(fig)
    figs = fig_dyn.torque_figures({"flat": dynamics.inverse_dynamics(model, body, q, qd, qdd)}, {"flat": s}, model)
    assert list(figs) == ["jointTorques"] and sum(ax.has_data() for ax in figs["jointTorques"].axes) == NJ
    plt.close("all")


def test_impact_posture_ik_reaches_the_serves_targets(arm7):
    """The IK at impact runs on the file's [limits] and [ik]: for each serve of the physics mode the
    chain evaluated afresh at the solved angles and hip puts the racket head on the target with the
    target's face normal, inside the ranges, the grip at its reference and the hip within its
    bounds above standing."""
    from servelib import aero, ik

    model, _ = arm7
    p = ik.IKParams.for_model(model)
    assert p.n_joints == NJ and p.fixed == (7,) and p.hip_lower == model.standing_hip
    postures = ik.solve_serves(model, aero.serve_launches("physics"), p)
    assert sorted(postures) == ["flat", "kick", "slice"]
    for P in postures.values():
        r = P.ik
        s = kinematics.forward_kinematics(ik.model_at_hip(model, r.hip_height), r.q)
        assert np.linalg.norm(s.r_head_W - r.r_target_B) <= p.tol_position
        assert 1.0 - s.n_rkt_W @ r.n_target_W <= p.tol_normal
        assert np.all(r.q >= p.lower - 1e-12) and np.all(r.q <= p.upper + 1e-12)
        assert r.q[6] == p.q_ref[6]
        assert p.hip_lower - 1e-12 <= r.hip_height <= p.hip_upper + 1e-12
