"""servelib.anatomy: inter-segment moments against the joint torques of servelib.dynamics (virtual
power: tau_j = n_j . M at the joints of each interface) and against Pinocchio's joint wrenches
(rnea's data.f, an independent Newton-Euler recursion), at random states."""

import numpy as np
import pinocchio as pin
import pytest

from servelib import anatomy, dynamics, urdf
from servelib.kinematics import ChainModel, forward_kinematics

RNG = np.random.default_rng(20261215)


@pytest.fixture(scope="module")
def model():
    return ChainModel.from_data()


@pytest.fixture(scope="module")
def body(model):
    return dynamics.BodyParams.from_data(model)


@pytest.fixture(scope="module")
def states():
    n = 40
    return (RNG.uniform(-np.pi, np.pi, (n, 12)), RNG.normal(0.0, 20.0, (n, 12)), RNG.normal(0.0, 500.0, (n, 12)))


def test_joint_torques_are_axis_projections_of_the_interface_moments(model, body, states):
    q, qd, qdd = states
    W = anatomy.interface_wrenches(model, body, q, qd, qdd)
    tau = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    axes = forward_kinematics(model, q).axis_W
    scale = np.abs(tau).max()
    for name, (_, _, joints) in anatomy.INTERFACES.items():
        for j in joints:
            proj = np.einsum("ni,ni->n", axes[:, j - 1], W.moment[name])
            # two different implementations of the same sums: rounding of ~1e4 N m terms
            assert np.max(np.abs(proj - tau[:, j - 1])) < 1e-10 * scale, (name, j)


def test_interface_wrenches_match_pinocchio_joint_forces(model, body, states):
    q, qd, qdd = states
    pm = pin.buildModelFromXML(urdf.chain_to_urdf(model, body))
    pm.gravity.linear = np.asarray(body.g, float)
    pd = pm.createData()
    idx = np.array([pm.idx_qs[pm.getJointId(urdf.joint_name(n))] for n in range(1, 13)])
    W = anatomy.interface_wrenches(model, body, q, qd, qdd)
    # the wrench through the last joint of each interface acts on the distal body's subtree
    last = {name: joints[-1] for name, (_, _, joints) in anatomy.INTERFACES.items()}
    x = np.empty((3, 12))
    err_m, err_f, ref = 0.0, 0.0, 0.0
    for i in range(q.shape[0]):
        x[:, idx] = q[i], qd[i], qdd[i]
        pin.rnea(pm, pd, x[0], x[1], x[2])
        pin.forwardKinematics(pm, pd, x[0])    # oMi (rnea leaves it alone)
        for name, j in last.items():
            jid = pm.getJointId(urdf.joint_name(j))
            Rw = pd.oMi[jid].rotation
            f = pd.f[jid]                          # local frame of joint jid, about its origin
            err_m = max(err_m, np.max(np.abs(Rw @ f.angular - W.moment[name][i])))
            err_f = max(err_f, np.max(np.abs(Rw @ f.linear - W.force[name][i])))
            ref = max(ref, np.max(np.abs(W.moment[name][i])))
    assert err_m < 1e-10 * ref and err_f < 1e-10 * ref


def test_anatomical_components_reproduce_the_joint_torques_where_the_axes_coincide(model, body, states):
    """IR moment = -tau6 (the humeral long axis is the theta6 axis); horizontal adduction = tau5 at
    the sternum only if the shoulder moment were the same, so here: the thorax components have the
    shoulder moment's norm; at theta10 = 0 the wrist flexion moment is tau9 (hand y = forearm y)."""
    q, qd, qdd = (a.copy() for a in states)
    q[:, 9] = 0.0
    A = anatomy.anatomical_moments(model, body, q, qd, qdd)
    tau = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    W = anatomy.interface_wrenches(model, body, q, qd, qdd)
    s = np.abs(tau).max()
    assert np.max(np.abs(A.shoulder_internal_rotation + tau[:, 5])) < 1e-10 * s
    assert np.max(np.abs(A.lumped_elbow - tau[:, 6])) < 1e-10 * s
    assert np.max(np.abs(A.wrist_flexion - tau[:, 8])) < 1e-10 * s
    assert np.max(np.abs(A.wrist_radial_deviation - tau[:, 9])) < 1e-10 * s
    assert np.allclose(np.linalg.norm(A.shoulder_thorax, axis=1), np.linalg.norm(W.moment["shoulder"], axis=1),
                       rtol=1e-12, atol=1e-12 * s)


def test_bad_shapes_raise(model, body):
    with pytest.raises(ValueError, match="share a shape"):
        anatomy.interface_wrenches(model, body, np.zeros((2, 12)), np.zeros((3, 12)), np.zeros((2, 12)))


# --------------------------------------------------------------------------------------------------
# Maximal external rotation, measured as Fleisig et al. measure it (forearm about the humerus,
# relative to the trunk), against rotation products written out here
# --------------------------------------------------------------------------------------------------
ARM14 = ChainModel.from_data(chain="arm14")


def _R(axis, a):
    c, s = np.cos(a), np.sin(a)
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _arm14_by_hand(q_deg):
    """Trunk anterior axis, humerus and forearm directions (world) of arm14 from the joint axes of
    its file header (1 +z, 2 +x, 3 +y, 4 +z, 5 -y, 6 +z, 7 -y, 8 +z, 9 +x, 10 +z; the hanging
    segments point -z), and the thumb (+x of the hand at zero)."""
    q = np.deg2rad(q_deg)
    axes = [("z", 1), ("x", 1), ("y", 1), ("z", 1), ("y", -1), ("z", 1), ("y", -1), ("z", 1), ("x", 1), ("z", 1),
            ("x", 1), ("y", 1)]
    R, frames = np.eye(3), []
    for (ax, sg), a in zip(axes, q[:12]):
        R = R @ _R(ax, sg * a)
        frames.append(R)
    down = np.array([0.0, 0.0, -1.0])
    return frames[2] @ [0, 1, 0], frames[7] @ down, frames[9] @ down, frames[11] @ [1, 0, 0]


def _er_by_hand(anterior, h, f):
    fp = f - (f @ h) * h
    r0 = anterior - (anterior @ h) * h
    r0 /= np.linalg.norm(r0)
    return np.rad2deg(np.arctan2(fp @ np.cross(h, r0), fp @ r0))


def test_trunk_referenced_external_rotation_of_static_poses_by_hand():
    """Arm abducted 90 deg in the frontal plane, elbow flexed 90 deg: the forearm points forward at
    joint 8 = 0 (ER 0), up at joint 8 = -90 (ER 90) and back-and-up at -172 (ER 172), whatever the
    trunk does (trunk-referenced). With the shoulder girdle protracted 20 and elevated 30 deg the
    ISB angle of joint 8 (relative to the girdle) no longer equals the trunk-referenced ER: the
    value is then the projection written out here."""
    for q8, want in ((0.0, 0.0), (-90.0, 90.0), (-172.0, 172.0)):
        for trunk in ((0, 0, 0), (40, -15, 20)):
            q = np.zeros(14)
            q[:3] = trunk
            q[6], q[7], q[8] = 90.0, q8, 90.0
            er, s = anatomy.trunk_external_rotation(ARM14, np.deg2rad(q)[None])
            assert np.rad2deg(er[0]) == pytest.approx(want, abs=1e-9)
            assert s[0] == pytest.approx(1.0, abs=1e-12)   # forearm normal to the humerus
    q = np.zeros(14)
    q[3], q[4], q[6], q[7], q[8] = 20.0, 30.0, 90.0, -172.0, 90.0
    want = _er_by_hand(*_arm14_by_hand(q)[:3])
    er, _ = anatomy.trunk_external_rotation(ARM14, np.deg2rad(q)[None])
    assert np.rad2deg(er[0]) == pytest.approx(want % 360.0, abs=1e-9)
    assert abs(want % 360.0 - 172.0) > 3.0          # the girdle moves the trunk-referenced angle


def test_mer_of_a_hand_made_swing_is_at_its_known_instant():
    """A swing whose external rotation peaks at a known sample: arm abducted 90 deg, elbow flexed
    90 deg, joint 8 = -(120 + 60 exp(-((s - 0.37)/0.1)^2)) deg, so ER = -joint 8 peaks at s = 0.37
    (sample 37 of 101) with 180 deg; the trunk turns and tilts meanwhile (rigidly carrying the
    shoulder) and the elbow straightens to 5 deg at the end, where the angle is undefined and a
    straight elbow's noise must not be taken for MER."""
    s = np.linspace(0.0, 1.0, 101)
    q = np.zeros((s.size, 14))
    q[:, 0], q[:, 1], q[:, 2] = 40 * np.sin(3 * s), -20 * s, 25 * s ** 2
    q[:, 6] = 90.0
    q[:, 7] = -(120.0 + 60.0 * np.exp(-((s - 0.37) / 0.1) ** 2))
    q[:, 8] = np.where(s < 0.9, 90.0, 90.0 - 850.0 * (s - 0.9))
    q[-3:, 7] = [-330.0, 10.0, -200.0]    # straight-elbow samples with arbitrary rotation
    er, sin_elbow = anatomy.trunk_external_rotation(ARM14, np.deg2rad(q))
    ok = s < 0.9
    np.testing.assert_allclose(np.rad2deg(er[ok]), -q[ok, 7], atol=1e-9)
    assert anatomy.mer_sample(ARM14, np.deg2rad(q), np.deg2rad(20.0)) == 37
    with pytest.raises(Exception, match="maximal external rotation is undefined"):
        anatomy.mer_sample(ARM14, np.deg2rad(q[-2:]), np.deg2rad(20.0))


def test_forearm_zero_is_palm_forward_and_its_range_is_80_each_side_of_thumb_up():
    """The hanging arm with the elbow flexed 90 deg (forearm forward, +y), by hand: ISB pronation 0
    is the anatomical position's palm forward, which here is palm up (full supination), thumb lateral
    (+x, a right hand); +90 turns the thumb up (the clinical neutral, palm medial). The chain file's
    range (read here with tomllib) is AAOS's 80 deg of supination and of pronation from that neutral:
    at each limit the thumb is 80 deg from vertical, lateral at the supination end, the palm facing
    down at the pronation end. The hand frame's thumb is +x and palm +y (data/chains/arm14.toml)."""
    import tomllib

    from servelib.params import data_dir

    lim = tomllib.loads((data_dir() / "chains" / "arm14.toml").read_text())["limits"]
    lo, hi = lim["lower"]["value"][9], lim["upper"]["value"][9]
    b = list(ARM14.bodies)
    for q10 in (0.0, 90.0, lo, hi):
        q = np.zeros(14)
        q[8], q[9] = 90.0, q10
        st = forward_kinematics(ARM14, np.deg2rad(q)[None])
        R = st.R_body[0, b.index("hand")]
        a = np.deg2rad(q10)
        np.testing.assert_allclose(R[:, 0], [np.cos(a), 0.0, np.sin(a)], atol=1e-12)   # thumb
        np.testing.assert_allclose(R[:, 1], [-np.sin(a), 0.0, np.cos(a)], atol=1e-12)  # palm normal
    up = lambda q10: np.rad2deg(np.arccos(np.sin(np.deg2rad(q10))))  # noqa: E731  thumb from vertical
    assert up(lo) == pytest.approx(80.0, abs=1e-9) and up(hi) == pytest.approx(80.0, abs=1e-9)
    assert np.cos(np.deg2rad(lo)) > 0 > np.cos(np.deg2rad(hi))   # thumb lateral at supination, medial at pronation
