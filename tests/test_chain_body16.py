"""The whole-body chain data/chains/body16.toml (16 joints, seven bodies: pelvis, thorax, shoulder
girdle, upper arm, forearm, hand, racket) runs through the chain reader, the body model, the hip
drive, the exporters and the impact-posture IK with no code of its own: its forward kinematics
equals a hand computation; its total mass and whole-body centre of mass equal de Leva's sums by
hand; its URDF, MJCF and OpenSim exports give Pinocchio's, MuJoCo's and OpenSim's positions and
inverse dynamics (Pinocchio and MuJoCo also with the hip drive's root acceleration, vertical and
toward the net); the IK reaches the three serves' targets."""

import json
import subprocess
import sys

import numpy as np
import pytest

from servelib import dynamics, engines, hipdrive, ik, kinematics, opensim_export, urdf
from servelib.params import load
from chain_engines import assert_frames_equal_pinocchio

NAME = "body16"
NJ = 16


@pytest.fixture(scope="module")
def body16():
    model = kinematics.ChainModel.from_data(chain=NAME)
    return model, dynamics.BodyParams.from_data(model)


def _states(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, (n, NJ)), rng.normal(0.0, 6.0, (n, NJ)), rng.normal(0.0, 60.0, (n, NJ))


def _a_root(n, seed):
    """Root accelerations with vertical and forward (toward the net) parts, m/s^2."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n, 3))
    a[:, 1:] = rng.normal(0.0, 8.0, (n, 2))
    return a


def _cli(*args):
    r = subprocess.run([sys.executable, "-m", "servelib.cli", *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return r


def test_loads_with_a_pelvis_and_a_thorax(body16):
    model, body = body16
    assert NAME in kinematics.chain_names()
    assert model.n_joints == NJ
    assert model.bodies == ("pelvis", "torso", "clavicle", "upper_arm", "forearm", "hand", "racket")
    assert model.labels[0] == "pelvis axial rotation" and model.labels[2] == "lumbar axial rotation"
    assert dynamics.pelvis_segment(model) == "lower_trunk"
    assert body.masses.shape == (7,) and np.all(body.masses > 0)


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def test_forward_kinematics_by_hand(body16):
    """Pelvis rotation a and tilt c, lumbar rotation b, shoulder elevation 90 deg (arm horizontal
    along the shoulder line), the rest zero: every point from the file's lengths by hand."""
    model, _ = body16
    L = model.lengths
    a, c, b = 0.3, -0.2, 0.5
    q = np.zeros(NJ)
    q[[0, 1, 2, 8]] = a, c, b, np.pi / 2
    p = kinematics.forward_kinematics(model, q).points()
    hip = np.array([0.0, 0.0, model.standing_hip])
    Rp = _Rz(a) @ _Rx(c)               # the pelvis frame
    Rt = Rp @ _Rz(b)                   # the thorax frame
    lumbar = hip + Rp @ [0.0, 0.0, L["pelvis"]]
    sternum = lumbar + Rt @ [0.0, 0.0, L["torso"]]
    line = Rt @ [1.0, 0.0, 0.0]        # the shoulder line; the raised arm continues it
    shoulder = sternum + L["clavicle"] * line
    elbow = shoulder + L["upper_arm"] * line
    wrist = elbow + L["forearm"] * line
    grip = wrist + L["hand"] * line
    for name, want in (("hip", hip), ("lumbar", lumbar), ("sternum", sternum), ("shoulder", shoulder),
                       ("elbow", elbow), ("wrist", wrist), ("grip", grip)):
        np.testing.assert_allclose(p[name], want, rtol=0, atol=1e-12, err_msg=name)
    # the elevation turns the thumb (hand +x) onto the thorax's vertical; the racket follows the thumb
    np.testing.assert_allclose(p["head"], grip + L["racket"] * (Rt @ [0.0, 0.0, 1.0]), rtol=0, atol=1e-12)


def test_mass_and_centre_of_mass_are_de_levas_sums(body16):
    """Total mass = trunk + head + both arms of de Leva's Table 4 x body mass + the racket; the
    pelvis is the lower trunk; the whole-body centre of mass at the zero pose (arms hanging) is the
    mass-weighted sum of de Leva's segment centres placed by hand on the file's lengths."""
    model, body = body16
    d = load("body")
    M = d.number("subject.mass", "kg")
    frac = {s: d.number(f"de_leva.{s}.mass_fraction", "1") for s in
            ("trunk_supr", "lower_trunk", "head", "upper_arm", "forearm", "hand")}
    m_r = d.number("racket.mass", "kg")
    arm = frac["upper_arm"] + frac["forearm"] + frac["hand"]
    assert body.masses.sum() == pytest.approx(M * (frac["trunk_supr"] + frac["head"] + 2 * arm) + m_r, rel=1e-12)
    assert body.masses[0] == pytest.approx(M * frac["lower_trunk"], rel=1e-12)
    assert body.masses[1] == pytest.approx(M * (frac["trunk_supr"] - frac["lower_trunk"] + frac["head"] + arm)
                                           - d.number("lumping.shoulder_girdle_mass", "kg"), rel=1e-12)
    np.testing.assert_allclose(body.com_local[0], [0.0, 0.0, (1 - d.number("de_leva.lower_trunk.com_fraction", "1"))
                                                   * model.lengths["pelvis"]], rtol=0, atol=1e-15)

    # by hand, about the hip, zero pose
    L = model.lengths
    k = d.number("subject.stature", "m") / d.number("de_leva.reference_stature", "m")
    Lt = L["pelvis"] + L["torso"]
    f = {s: d.number(f"de_leva.{s}.com_fraction", "1") for s in ("trunk_supr", "head", "upper_arm", "forearm", "hand")}
    l_ua, l_fa = d.number("de_leva.upper_arm.length", "m"), d.number("de_leva.forearm.length", "m")
    l_hd, l_head = k * d.number("de_leva.hand.length", "m"), k * d.number("de_leva.head.length", "m")
    parts = [(frac["trunk_supr"] * M, [0.0, 0.0, (1 - f["trunk_supr"]) * Lt]),
             (frac["head"] * M, [0.0, 0.0, Lt + (1 - f["head"]) * l_head])]
    # the tossing arm hangs straight from the mirrored shoulder, its upper arm and forearm sharing
    # the racket arm's length in de Leva's proportions
    la = L["upper_arm"] + L["forearm"]
    lu, lf = la * l_ua / (l_ua + l_fa), la * l_fa / (l_ua + l_fa)
    for x, (u, fl) in ((-L["clavicle"], (lu, lf)), (L["clavicle"], (L["upper_arm"], L["forearm"]))):
        z = Lt
        parts += [(frac["upper_arm"] * M, [x, 0.0, z - f["upper_arm"] * u]),
                  (frac["forearm"] * M, [x, 0.0, z - u - f["forearm"] * fl]),
                  (frac["hand"] * M, [x, 0.0, z - u - fl - f["hand"] * l_hd])]
    grip = [L["clavicle"], 0.0, Lt - L["upper_arm"] - L["forearm"] - L["hand"]]
    x_r = d.number("racket.balance", "m") - d.number("racket.grip_from_butt", "m")
    parts.append((m_r, [grip[0] + x_r, 0.0, grip[2]]))   # the racket along the thumb (+x)
    want = sum(m * np.array(c) for m, c in parts) / sum(m for m, _ in parts)
    st = kinematics.forward_kinematics(model, np.zeros(NJ))
    G = np.einsum("kij,kj->ki", st.R_body, body.com_local) + st.o_body
    got = body.masses @ G / body.masses.sum() - [0.0, 0.0, model.standing_hip]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_hip_drive_travels_toward_the_net(body16):
    """The file's travel: the hip arrives at its impact position having moved 0.30 m toward the
    net along the drive's profile; the root acceleration has vertical and forward parts."""
    model, _ = body16
    drive = hipdrive.drive_for(ik.model_at_hip(model, model.standing_hip + 0.2))
    assert drive.travel == pytest.approx((0.0, 0.30))
    T = 0.5
    t = np.linspace(0.0, T, 2001)
    sh, v, a = drive.shift(t, T), drive.velocity(t, T), drive.a_root(t, T)
    np.testing.assert_allclose(sh[0], [0.0, -0.30, drive.h_start - drive.h_impact], atol=1e-15)
    np.testing.assert_allclose(sh[-1], 0.0, atol=1e-15)
    # the shift's increments are the integral of the velocity, the velocity's the acceleration's
    trap = lambda y: np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)[:, None], axis=0)  # noqa: E731
    np.testing.assert_allclose(trap(v), sh[-1] - sh[0], rtol=1e-6)
    np.testing.assert_allclose(trap(a), v[-1] - v[0], atol=1e-9)
    assert np.abs(a[:, 1]).max() > 1.0 and np.abs(a[:, 2]).max() > 1.0


pin = pytest.importorskip("pinocchio")


@pytest.fixture(scope="module")
def pin16(body16, tmp_path_factory):
    """Pinocchio's model of the URDF that ``servelib model --urdf FILE --chain body16`` writes."""
    model, _ = body16
    out = tmp_path_factory.mktemp("urdf16") / f"{NAME}.urdf"
    _cli("model", "--urdf", str(out), "--chain", NAME)
    mapping = json.loads(urdf.mapping_path(out).read_text())
    assert mapping["chain"] == NAME
    assert [j["label"] for j in mapping["joints"]] == list(model.labels)
    pm = pin.buildModelFromXML(out.read_text())
    g = np.asarray(mapping["gravity"], float)
    idx = np.array([pm.idx_qs[pm.getJointId(j["urdf_joint"])] for j in mapping["joints"]])
    return pm, pm.createData(), idx, g


def test_forward_kinematics_equals_pinocchio(body16, pin16):
    model, _ = body16
    pm, pd, idx, _ = pin16
    q, _, _ = _states(6, 1)
    assert_frames_equal_pinocchio(pin, model, pm, pd, idx, q)


def test_inverse_dynamics_equals_pinocchio_rnea_with_a_moving_root(body16, pin16):
    """A root accelerating by a_root is, for the joints, gravity g - a_root (the equivalence
    principle): Pinocchio's RNEA with that gravity equals ours with a_root, vertical and forward."""
    model, body = body16
    pm, pd, idx, g = pin16
    q, qd, qdd = _states(10, 2)
    a = _a_root(10, 7)
    T = dynamics.inverse_dynamics(model, body, q, qd, qdd, a)
    T0 = dynamics.inverse_dynamics(model, body, q, qd, qdd)
    assert np.abs(T.tau - T0.tau).max() > 1.0        # the root acceleration matters
    for i in range(len(q)):
        x = np.zeros((3, pm.nq))
        x[:, idx] = q[i], qd[i], qdd[i]
        pm.gravity.linear = g - a[i]
        tau = pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        assert np.abs(T.tau[i] - tau).max() <= 1e-9 * np.abs(tau).max()
    pm.gravity.linear = g


def test_mjcf_equals_mujoco_with_a_moving_root(body16, tmp_path):
    mujoco = pytest.importorskip("mujoco")
    model, body = body16
    out = tmp_path / f"{NAME}.xml"
    _cli("model", "--mjcf", str(out), "--chain", NAME)
    M = mujoco.MjModel.from_xml_path(str(out))
    D = mujoco.MjData(M)
    mp = json.loads(urdf.mapping_path(out).read_text())
    assert [M.body(i).name for i in range(1, M.nbody)] == list(model.bodies)
    np.testing.assert_array_equal(M.body_mass[1:], body.masses)
    q, qd, qdd = _states(5, 3)
    st = kinematics.forward_kinematics(model, q)
    adr = np.array([j["address"] for j in mp["joints"]])
    for i in range(len(q)):
        D.qpos[adr] = q[i]
        mujoco.mj_kinematics(M, D)
        np.testing.assert_allclose(D.xpos[1:], st.o_body[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(D.xmat[1:].reshape(-1, 3, 3), st.R_body[i], rtol=0, atol=1e-12)
    chain = engines.mujoco_chain(model, body)
    a = _a_root(5, 8)
    ours = dynamics.inverse_dynamics(model, body, q, qd, qdd, a).tau
    g = chain[0].opt.gravity.copy()
    tau = np.empty_like(ours)
    for i in range(len(q)):
        chain[0].opt.gravity[:] = g - a[i]
        tau[i] = engines.mujoco_inverse(chain, q[i:i + 1], qd[i:i + 1], qdd[i:i + 1])[0]
    assert np.abs(tau - ours).max() <= 1e-9 * np.abs(ours).max()


def test_opensim_export_equals_opensim_inverse_dynamics(body16, tmp_path):
    osim = pytest.importorskip("opensim")
    osim.Logger.removeFileSink()
    osim.Logger.setLevelString("warn")
    model, body = body16
    path = tmp_path / f"{NAME}.osim"
    path.write_text(opensim_export.chain_to_osim(model, body, -np.full(NJ, 3.0), np.full(NJ, 3.0)))
    chain = engines.opensim_chain(path)
    m, _, _ = chain
    assert m.getNumCoordinates() == NJ
    bs = m.getBodySet()
    for k, b in enumerate(model.bodies):
        assert bs.get(b).getMass() == body.masses[k]
    q, qd, qdd = _states(4, 4)
    st = kinematics.forward_kinematics(model, q)
    for k, point in enumerate(model.points):
        np.testing.assert_allclose(engines.opensim_marker(chain, point, q), st.o_body[:, k], rtol=0, atol=1e-12,
                                   err_msg=point)
    tau = engines.opensim_inverse_dynamics(chain, q, qd, qdd)
    ours = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    assert np.abs(tau - ours).max() <= 1e-9 * np.abs(ours).max()


def test_impact_posture_ik_reaches_the_serves_targets(body16):
    """For each serve of the physics mode the chain evaluated afresh at the solved angles and hip
    puts the racket head on the target with the target's face normal, inside the ranges, the grip
    at its reference."""
    from servelib import aero

    model, _ = body16
    p = ik.IKParams.for_model(model)
    assert p.n_joints == NJ and p.fixed == (15, 16)
    postures = ik.solve_serves(model, aero.serve_launches("physics"), p)
    assert sorted(postures) == ["flat", "kick", "slice"]
    for P in postures.values():
        r = P.ik
        s = kinematics.forward_kinematics(ik.model_at_hip(model, r.hip_height), r.q)
        assert np.linalg.norm(s.r_head_W - r.r_target_B) <= p.tol_position
        assert 1.0 - s.n_rkt_W @ r.n_target_W <= p.tol_normal
        assert np.all(r.q >= p.lower - 1e-12) and np.all(r.q <= p.upper + 1e-12)
        assert np.all(r.q[14:] == p.q_ref[14:])
        assert p.hip_lower - 1e-12 <= r.hip_height <= p.hip_upper + 1e-12


def test_a_travel_out_of_range_is_refused_by_name():
    from servelib.errors import InputError

    with pytest.raises(InputError, match="travel_y"):
        hipdrive.HipDrive(h_start=0.9, h_impact=1.2, travel=(0.0, 2.5))
    with pytest.raises(InputError, match="travel"):
        hipdrive.HipDrive(h_start=0.9, h_impact=1.2, travel=(0.0, 0.1, 0.2))
    d = hipdrive.HipDrive(h_start=0.9, h_impact=1.2)     # no travel: a vertical drive, as before
    assert np.all(d.a_root(np.linspace(0.0, 0.4, 9), 0.4)[:, :2] == 0.0) and "travel_m" not in d.as_dict(0.4)


def test_a_womans_pelvis_and_thorax_are_proportioned_on_their_segments(body16):
    """For a woman the pelvis scales as de Leva's female over male lower trunk (per stature) and
    the thorax as the SUPR-MIDH trunk less the lower trunk; a man's lengths all scale with stature."""
    from servelib import body as player_body

    model, _ = body16
    d = load("body")
    H = 1.70
    k = H / d.number("subject.stature", "m")

    def per_stature(table, *segs, less=()):
        ln = sum(d.number(f"{table}.{s}.length", "m") for s in segs) - sum(d.number(f"{table}.{s}.length", "m")
                                                                            for s in less)
        return ln / d.number(f"{table}.reference_stature", "m")

    f = player_body.length_factors(player_body.Player(height=H, mass=60.0, sex="female"), model)
    assert f["pelvis"] == pytest.approx(k * per_stature("de_leva_female", "lower_trunk")
                                        / per_stature("de_leva", "lower_trunk"), rel=1e-12)
    assert f["torso"] == pytest.approx(k * per_stature("de_leva_female", "trunk_supr", less=("lower_trunk",))
                                       / per_stature("de_leva", "trunk_supr", less=("lower_trunk",)), rel=1e-12)
    m = player_body.length_factors(player_body.Player(height=H, mass=70.0), model)
    assert m["pelvis"] == m["torso"] == pytest.approx(k, rel=1e-15)
