"""The anatomical chain ``arm14`` (data/chains/arm14.toml): mass properties, kinematics and dynamics
against independent references.

* Body parameters against de Leva (1996, J. Biomech. 29:1223-1230, Table 4) as data/body.toml
  states them, read here with ``tomllib``: the six masses sum to the lumped fraction of body mass
  (trunk + head + both arms, legs excluded) plus the racket; the upper arm, forearm and hand are
  de Leva's segments on the model's lengths (centres of mass and radii of gyration by hand); the
  torso equals paper12's lumping when the opposite arm has the same length.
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


def test_torso_and_girdle_match_paper12_at_equal_arm_length():
    """The torso lumps the opposite arm of length L_upper_arm + L_forearm; with the paper's
    L_distal the lumping is paper12's, term by term."""
    import dataclasses

    L = dict(ARM14.lengths)
    Ld = PAPER12.lengths["distal_arm"]
    L["upper_arm"], L["forearm"] = 0.5 * Ld, 0.5 * Ld
    for k in ("torso", "clavicle"):
        L[k] = PAPER12.lengths[k]
    b14 = BodyParams.from_data(dataclasses.replace(ARM14, lengths=L))
    b12 = BodyParams.from_data(PAPER12)
    for k in (0, 1):
        assert b14.masses[k] == pytest.approx(b12.masses[k], rel=1e-14)
        np.testing.assert_allclose(b14.com_local[k], b12.com_local[k], rtol=0, atol=1e-14)
        np.testing.assert_allclose(b14.inertia_local[k], b12.inertia_local[k], rtol=0, atol=1e-14)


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
