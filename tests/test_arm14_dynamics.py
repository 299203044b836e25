"""The anatomical chain ``arm14`` (data/chains/arm14.toml): mass properties, kinematics and dynamics
against independent references.

* Body parameters against de Leva (1996, J. Biomech. 29:1223-1230, Table 4) as data/body.toml
  states them, read here with ``tomllib``: the six masses sum to the lumped fraction of body mass
  (trunk + head + both arms, legs excluded) plus the racket; the upper arm, forearm and hand are
  de Leva's segments on the model's lengths (centres of mass and radii of gyration by hand); the
  torso's trunk is de Leva's SUPR-MIDH trunk on the hip-to-sternal-notch length (his numbers typed
  here, the whole lumped torso summed by hand), and the torso is otherwise paper12's lumping when
  the opposite arm has the same length.
* Forward kinematics against rotation products written out here (Rz, Rx, Ry of the joint axes of
  the chain file's header), independent of the chain file's reader.
* Analytic Jacobians against central differences of the forward kinematics.
* Inverse dynamics, mass matrix and the elbow's joint wrench against Pinocchio (the exported
  URDF), and against MuJoCo (the exported MJCF).
"""

import tomllib

import numpy as np
import pytest

from servelib import dynamics
from servelib.dynamics import BodyParams
from servelib.kinematics import ChainModel
from servelib.params import data_dir

ARM14 = ChainModel.from_data(chain="arm14")
PAPER12 = ChainModel.from_data()


def _body_toml():
    with open(data_dir() / "body.toml", "rb") as f:
        return tomllib.load(f)


def _v(entry):
    return np.asarray(entry["value"], dtype=float) if isinstance(entry["value"], list) else float(entry["value"])


@pytest.fixture(scope="module")
def body14():
    return BodyParams.from_data(ARM14)


# --------------------------------------------------------------------------------------------------
# Body parameters
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sex,table", [("male", "de_leva"), ("female", "de_leva_female")])
def test_total_mass_is_the_lumped_fraction_of_body_mass(sex, table):
    t = _body_toml()
    M = 72.0
    b = BodyParams.from_data(ARM14, sex=sex, mass=M)
    fr = {s: _v(t[table][s]["mass_fraction"]) for s in ("trunk", "head", "upper_arm", "forearm", "hand")}
    lumped = fr["trunk"] + fr["head"] + 2.0 * (fr["upper_arm"] + fr["forearm"] + fr["hand"])
    assert b.masses.shape == (6,)
    assert b.masses[:5].sum() == pytest.approx(lumped * M, rel=1e-12)
    assert b.masses[5] == pytest.approx(_v(t["racket"]["mass"]), rel=1e-12)
    # the shoulder girdle (scaled with body mass) moves from the trunk into the clavicle body
    m_sg = _v(t["lumping"]["shoulder_girdle_mass"]) * M / _v(t["subject"]["mass"])
    assert b.masses[1] == pytest.approx(m_sg, rel=1e-12)
    for k, s in ((2, "upper_arm"), (3, "forearm"), (4, "hand")):
        assert b.masses[k] == pytest.approx(fr[s] * M, rel=1e-12)


def test_arm_segments_are_de_levas_on_the_model_lengths(body14):
    t = _body_toml()["de_leva"]
    stature = _v(_body_toml()["subject"]["stature"])
    scale = stature / _v(t["reference_stature"])
    for k, s, length in ((2, "upper_arm", ARM14.lengths["upper_arm"]), (3, "forearm", ARM14.lengths["forearm"]),
                         (4, "hand", _v(t["hand"]["length"]) * scale)):
        m = body14.masses[k]
        f, (r_sag, r_trans, r_long) = _v(t[s]["com_fraction"]), _v(t[s]["radii"])
        # the segment hangs along -z from its proximal joint centre
        np.testing.assert_allclose(body14.com_local[k], [0.0, 0.0, -f * length], rtol=0, atol=1e-15)
        # x medio-lateral (transverse radius), y antero-posterior (sagittal), z longitudinal
        expect = m * length**2 * np.diag([r_trans**2, r_sag**2, r_long**2])
        np.testing.assert_allclose(body14.inertia_local[k], expect, rtol=1e-13, atol=0)
    # the arm's segments together: the paper's lumped arm mass
    b12 = BodyParams.from_data(PAPER12)
    assert body14.masses[2] + body14.masses[3] == pytest.approx(b12.masses[2], rel=1e-14)
    # racket identical in its own frame when the chains share heading and normal in hand axes
    assert body14.masses[5] == b12.masses[4]
    assert np.linalg.eigvalsh(body14.inertia_local[5]) == pytest.approx(np.linalg.eigvalsh(b12.inertia_local[4]))


def _about_hip(m, c, I_c):
    """A body's inertia about the torso origin (the hip): I_C + m (|c|^2 E - c c^T)."""
    c = np.asarray(c, float)
    return I_c + m * (c @ c * np.eye(3) - np.outer(c, c))


def _trunk_by_hand(m, length, f_cranial, radii):
    """de Leva's trunk on the hip-to-sternal-notch ``length``: its cranial end at the sternal notch,
    MIDH at the hip, so the CM is (1 - f) length above the hip; central inertia m (r length)^2 with
    the sagittal radius about the antero-posterior y, the transverse about the medio-lateral x."""
    r_sag, r_trans, r_long = radii
    return (m, [0.0, 0.0, (1.0 - f_cranial) * length],
            m * length**2 * np.diag([r_trans**2, r_sag**2, r_long**2]))


#: de Leva 1996 (J. Biomech. 29:1223-1230), Table 4, trunk SUPR-MIDH, typed from the paper's table
#: (checked against a public transcription): length (mm) as the sum of his upper (SUPR-XYPH),
#: middle (XYPH-OMPH) and lower (OMPH-MIDH) trunk, sample stature (mm), mass (% of body mass), CM
#: (% of the length from SUPR), radii of gyration (sagittal, transverse, longitudinal; %).
SUPR_MIDH = {"male": {"parts_mm": (170.7, 215.5, 145.7), "stature_mm": 1741.0, "mass": 43.46, "cm": 44.86,
                      "radii": (37.2, 34.7, 19.1)},
             "female": {"parts_mm": (142.5, 205.3, 181.5), "stature_mm": 1735.0, "mass": 42.57, "cm": 41.51,
                        "radii": (35.7, 33.9, 17.1)}}


@pytest.mark.parametrize("sex, height, mass", [("male", 1.85, 80.0), ("female", 1.70, 60.0)])
def test_torso_trunk_is_de_levas_supr_midh_by_hand(sex, height, mass):
    """arm14's torso (hip to sternal notch) is de Leva's SUPR-MIDH trunk: its length scales with
    stature as his 531.9 / 1741 (man; 529.3 / 1735 woman), its CM lies (1 - 0.4486) L above the hip
    (the fraction is from SUPR, the cranial end) and its inertia is m (r L)^2 with his SUPR-MIDH
    radii. The lumped torso is this trunk + head + the hanging opposite arm - the shoulder girdle
    (data/body.toml, tomllib), summed here about the hip; the paper's 0.50 m CERV-MIDH torso of
    paper12 is untouched."""
    from servelib import body

    t, dl = _body_toml(), SUPR_MIDH[sex]
    table = t["de_leva" if sex == "male" else "de_leva_female"]
    L_supr = sum(dl["parts_mm"]) / 1000.0
    # the data are de Leva's numbers
    sup = table["trunk_supr"]
    assert _v(sup["length"]) == pytest.approx(L_supr, abs=1e-12)
    assert _v(sup["mass_fraction"]) == pytest.approx(dl["mass"] / 100, abs=1e-12)
    assert _v(sup["com_fraction"]) == pytest.approx(dl["cm"] / 100, abs=1e-12)
    np.testing.assert_allclose(_v(sup["radii"]), np.array(dl["radii"]) / 100, rtol=0, atol=1e-12)
    # the man's 1.85 m chain file length is his 531.9 mm at 1741 mm scaled (to the 3 decimals there)
    assert ARM14.lengths["torso"] == pytest.approx(0.5319 * 1.85 / 1.741, abs=5e-4)
    p = body.Player(height=height, mass=mass, sex=sex)
    model = body.player_model(p, chain="arm14")
    Lt = model.lengths["torso"]
    male = SUPR_MIDH["male"]
    per_stature = (L_supr / (dl["stature_mm"] / 1000)) / (sum(male["parts_mm"]) / male["stature_mm"])
    assert Lt == pytest.approx(ARM14.lengths["torso"] * height / 1.85 * per_stature, rel=1e-12)
    b = body.player_body(p, model)

    m_tr = dl["mass"] / 100 * mass
    trunk = _trunk_by_hand(m_tr, Lt, dl["cm"] / 100, np.array(dl["radii"]) / 100)
    # 1 - 0.4486 (man), 1 - 0.4151 (woman): the CM is nearer SUPR, the fraction counted from there
    assert trunk[1][2] == pytest.approx({"male": 0.5514, "female": 0.5849}[sex] * Lt, rel=1e-12)
    if sex == "male":  # the audit's numbers: CM 0.312 m above the hip, long-axis inertia 0.405 kg m^2
        assert trunk[1][2] == pytest.approx(0.3116, abs=1e-4)
        assert trunk[2][2, 2] == pytest.approx(34.768 * (0.191 * 0.565) ** 2, rel=1e-3)
        old_long = 34.768 * (0.169 * 0.50) ** 2  # CERV-MIDH on 0.50 m: 39 % less
        assert 1.0 - old_long / trunk[2][2, 2] == pytest.approx(0.39, abs=0.01)
    # the rest of the torso from data/body.toml (tomllib): head above the sternal notch, the
    # opposite arm straight down from the mirrored shoulder, minus the shoulder girdle
    scale = height / _v(table["reference_stature"])
    Lc = model.lengths["clavicle"]
    parts = [trunk]
    hd = table["head"]
    m_h, lh = _v(hd["mass_fraction"]) * mass, _v(hd["length"]) * scale
    r = _v(hd["radii"])
    parts.append((m_h, [0.0, 0.0, Lt + (1 - _v(hd["com_fraction"])) * lh], m_h * lh**2 * np.diag([r[1]**2, r[0]**2, r[2]**2])))
    l_ua, l_fa = _v(table["upper_arm"]["length"]), _v(table["forearm"]["length"])
    arm = model.lengths["upper_arm"] + model.lengths["forearm"]
    top = 0.0
    for name, ll in (("upper_arm", arm * l_ua / (l_ua + l_fa)), ("forearm", arm * l_fa / (l_ua + l_fa)),
                     ("hand", _v(table["hand"]["length"]) * scale)):
        s_ = table[name]
        m_s, f_s, r = _v(s_["mass_fraction"]) * mass, _v(s_["com_fraction"]), _v(s_["radii"])
        parts.append((m_s, [-Lc, 0.0, Lt - top - f_s * ll], m_s * ll**2 * np.diag([r[1]**2, r[0]**2, r[2]**2])))
        top += ll
    m_sg = _v(t["lumping"]["shoulder_girdle_mass"]) * mass / _v(t["subject"]["mass"])
    r_sg = _v(t["lumping"]["shoulder_girdle_radius"]) * height / _v(t["subject"]["stature"])
    parts.append((-m_sg, [Lc / 2, 0.0, Lt], -np.diag([m_sg * r_sg**2, m_sg * Lc**2 / 12, m_sg * Lc**2 / 12])))
    m = sum(q[0] for q in parts)
    c = sum(q[0] * np.asarray(q[1]) for q in parts) / m
    I_hip = sum(_about_hip(*q) for q in parts)
    assert b.masses[0] == pytest.approx(m, rel=1e-12)
    np.testing.assert_allclose(b.com_local[0], c, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(_about_hip(b.masses[0], b.com_local[0], b.inertia_local[0]), I_hip, rtol=1e-12, atol=1e-12)


def test_torso_and_girdle_match_paper12_at_equal_arm_length():
    """The torso lumps the opposite arm of length L_upper_arm + L_forearm; with the paper's
    lengths the lumping is paper12's, term by term, but for the trunk: de Leva's SUPR-MIDH trunk
    (arm14) in place of the CERV-MIDH one (paper12), both on L_torso with their cranial end at the
    sternal notch (the difference of the two, by hand, about the hip)."""
    import dataclasses

    L = dict(ARM14.lengths)
    Ld = PAPER12.lengths["distal_arm"]
    L["upper_arm"], L["forearm"] = 0.5 * Ld, 0.5 * Ld
    for k in ("torso", "clavicle"):
        L[k] = PAPER12.lengths[k]
    b14 = BodyParams.from_data(dataclasses.replace(ARM14, lengths=L))
    b12 = BodyParams.from_data(PAPER12)
    # the girdle is the same body
    assert b14.masses[1] == pytest.approx(b12.masses[1], rel=1e-14)
    np.testing.assert_allclose(b14.com_local[1], b12.com_local[1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(b14.inertia_local[1], b12.inertia_local[1], rtol=0, atol=1e-14)
    # the torso: the same mass (the two trunks are one segment); first moment and inertia about the
    # hip differ by SUPR-MIDH minus CERV-MIDH on L_torso
    t = _body_toml()["de_leva"]
    M, Lt = _v(_body_toml()["subject"]["mass"]), L["torso"]
    old = _trunk_by_hand(_v(t["trunk"]["mass_fraction"]) * M, Lt, _v(t["trunk"]["com_fraction"]), _v(t["trunk"]["radii"]))
    m = SUPR_MIDH["male"]
    new = _trunk_by_hand(m["mass"] / 100 * M, Lt, m["cm"] / 100, np.array(m["radii"]) / 100)
    assert new[0] == pytest.approx(old[0], rel=1e-14)
    assert b14.masses[0] == pytest.approx(b12.masses[0], rel=1e-14)
    np.testing.assert_allclose(b14.masses[0] * b14.com_local[0],
                               b12.masses[0] * b12.com_local[0] + new[0] * np.asarray(new[1]) - old[0] * np.asarray(old[1]),
                               rtol=0, atol=1e-13)
    np.testing.assert_allclose(_about_hip(b14.masses[0], b14.com_local[0], b14.inertia_local[0]),
                               _about_hip(b12.masses[0], b12.com_local[0], b12.inertia_local[0])
                               + _about_hip(*new) - _about_hip(*old), rtol=0, atol=1e-12)


def test_unknown_body_set_is_an_input_error():
    import dataclasses

    from servelib.errors import InputError

    bad = dataclasses.replace(ARM14, bodies=("torso", "clavicle", "humerus", "forearm", "hand", "racket"))
    with pytest.raises(InputError, match="model.bodies"):
        BodyParams.from_data(bad)


# --------------------------------------------------------------------------------------------------
# Prescribed root (hip) acceleration
# --------------------------------------------------------------------------------------------------
def _states(nj, n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2.0, 2.0, (n, nj)), rng.normal(0.0, 6.0, (n, nj)), rng.normal(0.0, 60.0, (n, nj))


@pytest.mark.parametrize("chain", [PAPER12, ARM14], ids=["paper12", "arm14"])
def test_constant_root_acceleration_equals_gravity_minus_it(chain):
    """Einstein's equivalence for a translating root: a hip accelerating by a constant ``a`` is
    the still hip under gravity ``g - a`` (the total torque), while tau_g stays gravity's."""
    import dataclasses

    b = BodyParams.from_data(chain)
    q, qd, qdd = _states(chain.n_joints, 1700, 3)  # more than one block of the exact path
    a = np.array([0.4, -1.1, 6.5])
    T = dynamics.inverse_dynamics(chain, b, q, qd, qdd, a_root=a)
    T_eq = dynamics.inverse_dynamics(chain, dataclasses.replace(b, g=b.g - a), q, qd, qdd)
    T0 = dynamics.inverse_dynamics(chain, b, q, qd, qdd)
    scale = np.abs(T.tau).max()
    assert np.abs(T.tau - T_eq.tau).max() <= 1e-12 * scale
    np.testing.assert_array_equal(T.tau_g, T0.tau_g)
    np.testing.assert_array_equal(T.tau, T.tau_in + T.tau_g)
    # a per-sample a_root (N, 3) equal to the constant gives the same numbers
    T_rows = dynamics.inverse_dynamics(chain, b, q, qd, qdd, a_root=np.tile(a, (len(q), 1)))
    np.testing.assert_array_equal(T_rows.tau, T.tau)


def test_root_acceleration_shape_is_checked():
    from servelib.errors import InputError

    b = BodyParams.from_data(ARM14)
    q, qd, qdd = _states(14, 4, 0)
    with pytest.raises(InputError, match="a_root"):
        dynamics.inverse_dynamics(ARM14, b, q, qd, qdd, a_root=np.zeros((3, 3)))
    with pytest.raises(InputError, match="a_root"):
        dynamics.inverse_dynamics(ARM14, b, q, qd, qdd, a_root=[0.0, np.nan, 1.0])


# --------------------------------------------------------------------------------------------------
# Forward kinematics against rotation products written out here
# --------------------------------------------------------------------------------------------------
def _chain_toml():
    with open(data_dir() / "chains" / "arm14.toml", "rb") as f:
        return tomllib.load(f)


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _arm14_by_hand(q):
    """The chain file's header, written out: trunk Rz Rx Ry at the hip; girdle Rz Ry(-) at the
    sternal notch (L_torso up); ISB shoulder Rz Ry(-) Rz at the glenohumeral centre (L_clav along
    the clavicle); elbow flexion Rx then pronation Rz at L_upper_arm down the humerus; wrist Rx Ry
    at L_forearm down; grip Rot(palm = +y) Rot(thumb = +x) at L_hand down; head L_rkt on the
    heading (thumb = +x)."""
    L = {k: v["value"] for k, v in _chain_toml()["lengths"].items()}
    hip = np.array([0.0, 0.0, L["hip_height"]])
    R_t = _rz(q[0]) @ _rx(q[1]) @ _ry(q[2])
    sternum = hip + R_t @ [0, 0, L["torso"]]
    R_c = R_t @ _rz(q[3]) @ _ry(-q[4])
    shoulder = sternum + R_c @ [L["clavicle"], 0, 0]
    R_u = R_c @ _rz(q[5]) @ _ry(-q[6]) @ _rz(q[7])
    elbow = shoulder + R_u @ [0, 0, -L["upper_arm"]]
    R_f = R_u @ _rx(q[8]) @ _rz(q[9])
    wrist = elbow + R_f @ [0, 0, -L["forearm"]]
    R_h = R_f @ _rx(q[10]) @ _ry(q[11])
    grip = wrist + R_h @ [0, 0, -L["hand"]]
    R_r = R_h @ _ry(q[12]) @ _rx(q[13])
    head = grip + R_r @ [L["racket"], 0, 0]
    return [R_t, R_c, R_u, R_f, R_h, R_r], [hip, sternum, shoulder, elbow, wrist, grip], head


def test_forward_kinematics_equals_the_hand_built_chain():
    from servelib.kinematics import forward_kinematics

    q = np.random.default_rng(5).uniform(-np.pi, np.pi, (300, 14))  # > SMALL_N: both FK variants
    for Q in (q[:7], q):
        st = forward_kinematics(ARM14, Q)
        for i in range(0, len(Q), 37):
            R, o, head = _arm14_by_hand(Q[i])
            np.testing.assert_allclose(st.R_body[i], np.array(R), rtol=0, atol=1e-14)
            np.testing.assert_allclose(st.o_body[i], np.array(o), rtol=0, atol=1e-14)
            np.testing.assert_allclose(st.r_head_W[i], head, rtol=0, atol=1e-14)
            np.testing.assert_allclose(st.v_rkt_W[i], R[-1][:, 0], rtol=0, atol=1e-14)
            np.testing.assert_allclose(st.n_rkt_W[i], R[-1][:, 1], rtol=0, atol=1e-14)
    assert ARM14.bodies == ("torso", "clavicle", "upper_arm", "forearm", "hand", "racket")
    # zero posture: the anatomical position, arm hanging below the shoulder
    st = forward_kinematics(ARM14, np.zeros(14))
    L = {k: v["value"] for k, v in _chain_toml()["lengths"].items()}
    np.testing.assert_allclose(st.o_body[4] - st.o_body[2], [0, 0, -L["upper_arm"] - L["forearm"]], atol=1e-15)


def test_analytic_jacobians_equal_central_differences(body14):
    from servelib.kinematics import body_point_W, forward_kinematics, point_jacobian, rotational_jacobian, vee

    rng = np.random.default_rng(6)
    eps = 1e-6
    for q in rng.uniform(-np.pi, np.pi, (4, 14)):
        st = forward_kinematics(ARM14, q)
        for k, name in enumerate(ARM14.bodies):
            G = body_point_W(st, name, body14.com_local[k], ARM14.bodies)
            Jv = point_jacobian(ARM14, st, name, G)
            Jw = rotational_jacobian(ARM14, st, name)
            E = np.eye(14) * eps
            sp, sm = forward_kinematics(ARM14, q + E), forward_kinematics(ARM14, q - E)
            Gp = np.array([body_point_W(sp, name, body14.com_local[k], ARM14.bodies)[i] for i in range(14)])
            Gm = np.array([body_point_W(sm, name, body14.com_local[k], ARM14.bodies)[i] for i in range(14)])
            Jv_fd = ((Gp - Gm) / (2 * eps)).T
            Jw_fd = vee((sp.R_body[:, k] - sm.R_body[:, k]) @ st.R_body[k].T / (2 * eps)).T
            # truncation ~eps^2 |d3G|, round-off ~1e-16/eps: both below 1e-8 m/rad
            np.testing.assert_allclose(Jv, Jv_fd, rtol=0, atol=1e-8)
            np.testing.assert_allclose(Jw, Jw_fd, rtol=0, atol=1e-8)
        Jh = point_jacobian(ARM14, st, "racket", st.r_head_W)
        hp = np.array([forward_kinematics(ARM14, q + e).r_head_W for e in np.eye(14) * eps])
        hm = np.array([forward_kinematics(ARM14, q - e).r_head_W for e in np.eye(14) * eps])
        np.testing.assert_allclose(Jh, ((hp - hm) / (2 * eps)).T, rtol=0, atol=1e-8)


# --------------------------------------------------------------------------------------------------
# Pinocchio and MuJoCo on the exported files
# --------------------------------------------------------------------------------------------------
pin = pytest.importorskip("pinocchio")


def _pin_from_urdf(text, gravity):
    pm = pin.buildModelFromXML(text)
    pm.gravity.linear = np.asarray(gravity, float)
    return pm, pm.createData()


@pytest.fixture(scope="module")
def pin14(body14, tmp_path_factory):
    """Pinocchio's model of the URDF that ``servelib model --urdf FILE --chain arm14`` writes."""
    import json
    import subprocess
    import sys

    from servelib import urdf

    out = tmp_path_factory.mktemp("arm14") / "arm14.urdf"
    r = subprocess.run([sys.executable, "-m", "servelib.cli", "model", "--urdf", str(out), "--chain", "arm14"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    mapping = json.loads(urdf.mapping_path(out).read_text())
    assert mapping["chain"] == "arm14"
    assert [j["joint"] for j in mapping["joints"]] == list(range(1, 15))
    assert [j["label"] for j in mapping["joints"]] == list(ARM14.labels)
    pm, pd = _pin_from_urdf(out.read_text(), mapping["gravity"])
    idx = np.array([pm.idx_qs[pm.getJointId(j["urdf_joint"])] for j in mapping["joints"]])
    return pm, pd, idx, out


def test_inverse_dynamics_equals_pinocchio_rnea(body14, pin14):
    pm, pd, idx, _ = pin14
    q, qd, qdd = _states(14, 40, 7)
    T = dynamics.inverse_dynamics(ARM14, body14, q, qd, qdd)
    zero = np.zeros(14)
    for i in range(len(q)):
        x = np.empty((3, pm.nq))
        x[:, idx] = q[i], qd[i], qdd[i]
        tau = pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        tau_g = pin.rnea(pm, pd, x[0], zero, zero)[idx]
        # measured ~6e-16 of the peak; 1e-9 catches any wrong mass, offset or axis
        assert np.abs(T.tau[i] - tau).max() <= 1e-9 * np.abs(tau).max()
        assert np.abs(T.tau_g[i] - tau_g).max() <= 1e-9 * np.abs(tau_g).max()


def test_mass_matrix_equals_pinocchio_crba(body14, pin14):
    pm, pd, idx, _ = pin14
    q = np.random.default_rng(8).uniform(-np.pi, np.pi, (10, 14))
    M = dynamics.mass_matrix(ARM14, body14, q)
    for i in range(len(q)):
        x = np.empty(pm.nq)
        x[idx] = q[i]
        Mp = pin.crba(pm, pd, x)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        Mp = Mp[np.ix_(idx, idx)]
        assert np.abs(M[i] - Mp).max() <= 1e-12 * np.abs(Mp).max()


def _with_root_slider(text):
    """The URDF with three prismatic joints (x, y, z) between the ground and the chain's root."""
    slides = []
    parent = "ground"
    for k, ax in enumerate(("1 0 0", "0 1 0", "0 0 1")):
        slides += [f'  <link name="slide_{k}"/>', f'  <joint name="hip_slide_{k}" type="prismatic">',
                   f'    <parent link="{parent}"/>', f'    <child link="slide_{k}"/>',
                   '    <origin xyz="0 0 0" rpy="0 0 0"/>', f'    <axis xyz="{ax}"/>',
                   '    <limit lower="-10" upper="10" effort="1e6" velocity="1e6"/>', '  </joint>']
        parent = f"slide_{k}"
    head, tail = text.split('  <link name="ground"/>\n', 1)
    tail = tail.replace('<parent link="ground"/>', f'<parent link="{parent}"/>', 1)
    return head + '  <link name="ground"/>\n' + "\n".join(slides) + "\n" + tail


@pytest.mark.parametrize("chain", [PAPER12, ARM14], ids=["paper12", "arm14"])
def test_root_acceleration_equals_pinocchio_with_a_sliding_hip(chain):
    """A hip driven by prescribed prismatic joints (position, velocity and acceleration set in
    Pinocchio): the revolute joints' torques equal inverse_dynamics with a_root = the slides'
    acceleration (the hip's position and velocity do not enter)."""
    from servelib.urdf import chain_to_urdf, joint_name

    b = BodyParams.from_data(chain)
    pm, pd = _pin_from_urdf(_with_root_slider(chain_to_urdf(chain, b)), b.g)
    nj = chain.n_joints
    idx = np.array([pm.idx_qs[pm.getJointId(joint_name(n, chain))] for n in range(1, nj + 1)])
    sl = np.array([pm.idx_qs[pm.getJointId(f"hip_slide_{k}")] for k in range(3)])
    rng = np.random.default_rng(9)
    q, qd, qdd = _states(nj, 12, 10)
    a_root = rng.normal(0.0, 8.0, (12, 3))
    a_root[:, 2] += 12.0  # a vertical hip drive on top
    T = dynamics.inverse_dynamics(chain, b, q, qd, qdd, a_root=a_root)
    T_vert = dynamics.inverse_dynamics(chain, b, q, qd, qdd, a_root=a_root[0] * [0, 0, 1])
    for i in range(len(q)):
        x = np.zeros((3, pm.nq))
        x[:, idx] = q[i], qd[i], qdd[i]
        x[:, sl] = rng.normal(size=3), rng.normal(size=3), a_root[i]
        tau = pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
        assert np.abs(T.tau[i] - tau).max() <= 1e-9 * np.abs(tau).max()
        if i == 0:
            x[:, sl] = 0.0
            x[2, sl[2]] = a_root[0, 2]
            tau = pin.rnea(pm, pd, x[0], x[1], x[2])[idx]
            assert np.abs(T_vert.tau[0] - tau).max() <= 1e-9 * np.abs(tau).max()


def test_mujoco_inverse_and_gravity_equal_servelib(body14):
    mujoco = pytest.importorskip("mujoco")  # noqa: F841
    from servelib import engines

    ch = engines.mujoco_chain(ARM14, body14)
    q, qd, qdd = _states(14, 20, 11)
    q[:, 6] = np.clip(q[:, 6], 0.3, 2.8)  # away from the straight-down arm (joints 6 and 8 collinear)
    T = dynamics.inverse_dynamics(ARM14, body14, q, qd, qdd)
    tau = engines.mujoco_inverse(ch, q, qd, qdd)
    tau_g = engines.mujoco_gravity(ch, q)
    assert np.abs(T.tau - tau).max() <= 1e-9 * np.abs(tau).max()
    assert np.abs(T.tau_g - tau_g).max() <= 1e-9 * np.abs(tau_g).max()
    # the body masses MuJoCo holds are servelib's
    m = ch[0]
    import mujoco as mj

    got = [m.body_mass[mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, b)] for b in ARM14.bodies]
    np.testing.assert_array_equal(got, body14.masses)


# --------------------------------------------------------------------------------------------------
# Interface wrenches and anatomical moments
# --------------------------------------------------------------------------------------------------
def test_interfaces_follow_the_chain_files():
    from servelib import anatomy

    assert anatomy.interfaces(PAPER12) == anatomy.INTERFACES
    assert anatomy.interfaces(ARM14) == {
        "hip": (None, "torso", (1, 2, 3)), "sternum": ("torso", "clavicle", (4, 5)),
        "shoulder": ("clavicle", "upper_arm", (6, 7, 8)), "elbow": ("upper_arm", "forearm", (9, 10)),
        "wrist": ("forearm", "hand", (11, 12)), "grip": ("hand", "racket", (13, 14))}


def test_elbow_wrench_equals_pinocchios_joint_force(body14, pin14):
    """Pinocchio's ``data.f[i]`` after ``rnea`` is the spatial force transmitted through joint ``i``
    to its subtree, in the joint's local frame (origin at the joint): at the elbow flexion joint 9,
    the frame after flexion with its origin at the elbow centre."""
    from servelib import anatomy

    pm, pd, idx, _ = pin14
    q, qd, qdd = _states(14, 15, 12)
    W = anatomy.interface_wrenches(ARM14, body14, q, qd, qdd)
    A = anatomy.anatomical_moments(ARM14, body14, q, qd, qdd)
    jid = pm.getJointId("joint_9")
    for i in range(len(q)):
        x = np.empty((3, pm.nq))
        x[:, idx] = q[i], qd[i], qdd[i]
        pin.rnea(pm, pd, x[0], x[1], x[2])
        f = pd.f[jid]
        R9 = W.R_joint[i, 8]
        M_loc, F_loc = R9.T @ W.moment["elbow"][i], R9.T @ W.force["elbow"][i]
        scale = np.abs(f.angular).max()
        assert np.abs(M_loc - f.angular).max() <= 1e-9 * scale
        assert np.abs(F_loc - f.linear).max() <= 1e-9 * np.abs(f.linear).max()
        # varus = the +y component in the frame after flexion, flexion the +x component
        assert abs(A.elbow_varus[i] - f.angular[1]) <= 1e-9 * scale
        assert abs(A.elbow_flexion[i] - f.angular[0]) <= 1e-9 * scale
    # the moments on joint axes are the joint torques (virtual power, Eq. 29)
    T = dynamics.inverse_dynamics(ARM14, body14, q, qd, qdd)
    pk = np.abs(T.tau).max()
    for got, want in ((A.shoulder_internal_rotation, T.tau[:, 7]), (A.elbow_flexion, T.tau[:, 8]),
                      (A.forearm_pronation, T.tau[:, 9]), (A.wrist_flexion, T.tau[:, 10]),
                      (A.wrist_radial_deviation, -T.tau[:, 11])):
        assert np.abs(got - want).max() <= 1e-12 * pk
    for name, (_, _, joints) in anatomy.interfaces(ARM14).items():
        for n in joints:
            proj = np.einsum("ni,ni->n", W.R_joint[:, n - 1] @ ARM14.joints[n - 1].axis, W.moment[name])
            assert np.abs(proj - T.tau[:, n - 1]).max() <= 1e-12 * pk


def test_static_elbow_varus_by_hand(body14):
    """Arm abducted to the horizontal (joint 7 = 90 deg, humerus along +x), elbow flexed 90 deg
    (forearm forward, +y, flexion axis vertical), wrist and grip at zero: the hand continues the
    forearm and the racket points up (its heading is the thumb = the flexion axis). Holding the
    weight of forearm, hand and racket, the upper arm must push the forearm up, i.e. toward its
    lateral side: a valgus moment, varus = -g sum_k m_k d_k with d_k the forward distance of each
    centre of mass from the elbow (the racket's lies above the grip). Flexion and pronation
    moments vanish (the weight's line meets the vertical flexion axis and the forearm's axis)."""
    from servelib import anatomy

    t = _body_toml()
    q = np.zeros(14)
    q[6], q[8] = np.pi / 2, np.pi / 2
    A = anatomy.anatomical_moments(ARM14, body14, q, np.zeros(14), np.zeros(14))
    Lf, Lh = ARM14.lengths["forearm"], ARM14.lengths["hand"]
    M = _v(t["subject"]["mass"])
    f_fa, f_hd = _v(t["de_leva"]["forearm"]["com_fraction"]), _v(t["de_leva"]["hand"]["com_fraction"])
    l_hd = _v(t["de_leva"]["hand"]["length"]) * _v(t["subject"]["stature"]) / _v(t["de_leva"]["reference_stature"])
    m_fa, m_hd = (_v(t["de_leva"][s]["mass_fraction"]) * M for s in ("forearm", "hand"))
    m_r = _v(t["racket"]["mass"])
    g = -_v(t["gravity"]["g"])[2]
    varus = -g * (m_fa * f_fa * Lf + m_hd * (Lf + f_hd * l_hd) + m_r * (Lf + Lh))
    assert A.elbow_varus[0] == pytest.approx(varus, rel=1e-12)
    assert varus < 0.0  # a valgus moment: the weight pulls the forearm medially (down here)
    assert abs(A.elbow_flexion[0]) <= 1e-12 and abs(A.forearm_pronation[0]) <= 1e-12


def test_static_shoulder_moments_by_hand(body14):
    """The arm held horizontal, abducted (elevation 90 deg in the frontal plane) and forward-flexed
    (plane of elevation 90 deg): the weight of arm and racket (the racket points up, along the
    thumb) acts about the thorax's anterior axis X_t (abducted) or its lateral axis Z_t (forward)
    with the moment sum_k m_k g d_k, d_k the horizontal distance of each centre of mass from the
    shoulder; horizontal adduction and internal rotation moments vanish."""
    from servelib import anatomy

    t = _body_toml()
    q = np.zeros((2, 14))
    q[0, 6] = np.pi / 2
    q[1, 5], q[1, 6] = np.pi / 2, np.pi / 2
    A = anatomy.anatomical_moments(ARM14, body14, q, np.zeros_like(q), np.zeros_like(q))
    L = ARM14.lengths
    Lu, Lf = L["upper_arm"], L["forearm"]
    M = _v(t["subject"]["mass"])
    dl = t["de_leva"]
    f = {s: _v(dl[s]["com_fraction"]) for s in ("upper_arm", "forearm", "hand")}
    m = {s: _v(dl[s]["mass_fraction"]) * M for s in ("upper_arm", "forearm", "hand")}
    l_hd = _v(dl["hand"]["length"]) * _v(t["subject"]["stature"]) / _v(dl["reference_stature"])
    g = -_v(t["gravity"]["g"])[2]
    moment = g * (m["upper_arm"] * f["upper_arm"] * Lu + m["forearm"] * (Lu + f["forearm"] * Lf)
                  + m["hand"] * (Lu + Lf + f["hand"] * l_hd) + _v(t["racket"]["mass"]) * (Lu + Lf + L["hand"]))
    assert np.abs(A.shoulder_horizontal_adduction).max() <= 1e-12
    assert np.abs(A.shoulder_internal_rotation).max() <= 1e-12
    # abducted: the clavicle holds the arm up by a moment about -X_t (posterior); forward: about +Z_t
    np.testing.assert_allclose(A.shoulder_thorax[0], [-moment, 0.0, 0.0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(A.shoulder_thorax[1], [0.0, 0.0, moment], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------------
# Energy balance and the paper's recipe on arm14
# --------------------------------------------------------------------------------------------------
def _cubic(seed):
    c = np.random.default_rng(seed).normal(size=(4, 14))

    def q_of_t(t):
        t = np.asarray(t, float)[:, None]
        return c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3

    def traj(t):
        t = np.asarray(t, float)[:, None]
        return q_of_t(t[:, 0]), c[1] + 2 * c[2] * t + 3 * c[3] * t**2

    def qdd(t):
        return 2 * c[2] + 6 * c[3] * np.asarray(t, float)[:, None]

    return q_of_t, traj, qdd


def test_power_balance_and_kinetic_energy(body14):
    """tau . qd = d(T + V)/dt (energy from the Jacobians, independent of the torque code), and
    T = qd . M qd / 2 with M of the composite-rigid-body algorithm."""
    _, traj, qdd_of_t = _cubic(13)
    t = np.linspace(0.0, 0.5, 61)
    q, qd = traj(t)
    T = dynamics.inverse_dynamics(ARM14, body14, q, qd, qdd_of_t(t))
    pb = dynamics.power_balance(ARM14, body14, traj, t, T.tau)
    assert pb.relative_error <= 1e-8  # 6th-order difference at dt = 0.5 ms: measured ~4e-12
    M = dynamics.mass_matrix(ARM14, body14, q)
    ke = dynamics.kinetic_energy(ARM14, body14, q, qd)
    np.testing.assert_allclose(ke, 0.5 * np.einsum("ni,nij,nj->n", qd, M, qd), rtol=1e-12)


def test_paper_recipe_converges_to_the_exact_path(body14):
    """Finite differences in time and in q (Secs. 5.1-5.2): error O(h^2) on a cubic."""
    q_of_t, traj, qdd_of_t = _cubic(14)
    t = np.linspace(0.0, 0.5, 41)
    q, qd = traj(t)
    T = dynamics.inverse_dynamics(ARM14, body14, q, qd, qdd_of_t(t))
    errs = [np.abs(dynamics.inverse_dynamics_paper(ARM14, body14, q_of_t, t, h=h).tau - T.tau).max()
            for h in (2e-3, 1e-3)]
    assert errs[0] <= 1e-3 * np.abs(T.tau).max()
    assert 3.0 <= errs[0] / errs[1] <= 5.0  # second order


def test_body_split_sums_to_the_torques_with_a_moving_hip(body14):
    q, qd, qdd = _states(14, 30, 15)
    a = np.array([0.0, 0.0, 9.0])
    parts = dynamics.body_torque_split(ARM14, body14, q, qd, qdd, a_root=a)
    total = dynamics.inverse_dynamics(ARM14, body14, q, qd, qdd, a_root=a)
    assert list(parts) == list(ARM14.bodies)
    assert np.abs(sum(p.tau for p in parts.values()) - total.tau).max() <= 1e-12 * np.abs(total.tau).max()
    # the torso is moved by the trunk joints 1-3 only: its share is zero on the others
    assert np.abs(parts["torso"].tau[:, 3:]).max() <= 1e-12 * np.abs(total.tau).max()


def test_moments_at_mer_of_a_design_equal_pinocchios_joint_forces(pin14):
    """The moments set beside Elliott et al. 2003 (at maximal external rotation) on a designed arm14
    swing (man, flat serve, torque law) equal Pinocchio's joint forces (``rnea``, then ``data.f``)
    at the MER sample: the internal-rotation moment is the z component (humeral long axis) of the
    force through joint 8, the varus moment the y component through joint 9 (frame after
    flexion). The hip drive's vertical acceleration a enters Pinocchio as the gravity g - a (the
    same uniform acceleration of every body)."""
    from servelib import anatomy, serve
    from servelib.params import load

    pm, pd, idx, _ = pin14
    req = serve.ServeRequest.from_dict({"ball": {"speed": 50}, "aim": {"target": "T"},
                                        "player": {"height": 1.85, "mass": 80},
                                        "model": {"chain": "arm14", "law": "torque"}})
    d = serve.solve(req)
    r = d.result
    ev = load("laws")
    k = anatomy.mer_sample(r.model, r.q, np.deg2rad(ev.number("events.mer_min_elbow_flexion", "deg")),
                           branch_low=np.deg2rad(ev.number("events.er_branch_low", "deg")))
    assert 0 < k < len(r.t) - 1                      # MER inside the swing, not at an end
    rows = {row["quantity"]: row for row in serve.literature_comparison(d)}
    g0 = pm.gravity.linear.copy()
    try:
        pm.gravity.linear = np.asarray(r.body.g, float) - r.hip.a_root(r.t, float(r.t[-1]))[k]
        x = np.empty((3, pm.nq))
        x[:, idx] = r.q[k], r.qd[k], r.qdd[k]
        pin.rnea(pm, pd, x[0], x[1], x[2])
        ir = pd.f[pm.getJointId("joint_8")].angular[2]
        varus = pd.f[pm.getJointId("joint_9")].angular[1]
    finally:
        pm.gravity.linear = g0
    assert rows["shoulder internal rotation moment at MER"]["model"] == pytest.approx(ir, rel=1e-9, abs=1e-9)
    assert rows["elbow varus moment at MER"]["model"] == pytest.approx(varus, rel=1e-9, abs=1e-9)
    assert rows["shoulder internal rotation moment at MER"]["event"] == "MER"
    assert rows["shoulder internal rotation moment at MER"]["model_time_before_impact_s"] == pytest.approx(
        r.t[-1] - r.t[k])
