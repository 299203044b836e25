"""The anatomical chain ``arm14`` through the serve stages: IK, trajectory laws, scaling, mirror.

References, each independent of the code under test:

* grip angles: closed forms of the racket heading and face normal in the hand's (fingers, thumb,
  palm) basis, and paper12's forward kinematics read in its own hand basis (the same geometric
  meaning of joints 13, 14 and of paper12's theta11, theta12);
* IK: the constraints themselves (head position and face normal by forward kinematics against the
  targets, to data/ik.toml's tolerances), the ranges of motion of data/chains/arm14.toml and the hip
  bounds (at or above standing, at most the jump above it);
* preparation posture: the racket-drop margins of the chain file by forward kinematics;
* trajectory laws: the boundary conditions evaluated from each law's own path (q(0), q(T), and
  J(q(T)) qdot(T) with a Jacobian built here from central differences of the forward kinematics),
  the ranges of motion and speed caps sampled densely;
* dimensional analysis: lengths x k, masses x m scale the inertial torques by m k^2 and the
  gravitational ones by m k (both chains);
* mirror symmetry: the reflection x -> -x of a left-hander, against the mirrored targets and the
  right-hander's torques.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from servelib import aero, body, dynamics, ik, laws, serve, trajectory
from servelib.kinematics import ChainModel, forward_kinematics, load_chain
from servelib.laws.common import LIMIT_ATOL
from servelib.params import load

ARM14 = ChainModel.from_data(chain="arm14")
SPEC = load_chain("arm14")
LAW_NAMES = ("paper", "min_jerk", "effort", "torque")


@pytest.fixture(scope="module")
def postures():
    """Impact postures of the three physics-mode serves on arm14."""
    return ik.solve_serves(ARM14, aero.serve_launches("physics"), ik.IKParams.for_model(ARM14))


@pytest.fixture(scope="module")
def tp():
    return trajectory.TrajectoryParams.for_model(ARM14)


@pytest.fixture(scope="module")
def swings(postures, tp):
    """``{(serve, law): LawResult}`` for every law and serve (each law's own T)."""
    out = {}
    for s, P in postures.items():
        b = dynamics.BodyParams.from_data(P.model)
        st = laws.LawSettings.from_data(P.model, traj=tp)
        for law in LAW_NAMES:
            out[s, law] = laws.plan(law, P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, traj=tp, body=b,
                                    settings=st)
    return out


def _chain_toml() -> dict:
    """data/chains/arm14.toml read with tomllib (not through servelib.params)."""
    import tomllib

    from servelib.params import data_dir

    return tomllib.loads((data_dir() / "chains" / "arm14.toml").read_text())


def _stated_posture() -> dict:
    """``{joint number: (name, deg)}`` of the chain file's [ik.inputs] / [ik.input_joints]."""
    raw = _chain_toml()["ik"]
    return {raw["input_joints"][k]["value"]: (k, v["value"]) for k, v in raw["inputs"].items()}


def _hand_basis(state, model, fingers, thumb, palm):
    R = state.R_body[model.bodies.index("hand")]
    return np.stack([R @ fingers, R @ thumb, R @ palm])


# -- data ---------------------------------------------------------------------------------------------
def test_inputs_have_one_entry_per_joint():
    p, t = ik.IKParams.for_model(ARM14), trajectory.TrajectoryParams.for_model(ARM14)
    s = laws.LawSettings.from_data(ARM14)
    assert p.n_joints == t.n_joints == s.n_joints == 14
    raw = _chain_toml()
    stated = sorted(e["value"] for e in raw["ik"]["input_joints"].values())
    assert p.fixed == tuple(sorted(stated + [13, 14])) and list(np.flatnonzero(~t.free) + 1) == [13, 14]
    grip = np.deg2rad(SPEC.array("grip.design", "deg", (2,)))
    np.testing.assert_array_equal(p.q_ref[12:], grip)
    np.testing.assert_array_equal(t.q_initial[12:], grip)
    assert np.all(np.isfinite(s.speed_cap[:12])) and np.all(np.isinf(s.speed_cap[12:]))
    assert sorted(j for g in s.groups.values() for j in g) == list(range(1, 15))


def test_speed_mapping_and_caps():
    """Fleisig et al. 2003's motions map to the ISB joints; the caps are cap_factor x their means."""
    t, s = trajectory.TrajectoryParams.for_model(ARM14), laws.LawSettings.from_data(ARM14)
    joints = {k: v[1] for k, v in t.physiology.items()}
    assert joints == {"elbow_extension": (9,), "wrist_flexion": (11,), "shoulder_internal_rotation": (8,),
                      "upper_torso_rotation": (1,), "trunk_tilt": (2, 3)}
    f = 1.9
    assert s.speed_cap[8] == pytest.approx(f * np.deg2rad(1510.0), rel=1e-12)
    assert s.speed_cap[10] == pytest.approx(f * np.deg2rad(1950.0), rel=1e-12)
    assert s.speed_cap[7] == s.speed_cap[9] == pytest.approx(f * np.deg2rad(2420.0), rel=1e-12)
    assert s.speed_cap[11] == s.speed_cap[10]
    np.testing.assert_allclose(s.speed_cap[3:7], np.deg2rad(1500.0), rtol=1e-12)


def test_grip_angles_have_paper12s_meaning():
    """alpha = 50 turns the heading 50 deg from the thumb toward the fingers; beta = 30 tilts the face
    normal 30 deg out of the palm normal toward the wrist: closed form on arm14, and the same
    components in paper12's hand basis (fingers +x, thumb +y, palm -z) at its theta11, theta12."""
    a, b = np.deg2rad(SPEC.array("grip.design", "deg", (2,)))
    q = np.zeros(14)
    q[12:] = a, b
    s = forward_kinematics(ARM14, q)
    B = _hand_basis(s, ARM14, np.array([0, 0, -1.0]), ARM14.thumb, ARM14.palm)   # rows f, t, p (world)
    h, n = B @ s.v_rkt_W, B @ s.n_rkt_W
    np.testing.assert_allclose(h, [np.sin(a), np.cos(a), 0.0], atol=1e-15)
    np.testing.assert_allclose(n, [-np.sin(b) * np.cos(a), np.sin(b) * np.sin(a), np.cos(b)], atol=1e-15)
    assert np.degrees(np.arccos(h[0])) == pytest.approx(40.0, abs=1e-9)      # shaft 40 deg off the forearm
    p12 = ChainModel.from_data()
    q12 = np.zeros(12)
    q12[10:] = a, b
    s12 = forward_kinematics(p12, q12)
    B12 = _hand_basis(s12, p12, np.array([1.0, 0, 0]), p12.thumb, p12.palm)
    np.testing.assert_allclose(B12 @ s12.v_rkt_W, h, atol=1e-15)
    np.testing.assert_allclose(B12 @ s12.n_rkt_W, n, atol=1e-15)


def test_preparation_is_a_racket_drop_inside_the_limits():
    t, p = trajectory.TrajectoryParams.for_model(ARM14), ik.IKParams.for_model(ARM14)
    margin = np.deg2rad(SPEC.number("preparation.design.limit_margin", "deg"))
    q = t.q_initial
    free = t.free
    assert np.all(q[free] - p.lower[free] >= margin - 1e-12) and np.all(p.upper[free] - q[free] >= margin - 1e-12)
    s = forward_kinematics(ARM14, q)
    pts = s.points()
    head, wrist, shoulder = pts["head"], pts["wrist"], pts["shoulder"]
    assert wrist[2] - head[2] >= SPEC.number("preparation.design.head_below_wrist", "m")
    assert shoulder[1] - head[1] >= SPEC.number("preparation.design.head_behind_shoulder", "m")
    assert head[1] < pts["sternum"][1]                       # behind the back, not beside it
    assert np.rad2deg(q[8]) == 104.0 and np.rad2deg(q[7]) <= -172.0 + 5.0 + 1e-9   # Fleisig et al. 2003


# -- IK -----------------------------------------------------------------------------------------------
def test_ik_reaches_the_targets_within_the_ranges(postures):
    p = ik.IKParams.for_model(ARM14)
    standing = float(ARM14.r_hip_B[2])
    jump = SPEC.number("ik.hip.upper_above_standing", "m")
    assert len(postures) == 3
    for P in postures.values():
        r = P.ik
        s = forward_kinematics(P.model, r.q)            # the chain at the solved hip, evaluated afresh
        assert np.linalg.norm(s.r_head_W - r.r_target_B) <= p.tol_position
        assert 1.0 - s.n_rkt_W @ r.n_target_W <= p.tol_normal
        assert np.all(r.q >= p.lower - 1e-12) and np.all(r.q <= p.upper + 1e-12)
        assert standing - 1e-12 <= r.hip_height <= standing + jump + 1e-12
        np.testing.assert_array_equal(r.q[12:], p.q_ref[12:])
        assert r.q.shape == (14,)


def test_ik_holds_the_stated_trunk_and_wrist(postures):
    """The trunk (joints 1-3) and the wrist (11, 12) at impact are the chain file's stated values
    (read with tomllib), exactly: the IK does not vary them; the racket head and face still meet
    their targets by forward kinematics, evaluated afresh."""
    stated = _stated_posture()
    assert sorted(stated) == [1, 2, 3, 11, 12]
    p = ik.IKParams.for_model(ARM14)
    for P in postures.values():
        for j, (name, deg) in stated.items():
            assert P.ik.q[j - 1] == np.deg2rad(deg), name
        s = forward_kinematics(P.model, P.ik.q)
        assert np.linalg.norm(s.r_head_W - P.ik.r_target_B) <= p.tol_position
        assert 1.0 - s.n_rkt_W @ P.ik.n_target_W <= p.tol_normal


def test_a_stated_wrist_replaces_the_chains(postures):
    """A posture given in place of the chain's (wrist extended 20 deg, ulnar 5 deg) is held exactly
    and the others stay the file's; the targets are met by forward kinematics."""
    P0 = postures["flat"]
    p = ik.IKParams.for_model(ARM14, posture={"wrist_flexion": -20.0, "wrist_deviation": 5.0})
    r = ik.solve_impact_posture(ARM14, P0.impact_point_B, P0.racket.n_face_W, p)
    assert np.rad2deg(r.q[10]) == pytest.approx(-20.0, abs=1e-12)
    assert np.rad2deg(r.q[11]) == pytest.approx(5.0, abs=1e-12)
    for j, (_, deg) in _stated_posture().items():
        if j <= 3:
            assert r.q[j - 1] == np.deg2rad(deg)
    s = forward_kinematics(ik.model_at_hip(ARM14, r.hip_height), r.q)
    assert np.linalg.norm(s.r_head_W - P0.impact_point_B) <= p.tol_position
    assert 1.0 - s.n_rkt_W @ P0.racket.n_face_W <= p.tol_normal


@pytest.mark.parametrize("name, value, nearest_designs", [("wrist_deviation", 45.0, True),
                                                          ("trunk_lateral_tilt", -50.0, True),
                                                          ("wrist_flexion", 95.0, False)])
def test_a_posture_outside_its_range_is_refused_with_the_nearest(name, value, nearest_designs, tmp_path):
    """A request's posture angle outside its joint's range of motion (the chain file's [limits], read
    with tomllib) is refused naming the key, the range and the nearest allowed value; the nearest
    then designs (min-jerk law) and ends there, or, where the chain cannot reach the contact with it
    (the wrist flexed 80 deg), its refusal names a posture that does, and that one designs. The
    command line refuses the out-of-range value with status 2 and leaves no folder behind."""
    import re

    from servelib import cli
    from servelib.errors import InputError, SolverError

    raw = _chain_toml()
    j = raw["ik"]["input_joints"][name]["value"]
    lo, hi = raw["limits"]["lower"]["value"][j - 1], raw["limits"]["upper"]["value"][j - 1]
    near = min(max(value, lo), hi)
    tables = {"ball": {"speed": 45.0}, "aim": {"target": "T"}, "model": {"chain": "arm14", "law": "min_jerk"}}
    with pytest.raises(InputError) as exc:
        serve.ServeRequest.from_dict({**tables, "posture": {name: value}})
    msg = str(exc.value)
    assert f"posture.{name} = {value:g} deg" in msg and f"[{lo:g}, {hi:g}] deg" in msg
    m = re.search(rf"the nearest allowed is posture\.{name} = ([-0-9.e+]+) deg", msg)
    assert m and float(m.group(1)) == near
    req = serve.ServeRequest.from_dict({**tables, "posture": {name: float(m.group(1))}})
    if nearest_designs:
        d, want = serve.solve(req), near
    else:
        with pytest.raises(SolverError) as exc:
            serve.solve(req)
        f = re.search(rf"posture\.{name} = ([-0-9.e+]+) deg designs \(--posture {name}=\1;", str(exc.value))
        assert f, str(exc.value)
        want = float(f.group(1))
        base = raw["ik"]["inputs"][name]["value"]
        assert min(base, near) <= want <= max(base, near) and want != near
        d = serve.solve(serve.ServeRequest.from_dict({**tables, "posture": {name: want}}))
    assert np.rad2deg(d.result.q[-1, j - 1]) == pytest.approx(want, abs=1e-9)
    e = serve.results(d)["impact_posture_inputs"][f"theta{j}"]
    assert (e["name"], e["stated_by"], e["origin"]) == (name, "request", "request")
    row = next(ln for ln in serve.design_tables_markdown(d).splitlines() if ln.startswith(f"| q{j} "))
    assert row.endswith("| input (request) |")
    out = tmp_path / "refused"
    assert cli.main(["serve", "--speed", "45", "--chain", "arm14", "--posture", f"{name}={value:g}",
                     "--out", str(out), "--no-figures", "--no-recording"]) == 2
    assert not out.exists()


def test_posture_inputs_are_refused_on_a_chain_without_them():
    from servelib.errors import InputError

    with pytest.raises(InputError, match="states no posture inputs"):
        serve.ServeRequest.from_dict({"ball": {"speed": 40.0}, "posture": {"wrist_flexion": 10.0}})
    with pytest.raises(InputError, match="unknown key posture.elbow"):
        serve.ServeRequest.from_dict({"ball": {"speed": 40.0}, "model": {"chain": "arm14"},
                                      "posture": {"elbow": 10.0}})


def test_ik_hip_never_crouches(postures):
    """A contact 0.6 m below the physics one (the hip would go below standing to keep the arm's
    reference): the hip stops at its standing-height bound, which binds (positive KKT multiplier),
    and the arm bends instead; the head still reaches the target."""
    p = ik.IKParams.for_model(ARM14)
    assert p.hip_lower == float(ARM14.r_hip_B[2])
    P = postures["flat"]
    target = P.impact_point_B - np.array([0, 0, 0.6])
    r = ik.solve_impact_posture(ARM14, target, P.racket.n_face_W, p)
    assert r.hip_height == pytest.approx(p.hip_lower, abs=p.tol_active_hip)
    hip = [b for b in r.active_bounds if b.variable == ik.HIP_VARIABLE]
    assert len(hip) == 1 and hip[0].side == "lower" and hip[0].multiplier > 0
    s = forward_kinematics(ik.model_at_hip(ARM14, r.hip_height), r.q)
    assert np.linalg.norm(s.r_head_W - target) <= p.tol_position


# -- trajectory laws ----------------------------------------------------------------------------------
def _fd_head_jacobian(model, q, h=1e-6):
    J = np.empty((3, q.size))
    for j in range(q.size):
        e = np.zeros(q.size)
        e[j] = h
        J[:, j] = (forward_kinematics(model, q + e).r_head_W - forward_kinematics(model, q - e).r_head_W) / (2 * h)
    return J


@pytest.mark.parametrize("law", LAW_NAMES)
def test_laws_meet_the_boundary_conditions(postures, tp, swings, law):
    for s, P in postures.items():
        r = swings[s, law]
        q, qd, _ = r.evaluate(np.array([0.0, r.T]))
        np.testing.assert_allclose(q[0], tp.q_initial, atol=1e-9)
        np.testing.assert_allclose(q[1], P.ik.q, atol=1e-9)
        v = _fd_head_jacobian(P.model, q[1]) @ qd[1]
        v_t = P.racket.v_racket_W
        assert np.linalg.norm(v - v_t) <= 1e-6 * np.linalg.norm(v_t)     # finite-difference Jacobian
        assert np.max(np.abs(r.residual_v)) <= 1e-8 * np.linalg.norm(v_t)
        np.testing.assert_allclose(q[:, 12:], np.broadcast_to(tp.q_initial[12:], (2, 2)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("law", ("effort", "torque"))
def test_limit_enforcing_laws_stay_inside_ranges_and_caps(postures, swings, law):
    """The effort and torque laws bound every control point: ranges and speed caps hold for all t."""
    s_ = laws.LawSettings.from_data(ARM14)
    for s in postures:
        r = swings[s, law]
        q, qd, _ = r.evaluate(np.linspace(0.0, r.T, 3001))
        assert np.all(q >= s_.lower - LIMIT_ATOL) and np.all(q <= s_.upper + LIMIT_ATOL)
        assert np.all(np.abs(qd) <= s_.speed_cap + LIMIT_ATOL)


def test_torque_law_bounds_the_trunk_referenced_external_rotation(postures, tp, swings):
    """Fleisig et al. 2003 measure external rotation as the forearm about the humerus relative to
    the trunk; the ISB joint-8 range is in the girdle's frame. The torque law bounds the measured
    angle: sampled on 3001 points (not the law's Gauss nodes) wherever the elbow is flexed enough
    to define it, it stays within 0.05 deg of the bound (between nodes the bound is not imposed),
    and the same serve with the bound lifted goes past it, so the bound is what holds it."""
    from servelib import anatomy

    s_ = laws.LawSettings.from_data(ARM14, traj=tp)
    assert np.rad2deg(s_.er_max) == pytest.approx(
        load("laws").number("limits.external_rotation_factor", "1")
        * load("literature").number("fleisig2003.posture.max_external_rotation", "deg"), rel=1e-12)
    P, r = postures["flat"], swings["flat", "torque"]
    q = r.evaluate(np.linspace(0.0, r.T, 3001))[0]
    er, sin_e = anatomy.trunk_external_rotation(ARM14, q, branch_low=s_.er_branch_low)
    flexed = sin_e >= np.sin(s_.er_min_elbow_flexion)
    assert np.rad2deg(er[flexed].max() - s_.er_max) < 0.05
    free = dataclasses.replace(s_, er_max=np.inf)
    b = dynamics.BodyParams.from_data(P.model)
    r0 = laws.plan("torque", P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, traj=tp, body=b, settings=free)
    q0 = r0.evaluate(np.linspace(0.0, r0.T, 3001))[0]
    er0, s0 = anatomy.trunk_external_rotation(ARM14, q0, branch_low=s_.er_branch_low)
    assert np.rad2deg(er0[s0 >= np.sin(s_.er_min_elbow_flexion)].max() - s_.er_max) > 2.0
    assert r.info["er_violation"] <= s_.er_atol and r0.info["er_violation"] == 0.0


def test_external_rotation_rows_are_the_derivative_along_the_control_points(postures, tp):
    """The torque law's linearised bound (d er / d q by differences on q, chained through the spline
    basis) against a central difference of the angle along a random direction of the control points."""
    from servelib.laws import effort
    from servelib.laws.common import ExternalRotationBound

    P = postures["flat"]
    s_ = laws.LawSettings.from_data(ARM14, traj=tp)
    b = dynamics.BodyParams.from_data(P.model)
    qI, qF, v, J, free = laws.common.check_inputs(P.model, tp.q_initial, P.ik.q, P.racket.v_racket_W, tp.free)
    qp, x, _, _ = effort.solve_effort(P.model, b, qI, qF, v, J, free, 0.3, s_.torque_segments, s_)
    er = ExternalRotationBound(P.model, qp, s_)
    G, h = er.rows(x)
    d = np.random.default_rng(3).standard_normal(x.size)
    eps = 1e-6
    (ep, sin_e), (em, _) = er.angle(x + eps * d), er.angle(x - eps * d)
    fd = (ep - em) / (2 * eps)
    ok = sin_e >= np.sin(0.5 * s_.er_min_elbow_flexion)       # where the bound is linearised
    assert ok.sum() > 10 and np.all(G[~ok] == 0.0)
    np.testing.assert_allclose(G[ok] @ d, fd[ok], rtol=1e-4, atol=1e-6 * np.max(np.abs(fd[ok])))
    # the bound rows say er + G (x' - x) <= er_max
    np.testing.assert_allclose(h[ok] - G[ok] @ x, s_.er_max - er.angle(x)[0][ok], atol=1e-12)
    # the effort law meets the bound too (sequential linearisation), within its tolerance
    assert er.violation(x) <= s_.er_atol


@pytest.mark.parametrize("law", ("paper", "min_jerk"))
def test_kinematic_laws_end_inside_the_ranges(postures, swings, law):
    """The paper's cubic and the minimum-jerk quintic constrain only their ends (Sec. 4): both ends
    lie inside the ranges; the path between may leave them (serve.swing_outside_rom reports it)."""
    s_ = laws.LawSettings.from_data(ARM14)
    for s in postures:
        r = swings[s, law]
        q = r.evaluate(np.array([0.0, r.T]))[0]
        assert np.all(q >= s_.lower - LIMIT_ATOL) and np.all(q <= s_.upper + LIMIT_ATOL)


def test_paper_cubic_is_the_trajectory_module(postures, tp, swings):
    """The registry's paper law on arm14 is trajectory.plan_swing at choose_T's duration."""
    for s, P in postures.items():
        v = P.racket.v_racket_W
        T = trajectory.choose_T(P.model, tp.q_initial, P.ik.q, v, tp).T
        sw = trajectory.plan_swing(P.model, tp.q_initial, P.ik.q, v, T, tp)
        t = np.linspace(0, T, 7)
        np.testing.assert_array_equal(trajectory.evaluate(sw, t)[0], swings[s, "paper"].evaluate(t)[0])


# -- scaling ------------------------------------------------------------------------------------------
def _motion(n_joints, n=30, seed=5):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.0, 1.0, (n, n_joints)), rng.normal(0, 3.0, (n, n_joints)),
            rng.normal(0, 30.0, (n, n_joints)))


@pytest.mark.parametrize("chain", ["paper12", "arm14"])
@pytest.mark.parametrize("k,m", [(1.3, 0.7), (0.8, 1.9)])
def test_dimensional_scaling_on_both_chains(chain, k, m):
    model = ChainModel.from_data(chain=chain)
    b = dynamics.BodyParams.from_data(model)
    q, qd, qdd = _motion(model.n_joints)
    factors = {n: k for n in model.lengths} | {"hip_height": k}
    scaled = body.scale_chain(model, factors)
    for n, L in model.lengths.items():
        assert scaled.lengths[n] == pytest.approx(k * L, rel=1e-15)
    t1 = dynamics.inverse_dynamics(model, b, q, qd, qdd)
    t2 = dynamics.inverse_dynamics(scaled, body.scale_body(b, k, m), q, qd, qdd)
    assert np.max(np.abs(t2.tau_in - m * k * k * t1.tau_in)) <= 1e-12 * m * k * k * np.max(np.abs(t1.tau_in))
    assert np.max(np.abs(t2.tau_g - m * k * t1.tau_g)) <= 1e-12 * m * k * np.max(np.abs(t1.tau_g))


def test_player_scaling_of_arm14():
    """The stated subject is the identity; a 2.00 m man scales every arm14 length by 2.00/1.85 but the
    racket, and a woman's upper arm and forearm by de Leva's female-to-male length-per-stature ratios
    (275.1 / 1735 against 281.7 / 1741; 264.3 / 1735 against 268.9 / 1741)."""
    f = body.length_factors(body.Player.subject(), ARM14)
    assert f == {n: 1.0 for n in ("racket", "hip_height", "torso", "clavicle", "upper_arm", "forearm", "hand")}
    m = body.player_model(body.Player(height=2.0, mass=90.0), chain="arm14")
    for n, L in ARM14.lengths.items():
        assert m.lengths[n] == pytest.approx(L * (1.0 if n == "racket" else 2.0 / 1.85), rel=1e-12)
    assert m.r_hip_B[2] == pytest.approx(ARM14.r_hip_B[2] * 2.0 / 1.85, rel=1e-12)
    w = body.player_model(body.Player(height=1.70, mass=60.0, sex="female"), chain="arm14")
    k = 1.70 / 1.85
    assert w.lengths["upper_arm"] == pytest.approx(0.299 * k * (275.1 / 1735) / (281.7 / 1741), rel=1e-12)
    assert w.lengths["forearm"] == pytest.approx(0.286 * k * (264.3 / 1735) / (268.9 / 1741), rel=1e-12)
    s = forward_kinematics(m, np.zeros(14)).points()
    assert s["elbow"][2] - s["wrist"][2] == pytest.approx(0.286 * 2.0 / 1.85, rel=1e-12)


# -- mirror -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("chain", ["paper12", "arm14"])
def test_reflection_against_the_mirror_with_signs(chain):
    """reflect_chain at q has S times the points and normals of the chain at q and the same torques;
    mirror_chain (paper12's mirror, axes kept) at mirror_signs * q has the same points, to 1e-12."""
    model = ChainModel.from_data(chain=chain)
    b = dynamics.BodyParams.from_data(model)
    S = body.MIRROR
    rm, mm, mb = body.reflect_chain(model), body.mirror_chain(model), body.mirror_body(b)
    sg = body.mirror_signs(model)
    if chain == "paper12":
        np.testing.assert_array_equal(sg, body.MIRROR_SIGNS)
    q, qd, qdd = _motion(model.n_joints)
    s0, s1, s2 = forward_kinematics(model, q), forward_kinematics(rm, q), forward_kinematics(mm, sg * q)
    for k, v in s0.points().items():
        np.testing.assert_allclose(s1.points()[k], v @ S, atol=1e-12)
        np.testing.assert_allclose(s2.points()[k], v @ S, atol=1e-12)
    np.testing.assert_allclose(s1.n_rkt_W, s0.n_rkt_W @ S, atol=1e-12)
    t0 = dynamics.inverse_dynamics(model, b, q, qd, qdd).tau
    t1 = dynamics.inverse_dynamics(rm, mb, q, qd, qdd).tau
    t2 = dynamics.inverse_dynamics(mm, mb, sg * q, sg * qd, sg * qdd).tau
    assert np.max(np.abs(t1 - t0)) <= 1e-12 * np.max(np.abs(t0))
    assert np.max(np.abs(t2 - sg * t0)) <= 1e-12 * np.max(np.abs(t0))


def test_left_handers_serve_is_the_mirror_image(postures, tp, swings):
    """A left-hander (the reflected chain and body) serving to the mirrored contact with the mirrored
    face normal: the IK gives the right-hander's angles, and along the right-hander's torque-law swing
    the points are mirrored and the torques equal, to 1e-12."""
    P = postures["kick"]
    S = body.MIRROR
    left = body.reflect_chain(P.model)
    b = dynamics.BodyParams.from_data(P.model)
    bl = body.mirror_body(b)
    p = ik.IKParams.for_model(ARM14)
    rl = ik.solve_impact_posture(body.reflect_chain(ARM14), S @ P.impact_point_B, S @ P.racket.n_face_W, p)
    assert np.max(np.abs(rl.q - P.ik.q)) <= 1e-12
    assert rl.hip_height == pytest.approx(P.ik.hip_height, abs=1e-12)
    np.testing.assert_allclose(rl.r_head_W, S @ P.ik.r_head_W, atol=1e-12)
    r = swings["kick", "torque"]
    q, qd, qdd = r.evaluate(np.linspace(0.0, r.T, 101))
    sr, sl = forward_kinematics(P.model, q), forward_kinematics(left, q)
    np.testing.assert_allclose(sl.r_head_W, sr.r_head_W @ S, atol=1e-12)
    tr = dynamics.inverse_dynamics(P.model, b, q, qd, qdd).tau
    tl = dynamics.inverse_dynamics(left, bl, q, qd, qdd).tau
    assert np.max(np.abs(tl - tr)) <= 1e-12 * np.max(np.abs(tr))


# -- the serve path -----------------------------------------------------------------------------------
def test_design_on_arm14_writes_fourteen_joints(tmp_path):
    req = serve.ServeRequest.from_dict({"ball": {"speed": 45.0, "topspin_rpm": 2500.0, "sidespin_rpm": 500.0},
                                        "aim": {"target": "T"}, "model": {"chain": "arm14", "law": "torque"}})
    d = serve.design(req, tmp_path / "out")
    res = json.loads((tmp_path / "out" / "results.json").read_text())
    assert res["chain"] == "arm14" and res["request"]["chain"] == "arm14"
    e = res["serves"]["serve"]
    assert len(e["q_final_deg"]) == 14 and len(e["tau_peak"]) == 14 and np.shape(e["q"])[1] == 14
    out = tmp_path / "out"
    assert {p.name for p in (out / "figures").iterdir()} == {"jointAngles.png", "jointTorques.png", "kickServe3D.png"}
    assert (out / "serve.rrd").stat().st_size > 0
    r = d.result
    assert r.model.name == "arm14" and r.law == "torque"
    p = ik.IKParams.for_model(r.model)
    assert np.all(r.q >= p.lower - LIMIT_ATOL) and np.all(r.q <= p.upper + LIMIT_ATOL)
    assert all(v <= np.rad2deg(LIMIT_ATOL) for v in res["swing_outside_rom_deg"].values())
    v = np.einsum("ij,j->i", _fd_head_jacobian(r.model, r.q[-1]), r.qd[-1])
    np.testing.assert_allclose(v, r.posture.racket.v_racket_W, rtol=1e-6)


# -- the law comparison -------------------------------------------------------------------------------
def test_shoulder_moment_of_a_static_posture():
    """At rest the shoulder joints hold the distal bodies against gravity: the moment the girdle
    exerts on them about the glenohumeral centre is M = -sum_k (G_k - o) x m_k g (statics, bodies
    upper arm to racket), which the comparison's anatomical moments resolve in thorax axes; its
    component on the humeral long axis is tau_8 (joint 8 turns about it through the centre)."""
    from servelib import anatomy

    b = dynamics.BodyParams.from_data(ARM14)
    q = np.deg2rad([10.0, -5.0, 8.0, 5.0, 10.0, 20.0, 100.0, -60.0, 30.0, 20.0, 10.0, 5.0, 50.0, 30.0])
    z = np.zeros((1, 14))
    tau = dynamics.inverse_dynamics(ARM14, b, q[None], z, z).tau
    s = forward_kinematics(ARM14, q[None])
    mom = anatomy.anatomical_moments(ARM14, b, q[None], z, z)
    o = s.points()["shoulder"][0]
    M = np.zeros(3)
    for k in range(ARM14.bodies.index("upper_arm"), len(ARM14.bodies)):
        G = s.o_body[0, k] + s.R_body[0, k] @ b.com_local[k]
        M -= np.cross(G - o, b.masses[k] * b.g)
    Rt = s.R_body[0, ARM14.bodies.index("torso")]
    np.testing.assert_allclose(mom.shoulder_thorax[0], [Rt[:, 1] @ M, Rt[:, 2] @ M, Rt[:, 0] @ M],
                               atol=1e-12 * np.linalg.norm(M))
    assert mom.shoulder_internal_rotation[0] == pytest.approx(tau[0, 7], abs=1e-12 * np.linalg.norm(M))


def test_law_comparison_on_arm14(postures, tp, swings):
    from servelib.laws import compare

    P = postures["flat"]
    b = dynamics.BodyParams.from_data(P.model)
    c = compare.law_comparison(P.model, b, swings["flat", "torque"], 201, compare.Plausibility.from_data(tp))
    d = c.as_dict(series=False)
    assert len(d["tau_peak"]) == 14 and set(d["sequence_time"]) == {"torso", "upper_arm", "forearm", "hand", "racket"}
    # Joint 8's axis is the humeral long axis, so the internal-rotation moment is tau_8 (inverse
    # dynamics, not the interface wrenches): at the swing's maximal external rotation, as Elliott et
    # al. 2003 report it, and its largest internal value over the swing.
    k = c.mer_index
    assert d["anatomical_peak"]["shoulder_internal_rotation"] == pytest.approx(float(c.torques.tau[k, 7]), rel=1e-9)
    assert d["anatomical_peak"]["shoulder_internal_rotation_peak"] == pytest.approx(float(np.max(c.torques.tau[:, 7])),
                                                                                   rel=1e-9)
    assert d["anatomical_peak"]["mer_time_before_impact"] == pytest.approx(float(c.t[-1] - c.t[k]), abs=1e-15)
    assert d["trunk_peak"] == pytest.approx(float(np.max(np.abs(c.torques.tau[:, :3]))))
    # Fleisig et al. 2003 measure elbow *extension*: joint 9 is flexion positive (ISB), so the
    # compared rate is the largest of -qd9 (signed), not of |qd9|
    assert d["speed_ratio_fleisig"]["elbow_extension"] == pytest.approx(
        float(np.max(-c.qd[:, 8])) / np.deg2rad(1510.0), rel=1e-12)


def test_paper12_reads_the_paper_inputs():
    """On paper12 (chain.inputs = "paper") the chain-generic constructors return the settings of
    data/ik.toml, data/trajectory.toml and data/laws.toml exactly."""
    m = ChainModel.from_data()
    a, b = ik.IKParams.for_model(m), ik.IKParams.from_data()
    for f in ("q_ref", "weights", "lower", "upper"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert (a.fixed, a.hip_lower, a.hip_upper) == (b.fixed, b.hip_lower, b.hip_upper) == ((11, 12), 0.70, 1.45)
    t, u = trajectory.TrajectoryParams.for_model(m), trajectory.TrajectoryParams.from_data()
    np.testing.assert_array_equal(t.q_initial, u.q_initial)
    np.testing.assert_array_equal(t.free, u.free)
    assert t.physiology.keys() == u.physiology.keys()
    s = laws.LawSettings.from_data(m)
    np.testing.assert_array_equal(s.torque_scale, [400.0] * 3 + [130.0] * 3 + [65.0] * 2 + [30.0] * 4)
    np.testing.assert_allclose(s.speed_cap[3:5], np.deg2rad(1500.0), rtol=1e-15)
    assert s.groups == laws.common.GROUPS
