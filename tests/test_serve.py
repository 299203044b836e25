"""servelib.serve and servelib.body: designed serves against independent references.

* dimensional analysis: all lengths x k and masses x m scale the inertial torques by m k^2 and the
  gravitational ones by m k, at fixed angular trajectories;
* de Leva (1996, Table 4) scaling: segment masses and inertias from the table's numbers typed here;
* mirror symmetry: a left-hander is the mirror image of a right-hander on the other court; the
  mirrored chain's kinematics and torques against the right-hander's, joint by joint;
* the design path with the pipeline's own inputs equals pipeline.run to 1e-12;
* impossible requests: each refused with one line naming the input, the margin and the fix, exit
  status 2, nothing written.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from servelib import aero, body, cli, dynamics, ik, pipeline, serve, trajectory
from servelib.errors import InputError, ServelibError
from servelib.kinematics import ChainModel, forward_kinematics
from servelib.params import data_dir, load

#: The refusal of an unknown chain lists the chain files of the data folder.
CHAIN_CHOICES = f"model chain must be one of {tuple(sorted(p.stem for p in (data_dir() / 'chains').glob('*.toml')))}"

RPM = 2 * np.pi / 60


def _random_motion(n=40, seed=3):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.0, 1.0, (n, 12))
    return q, rng.normal(0, 3.0, (n, 12)), rng.normal(0, 30.0, (n, 12))


# -- scaling -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("k,m", [(1.3, 0.7), (0.8, 1.9), (2.0, 2.0)])
def test_dimensional_scaling_of_torques(k, m):
    model = ChainModel.from_data()
    b = dynamics.BodyParams.from_data(model)
    q, qd, qdd = _random_motion()
    factors = {n: k for n in model.lengths} | {"hip_height": k}
    t1 = dynamics.inverse_dynamics(model, b, q, qd, qdd)
    t2 = dynamics.inverse_dynamics(body.scale_chain(model, factors), body.scale_body(b, k, m), q, qd, qdd)
    scale = np.max(np.abs(t1.tau_in))
    assert np.max(np.abs(t2.tau_in - m * k * k * t1.tau_in)) <= 1e-12 * m * k * k * scale
    assert np.max(np.abs(t2.tau_g - m * k * t1.tau_g)) <= 1e-12 * m * k * np.max(np.abs(t1.tau_g))


def test_subject_is_the_identity_scaling():
    model = ChainModel.from_data()
    p = body.Player.subject()
    assert body.length_factors(p) == {n: 1.0 for n in ("racket", "hip_height", "torso", "clavicle", "distal_arm", "hand")}
    a, b = dynamics.BodyParams.from_data(model), body.player_body(p, body.player_model(p))
    for f in ("masses", "com_local", "inertia_local"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def test_male_scaling_against_de_leva_table():
    """A 2.00 m, 90 kg man: the distal arm's mass is de Leva's upper arm + forearm fractions
    (2.71 + 1.62 %) of 90 kg; its inertia about its centre is (90/80)(2.00/1.85)^2 the subject's."""
    p = body.Player(height=2.0, mass=90.0)
    base = dynamics.BodyParams.from_data(ChainModel.from_data())
    b = body.player_body(p, body.player_model(p))
    assert b.masses[2] == pytest.approx((0.0271 + 0.0162) * 90.0, rel=1e-12)
    assert b.masses[3] == pytest.approx(0.0061 * 90.0, rel=1e-12)
    assert b.masses[4] == base.masses[4]  # the racket is equipment
    np.testing.assert_allclose(b.inertia_local[2], base.inertia_local[2] * (90 / 80) * (2.0 / 1.85) ** 2,
                               rtol=1e-12, atol=1e-15)
    assert body.player_model(p).lengths["distal_arm"] == pytest.approx(0.57 * 2.0 / 1.85, rel=1e-12)


def test_female_scaling_against_de_leva_table():
    """A 1.70 m, 60 kg woman: de Leva's female fractions (hand 0.56 %, upper arm + forearm 3.93 %)
    and her trunk-length-to-stature ratio (614.8 / 1735 against the male 603.3 / 1741)."""
    p = body.Player(height=1.70, mass=60.0, sex="female")
    model = body.player_model(p)
    b = body.player_body(p, model)
    assert b.masses[3] == pytest.approx(0.0056 * 60.0, rel=1e-12)
    assert b.masses[2] == pytest.approx((0.0255 + 0.0138) * 60.0, rel=1e-12)
    assert model.lengths["torso"] == pytest.approx(0.50 * 1.70 / 1.85 * (614.8 / 1735) / (603.3 / 1741), rel=1e-12)
    assert model.lengths["distal_arm"] == pytest.approx(
        0.57 * 1.70 / 1.85 * ((275.1 + 264.3) / 1735) / ((281.7 + 268.9) / 1741), rel=1e-12)
    assert model.lengths["racket"] == 0.42
    assert "female" in b.subject


def test_contact_relation_is_the_physics_impact_point():
    """One relation: 1.5 x stature and one clavicle toward the dominant side reproduce
    data/aero.toml physics.impact_point (given to the centimetre) for the stated subject."""
    p = body.Player.subject()
    c = body.contact_point(p, ChainModel.from_data())
    np.testing.assert_allclose(c, aero.AeroParams.from_data().physics_impact_point, atol=0.005)
    assert c[2] == pytest.approx(1.5 * 1.85, abs=1e-12)


# -- mirror symmetry ---------------------------------------------------------------------------------
def test_mirrored_chain_kinematics_and_torques():
    """The mirror image S model S at MIRROR_SIGNS * q has S times the right-hander's points and
    normals, and its inverse dynamics gives MIRROR_SIGNS * tau (theta2, theta6, theta8 keep their
    sign; the others flip), to 1e-12."""
    model = ChainModel.from_data()
    b = dynamics.BodyParams.from_data(model)
    mm, mb = body.mirror_chain(model), body.mirror_body(b)
    q, qd, qdd = _random_motion()
    sg = body.MIRROR_SIGNS
    s1, s2 = forward_kinematics(model, q), forward_kinematics(mm, sg * q)
    S = body.MIRROR
    for k, v in s1.points().items():
        np.testing.assert_allclose(s2.points()[k], v @ S, atol=1e-12)
    np.testing.assert_allclose(s2.n_rkt_W, s1.n_rkt_W @ S, atol=1e-12)
    t1 = dynamics.inverse_dynamics(model, b, q, qd, qdd)
    t2 = dynamics.inverse_dynamics(mm, mb, sg * q, sg * qd, sg * qdd)
    assert np.max(np.abs(t2.tau - sg * t1.tau)) <= 1e-12 * np.max(np.abs(t1.tau))
    assert set(np.flatnonzero(sg > 0) + 1) == {2, 6, 8}


def _req(**kw):
    d = {"ball": {"speed": 40.0, "topspin_rpm": 3500.0, "sidespin_rpm": 1500.0},
         "aim": {"target": "T", "court": "ad"}, "player": {"height": 1.75, "mass": 70.0, "hand": "left"}}
    for t, v in kw.items():
        d[t] = {**d.get(t, {}), **v}
    return serve.ServeRequest.from_dict(d)


def test_left_hander_is_the_mirror_of_a_right_hander():
    """A left-hander's kick to the ad-court T is the mirror image of a right-hander's to the
    deuce-court T: the same posture, swing and torques in the paper's frame (to 1e-12), the ball's
    flight mirrored in the fixed court frame; flown independently from the mirrored launch (spin an
    axial vector: -S w), the ball bounces on the left-hander's aim."""
    left = serve.solve(_req())
    right = serve.solve(_req(aim={"court": "deuce"}, player={"hand": "right"}))
    a, b = left.result, right.result
    np.testing.assert_allclose(a.q, b.q, atol=1e-12)
    assert np.max(np.abs(a.torques.tau - b.torques.tau)) <= 1e-12 * np.max(np.abs(b.torques.tau))
    S = body.MIRROR
    L = a.launch
    r0, v0, w0 = S @ L.impact_point, S @ L.launch_velocity, -S @ L.spin
    fl = aero.fly(r0, v0, w0, L.model)
    np.testing.assert_allclose(fl.bounce_point[:2], left.request.aim, atol=1e-6)
    assert left.request.aim[0] == pytest.approx(-right.request.aim[0])
    assert left.side == "deuce" and right.side == "deuce"


# -- the design path is the pipeline's -----------------------------------------------------------------
def test_paper_flat_through_the_stage_functions_equals_run(pipeline_run):
    run = pipeline_run("paper", ("flat",)).serves["flat"]
    launch = aero.serve_launches("paper", ("flat",))["flat"]
    P = ik.solve_serves(ChainModel.from_data(), {"flat": launch}, ik.IKParams.from_data())["flat"]
    sw = pipeline.plan_serve_swing(P, trajectory.TrajectoryParams.from_data())
    r = pipeline.serve_result(launch, P, sw, body.player_body(body.Player.subject(), P.model),
                              pipeline.PipelineConfig.from_data())
    np.testing.assert_allclose(r.q, run.q, atol=1e-12)
    assert np.max(np.abs(r.torques.tau - run.torques.tau)) <= 1e-12 * np.max(np.abs(run.torques.tau))
    assert np.max(np.abs(r.torques_paper.tau - run.torques_paper.tau)) <= 1e-12 * np.max(np.abs(run.torques.tau))


def test_design_of_the_physics_flat_equals_run(pipeline_run):
    """serve.solve with the physics-mode flat's speed, spin, target and contact equals pipeline.run."""
    run = pipeline_run("physics", ("flat",)).serves["flat"]
    spec = aero.ServeSpec.from_data("flat")
    req = serve.ServeRequest(speed=spec.speed, spin=spec.spin, aim=spec.target[:2], target="body",
                             contact=aero.AeroParams.from_data().physics_impact_point)
    d = serve.solve(req)
    np.testing.assert_allclose(d.result.launch.launch_velocity, run.launch.launch_velocity, atol=1e-12)
    np.testing.assert_allclose(d.result.q, run.q, atol=1e-12)
    assert np.max(np.abs(d.result.torques.tau - run.torques.tau)) <= 1e-12 * np.max(np.abs(run.torques.tau))
    assert d.result.swing.T == run.swing.T


def test_paper12_is_not_compared_at_maximal_external_rotation():
    """The paper's arm is one rigid shoulder-to-wrist segment: no forearm turns about a humerus, so
    maximal external rotation is undefined and the values Elliott et al. 2003 and Fleisig et al. 2003
    give at MER are listed with no model value (not set against the swing's peak); the peaks of one
    sign and the speeds are still compared, the adduction peak against a hand search of the series."""
    from servelib import anatomy

    d = serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": 50}, "aim": {"target": "T"}}))
    rows = {row["quantity"]: row for row in serve.literature_comparison(d)}
    for q in ("shoulder external rotation at MER", "shoulder internal rotation moment at MER", "elbow varus moment at MER"):
        assert rows[q]["model"] is None and rows[q]["ratio"] is None and "no elbow" in rows[q]["model_frame"]
    r = d.result
    m = anatomy.anatomical_moments(r.model, r.body, r.q, r.qd, r.qdd)
    bwh = float(np.linalg.norm(load("body").array("gravity.g", "m/s^2", (3,)))) * d.request.player.mass * d.request.player.height
    had = rows["shoulder horizontal adduction moment, peak"]
    assert had["model"] == pytest.approx(100.0 * float(np.max(m.shoulder_horizontal_adduction)) / bwh, rel=1e-12)
    with pytest.raises(InputError, match="no elbow"):
        anatomy.arm_axes(r.model, r.q)


def test_requested_T_and_km_per_h():
    req = serve.ServeRequest.from_dict({"ball": {"speed": "180 km/h"}, "aim": {"target": "body"},
                                        "model": {"T": 0.3}})
    assert req.speed == pytest.approx(50.0, rel=1e-12)
    d = serve.solve(req)
    assert d.result.swing.T == 0.3 and d.result.swing_time.rule == "requested"
    # the impact velocity constraint (Eq. 25) holds at the requested duration
    np.testing.assert_allclose(d.result.v_head[-1], d.result.posture.racket.v_racket_W, atol=1e-8)


def test_cli_writes_the_reproduce_schema(tmp_path, capsys):
    """``servelib serve FILE --out DIR``: results.json with reproduce's per-serve keys (the committed
    paper/results.json), the figures, serve.rrd and a manifest, published as one set."""
    f = tmp_path / "req.toml"
    f.write_text('[ball]\nspeed = 60\n[aim]\ntarget = "T"\n[player]\nheight = 2.0\nmass = 90\n', encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["serve", str(f), "--out", str(out)]) == 0
    assert "flat at 60 m/s to (-0.10, 18.18)" in capsys.readouterr().out
    res = json.loads((out / "results.json").read_text(encoding="utf-8"))
    from servelib import resultset

    paper = resultset.load_results(_paper_results().parent)
    # every per-serve key of reproduce except the law comparison, which only reproduce computes
    assert set(res["serves"]["serve"]) == set(paper["serves"]["flat"]) - {"laws"}
    assert res["player"]["height"] == 2.0 and res["mode"] == "design"
    for name in ("serve.rrd", "MANIFEST.json", "figures/flatServe3D.png", "figures/torque7.png",
                 "figures/Angle7To10.png"):
        assert (out / name).is_file(), name


def test_design_recording_is_as_complete_as_reproduces(tmp_path):
    """``serve.rrd`` of an arm14 design read back with the Rerun reader: the serve under its own name
    (no "flat" entity), the ball's speed and the bounce marker, the anatomical moments (elbow varus,
    shoulder internal rotation) equal to servelib.anatomy on the design's swing, the design's tables
    as Markdown tables, a non-empty parameters table and the anatomical names in the legends."""
    from rerun.chunk import RrdReader

    from servelib import anatomy

    req = serve.ServeRequest.from_dict({"ball": {"speed": 50}, "aim": {"target": "T"},
                                        "model": {"chain": "arm14"}, "label": {"name": "my.serve"}})
    d = serve.design(req, tmp_path / "out", figures=False)
    store = RrdReader(tmp_path / "out" / "serve.rrd").store()
    ents = set(store.schema().entity_paths())
    name = "my_serve"
    for e in (f"/speeds/ball/{name}", f"/speeds/racket_head/{name}", f"/world/{name}/events/bounce",
              f"/world/{name}/events/impact", f"/moments/elbow_varus/{name}",
              f"/moments/shoulder_internal_rotation/{name}", "/info/table1", "/info/parameters"):
        assert e in ents, e
    assert not [e for e in ents if "/flat" in e]

    def static(entity, component):
        for ch in store.stream().filter(content=entity, is_static=True, components=component).to_chunks():
            if ch.entity_path == entity:
                v = ch.to_record_batch().column(component).to_pylist()[0]
                return v[0] if isinstance(v, list) else v
        raise AssertionError(f"no {component} at {entity}")

    def series(entity):
        chs = [ch for ch in store.stream().filter(content=entity, is_static=False,
                                                  components="Scalars:scalars").to_chunks() if ch.entity_path == entity]
        return np.concatenate([np.concatenate(ch.to_record_batch().column("Scalars:scalars").to_pylist()) for ch in chs])

    r = d.result
    m = anatomy.anatomical_moments(r.model, r.body, r.q, r.qd, r.qdd, None if r.hip is None else r.hip.a_root(r.t, r.t[-1]))
    np.testing.assert_allclose(np.sort(series(f"/moments/elbow_varus/{name}")), np.sort(m.elbow_varus), rtol=1e-12)
    table = static("/info/table1", "TextDocument:text")
    assert "| input | value |" in table and "my.serve" in table and "{" not in table
    assert "| q9 elbow flexion |" in table
    assert static("/info/parameters", "TextDocument:text").count("\n|") > 10
    assert "elbow flexion" in static(f"/angles/elbow_flexion/{name}", "SeriesLines:names")


def _paper_results():
    from servelib.artifacts import repo_root

    return repo_root() / "paper" / "results.json"


# -- impossible requests -------------------------------------------------------------------------------
BAD = {  # id: (request tables, substrings every message must contain)
    "long": ({"ball": {"speed": 40, "topspin_rpm": 3500, "sidespin_rpm": 1500}, "aim": {"point": [-0.1, 23.29]}},
             ["kick at 40 m/s to (-0.10, 23.29)", f"lands {23.29 - 18.285:.2f} m beyond the service line",
              "aim at y <= 18.295 m or lower the speed"]),
    "wide": ({"ball": {"speed": 50}, "aim": {"point": [-5.0, 17.0]}},
             [f"{5.0 - 4.115:.2f} m wide of the singles sideline", "aim at |x| <= 4.125 m"]),
    "wrong box": ({"ball": {"speed": 50}, "aim": {"point": [1.0, 17.0]}},
                  ["1.00 m across the centre service line", "aim at x <= 0 m"]),
    "wrong box, left-hander on the ad court": (
        {"ball": {"speed": 50}, "aim": {"point": [-1.0, 17.0], "court": "ad"}, "player": {"hand": "left"}},
        ["1.00 m across the centre service line", "a ad-court serve goes to the diagonal box", "aim at x >= 0 m"]),
    "short": ({"ball": {"speed": 50}, "aim": {"point": [-1.0, 10.0]}},
              [f"{11.885 - 10.0:.2f} m short of the net", "aim at y >= 11.885 m"]),
    "net": ({"ball": {"speed": 65}, "aim": {"target": "T"}, "contact": {"point": [3.2, 0.1, 2.2]}},
            ["hits the net", "mm below the cord", "contact 2.20 m high", "lower the speed to <="]),
    "out of range": ({"ball": {"speed": 12}, "aim": {"target": "T"}},
                     ["flat at 12 m/s", "out of range at this speed", "raise the speed to >="]),
    "friction": ({"ball": {"speed": 25, "topspin_rpm": 6000}, "aim": {"point": [-1, 17]}},
                 ["6000 rpm spin needs ball-string friction", "> mu 0.4", "lower the spin to",
                  "rpm on the same axis (topspin"]),
    "spin about the face normal": ({"ball": {"speed": 45, "spin_rpm": 3000, "spin_axis": [0, 1, 0]},
                                    "aim": {"target": "T"}},
                                   ["of the 3000 rpm spin is about the racket-face normal", "limit 50%",
                                    "turn the spin axis"]),
    "contact too high": ({"ball": {"speed": 45}, "aim": {"target": "T"}, "contact": {"point": [3.2, 0.1, 4.0]},
                          "player": {"height": 1.75}},
                         ["contact height 4.00 m", "beyond the reach of a 1.75 m player", "lower the contact",
                          "m designs (the closest to the request"]),
    "contact beside the centre mark from the default stance": (
        {"ball": {"speed": 45}, "aim": {"target": "T"}, "contact": {"point": [0.7, 0.1, 2.78]}},
        ["0.51 m beyond the 1.79 m reach", "or stand at stance offset 0.50 m from the centre mark"]),
    "stance beyond the sideline": ({"ball": {"speed": 45}, "stance": {"offset": 5.0}},
                                   ["stance offset = 5 m is outside the allowed range [0.0, 4.115] m",
                                    "the nearest allowed is stance offset = 4.115 m"]),
    "contact point and offset": ({"ball": {"speed": 45}, "contact": {"point": [3.2, 0.1, 2.78], "offset": [0.2, 0.1, 2.78]}},
                                 ["give contact.point (court frame) or contact.offset (from the stance), not both"]),
    "contact too far out": ({"ball": {"speed": 45}, "aim": {"target": "T"}, "contact": {"point": [5.5, 0.1, 2.5]}},
                            ["contact point (5.50, 0.10, 2.50) m", "beyond the 1.79 m reach",
                             "move it over the hitting shoulder", "m designs (the closest to the request"]),
    "posture outside the ranges of motion": (
        {"ball": {"speed": 45}, "aim": {"target": "T"}, "contact": {"point": [3.0, 1.2, 2.0]}},
        ["from the contact (3.00, 1.20, 2.00) m", "no posture within the ranges of motion",
         "the head misses the contact by", "move the contact", "m designs (the closest to the request"]),
    "zero speed": ({"ball": {"speed": 0}}, ["ball speed = 0 m/s is outside the allowed range (0"]),
    "speed too high": ({"ball": {"speed": 120}}, ["ball speed 120.00 m/s (432.0 km/h) is above the fastest a request may "
                                                  "ask, 80 m/s", "allowed range (0, 80] m/s", "lower the speed to 80.00 m/s"]),
    "speed above the record, into the net": (
        {"ball": {"speed": 90}, "aim": {"target": "T"}, "contact": {"point": [3.2, 0.1, 2.2]}},
        ["ball speed 90.00 m/s", "allowed range (0, 80] m/s", "lower the speed to", "the fastest that clears the net"]),
    "NaN speed": ({"ball": {"speed": float("nan")}}, ["ball speed must be a finite number in the allowed range (0.0, 80.0] m/s"]),
    "speed as a word": ({"ball": {"speed": "fast"}}, ["ball speed 'fast'", "allowed range (0, 80] m/s = (0, 288] km/h"]),
    "height as a word": ({"ball": {"speed": 40}, "player": {"height": "tall"}},
                         ["player height must be a number in the allowed range [1.4, 2.3] m, got 'tall'"]),
    "infinite mass": ({"ball": {"speed": 40}, "player": {"mass": float("inf")}},
                      ["player mass must be a finite number in the allowed range [40.0, 140.0] kg, got inf"]),
    "T with its unit": ({"ball": {"speed": 40}, "model": {"T": "0.3 s"}},
                        ["model T must be a number in the allowed range [0.15, 0.6] s, got '0.3 s'"]),
    "speed unit": ({"ball": {"speed": "60 mph"}}, ["ball speed '60 mph'", "km/h"]),
    "spin too high": ({"ball": {"speed": 40, "topspin_rpm": 12000}},
                      ["ball spin 12000 rpm is above the largest accepted 9549 rpm", "allowed range [0, 9549] rpm"]),
    "spin both ways": ({"ball": {"speed": 40, "spin_rpm": 2000, "topspin_rpm": 100}}, ["not both"]),
    "spin without axis": ({"ball": {"speed": 40, "spin_rpm": 2000}}, ["spin_rpm needs spin_axis"]),
    "zero spin axis": ({"ball": {"speed": 40, "spin_rpm": 2000, "spin_axis": [0, 0, 0]}},
                       ["spin_axis must be a nonzero direction"]),
    "unknown target": ({"ball": {"speed": 40}, "aim": {"target": "centre"}},
                       ["aim target must be one of ('wide', 'body', 'T')", "'centre'"]),
    "unknown court": ({"ball": {"speed": 40}, "aim": {"target": "T", "court": "left"}},
                      ["aim court must be one of ('deuce', 'ad')"]),
    "target and point": ({"ball": {"speed": 40}, "aim": {"target": "T", "point": [0, 17]}},
                         ["give aim.target or aim.point, not both"]),
    "unknown key": ({"ball": {"speed": 40, "spinn": 3}}, ["unknown key ball.spinn", "speed, spin_rpm"]),
    "unknown table": ({"ball": {"speed": 40}, "racket": {}}, ["unknown table [racket]"]),
    "missing speed": ({"aim": {"target": "T"}}, ["ball.speed is required"]),
    "unknown chain": ({"ball": {"speed": 40}, "model": {"chain": "anatomical"}},
                      [CHAIN_CHOICES, "'anatomical'"]),
    "chain as a number": ({"ball": {"speed": 40}, "model": {"chain": 14}},
                          [CHAIN_CHOICES, "got 14"]),
    "chain of another case": ({"ball": {"speed": 40}, "model": {"chain": "ARM14"}},
                              [CHAIN_CHOICES, "'ARM14'"]),
    "chain as a path": ({"ball": {"speed": 40}, "model": {"chain": "chains/arm14"}},
                        [CHAIN_CHOICES, "'chains/arm14'"]),
    "empty chain": ({"ball": {"speed": 40}, "model": {"chain": ""}},
                    [CHAIN_CHOICES, "got ''"]),
    "unknown law": ({"ball": {"speed": 40}, "model": {"law": "fastest"}},
                    ["model law must be one of ('paper', 'min_jerk', 'effort', 'torque', 'predictive')", "'fastest'"]),
    "T too short": ({"ball": {"speed": 40}, "model": {"T": 0.05}},
                    ["model T = 0.05 s is outside the allowed range [0.15, 0.6]", "the nearest allowed is model T = 0.15 s"]),
    "too tall": ({"ball": {"speed": 40}, "player": {"height": 2.6}},
                 ["player height = 2.6 m is outside the allowed range [1.4, 2.3]",
                  "the nearest allowed is player height = 2.3 m"]),
    "too light": ({"ball": {"speed": 40}, "player": {"mass": 20}},
                  ["player mass = 20 kg is outside the allowed range [40.0, 140.0] kg",
                   "the nearest allowed is player mass = 40 kg"]),
    "unknown sex": ({"ball": {"speed": 40}, "player": {"sex": "x"}}, ["player sex must be one of ('male', 'female')"]),
    "unknown hand": ({"ball": {"speed": 40}, "player": {"hand": "both"}},
                     ["player hand must be one of ('right', 'left')"]),
    "contact on the ground": ({"ball": {"speed": 40}, "aim": {"target": "T"}, "contact": {"point": [3.2, 0.1, 0.0]}},
                              ["contact point z = 0 m must be above the ball radius"]),
}


def _toml_value(v):
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def _write_request(path, tables):
    lines = []
    for t, kv in tables.items():
        lines.append(f"[{t}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in kv.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_impossible_request_exits_2_with_one_line(case, tmp_path, capsys):
    tables, needles = BAD[case]
    f = tmp_path / "req.toml"
    _write_request(f, tables)
    out = tmp_path / "out"
    assert cli.main(["serve", str(f), "--out", str(out), "--no-figures", "--no-recording"]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for n in needles:
        assert n in lines[0], f"{n!r} not in {lines[0]!r}"
    assert not out.exists()  # nothing written


def _speed_in(msg, prefix):
    import re

    return float(re.search(re.escape(prefix) + r" ([0-9.]+) m/s", msg).group(1))


def test_suggested_speeds_fix_the_request():
    """The speed a refusal suggests works, and 0.1 m/s beyond it still fails (net / out of range)."""
    net = {"aim": {"target": "T"}, "contact": {"point": [3.2, 0.1, 2.2]}}
    with pytest.raises(ServelibError) as e:
        serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": 65}, **net}))
    top = _speed_in(str(e.value), "lower the speed to <=")
    assert serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": top}, **net})).result.launch.judgement.legal
    with pytest.raises(ServelibError, match="hits the net"):
        serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": top + 0.1}, **net}))
    far = {"aim": {"target": "T"}}
    with pytest.raises(ServelibError) as e:
        serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": 12}, **far}))
    low = _speed_in(str(e.value), "raise the speed to >=")
    assert serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": low}, **far})).result.launch.judgement.legal
    with pytest.raises(ServelibError, match="out of range"):
        serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": low - 0.1}, **far}))


def test_each_numeric_fix_designs():
    """The fix each refusal names is applied and designs: the speed limit (and, into the net, the
    fastest speed that clears it, 0.1 m/s above which the net is hit), the spin on the same axis
    that the friction allows, the nearest allowed T, stature and mass."""
    import re

    def fix_of(tables):
        with pytest.raises(ServelibError) as e:
            serve.solve(serve.ServeRequest.from_dict(tables))
        return str(e.value)

    t = {"ball": {"speed": 90}, "aim": {"target": "T"}}
    v = _speed_in(fix_of(t), "lower the speed to")
    assert v == load("serve").number("limits.speed_max", "m/s")
    assert serve.solve(serve.ServeRequest.from_dict({**t, "ball": {"speed": v}})).result.launch.judgement.legal
    low = {"aim": {"target": "T"}, "contact": {"point": [3.2, 0.1, 2.2]}}
    v = _speed_in(fix_of({"ball": {"speed": 90}, **low}), "lower the speed to")
    assert v < 80.0
    assert serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": v}, **low})).result.launch.judgement.legal
    with pytest.raises(ServelibError, match="hits the net"):
        serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": v + 0.1}, **low}))
    spin = {"ball": {"speed": 25, "topspin_rpm": 6000, "sidespin_rpm": 1000}, "aim": {"point": [-1, 17]}}
    m = re.search(r"lower the spin to ([0-9]+) rpm on the same axis \(topspin ([0-9]+), sidespin ([0-9]+) rpm\)",
                  fix_of(spin))
    top, side = float(m.group(2)), float(m.group(3))
    assert top / side == pytest.approx(6.0, rel=1e-3) and np.hypot(top, side) == pytest.approx(float(m.group(1)), abs=1)
    d = serve.solve(serve.ServeRequest.from_dict({**spin, "ball": {"speed": 25, "topspin_rpm": top, "sidespin_rpm": side}}))
    assert d.result.launch.judgement.legal
    for table, key, bad in (("model", "T", 0.05), ("player", "height", 2.6), ("player", "mass", 20)):
        req = {"ball": {"speed": 45}, "aim": {"target": "T"}, table: {key: bad}}
        with pytest.raises(InputError) as e:
            serve.ServeRequest.from_dict(req)
        good = float(re.search(r"the nearest allowed is \S+ \S+ = ([0-9.]+)", str(e.value)).group(1))
        assert serve.solve(serve.ServeRequest.from_dict({**req, table: {key: good}})).result.launch.judgement.legal


def test_contact_fixes_design():
    """The contact a refusal names designs: the stance that puts the hitting shoulder under a contact
    beside the centre mark, and the contacts found on the way to the stature's (too high, too far
    out, outside the ranges of motion, an offset too high)."""
    import re

    cases = [({"contact": {"point": [0.7, 0.1, 2.78]}}, None),
             ({"contact": {"point": [3.2, 0.1, 4.0]}, "player": {"height": 1.75}}, "point"),
             ({"contact": {"point": [5.5, 0.1, 2.5]}}, "point"),
             ({"contact": {"offset": [0.2, 0.1, 3.9]}}, "offset")]
    for extra, key in cases:
        tables = {"ball": {"speed": 45}, "aim": {"target": "T"}, **extra}
        with pytest.raises(ServelibError) as e:
            serve.solve(serve.ServeRequest.from_dict(tables))
        msg = str(e.value)
        if key is None:
            fixed = {**tables, "stance": {"offset": float(re.search(r"stand at stance offset ([0-9.]+) m", msg).group(1))}}
        else:
            m = re.search(r"the contact(?: offset)? \(([-0-9.]+), ([-0-9.]+), ([-0-9.]+)\) m designs", msg)
            fixed = {**tables, "contact": {key: [float(v) for v in m.groups()]}}
        d = serve.solve(serve.ServeRequest.from_dict(fixed))
        assert d.result.launch.judgement.legal, msg


def test_the_stance_moves_the_server_and_the_reach():
    """From 3.0 m (the chain's frames.server_position) the design is today's, bit for bit; from
    beside the centre mark a T serve with the contact over the hitting shoulder lands in the box
    (data/court.toml read with tomllib), for a right-hander on the deuce court and a left-hander on
    the ad court, each standing on the court's half; the reach is checked from the stance."""
    import tomllib

    from servelib.params import data_dir

    base = {"ball": {"speed": 50}, "aim": {"target": "T"}}
    a = serve.solve(serve.ServeRequest.from_dict(base))
    b = serve.solve(serve.ServeRequest.from_dict({**base, "stance": {"offset": 3.0}}))
    assert np.array_equal(a.result.q, b.result.q) and np.array_equal(a.result.torques.tau, b.result.torques.tau)
    assert np.array_equal(a.result.launch.launch_velocity, b.result.launch.launch_velocity)
    c = tomllib.loads((data_dir() / "court.toml").read_text())
    half, box_y, net_y = ([v["value"] for k, v in _flat(c).items() if k.endswith(name)][0]
                          for name in ("singles_half_width", "service_line_y", "net_y"))
    for court, hand, sx in (("deuce", "right", 1.0), ("ad", "left", -1.0)):
        req = {"ball": {"speed": 50}, "aim": {"point": [-sx * 0.3, box_y - 0.3], "court": court},
               "stance": {"offset": 0.3}, "player": {"hand": hand}, "contact": {"point": [sx * 0.5, 0.1, 2.78]}}
        d = serve.solve(serve.ServeRequest.from_dict(req))
        assert d.result.model.server_position_C[0] == pytest.approx(0.3)   # paper frame: the deuce half
        bx, by = serve.to_paper_frame(d.result.launch.flight.bounce_point[:2], d.request.player)   # court frame
        assert net_y < by <= box_y and 0.0 <= -sx * bx <= half
        assert by == pytest.approx(box_y - 0.3, abs=1e-3)
    with pytest.raises(InputError, match="beyond the 1.79 m reach"):
        serve.solve(serve.ServeRequest.from_dict({**base, "stance": {"offset": 0.4}, "contact": {"point": [3.2, 0.1, 2.78]}}))
    args = cli.build_parser().parse_args(["serve", "--out", "x", "--speed", "50", "--target", "T", "--stance", "0.4",
                                          "--contact", "0.7", "0.1", "2.78"])
    d = serve.solve(serve.ServeRequest.from_args(args))
    assert d.request.stance == 0.4 and d.result.launch.judgement.legal
    args = cli.build_parser().parse_args(["serve", "--out", "x", "--speed", "50", "--stance", "0.4",
                                          "--contact-offset", "0.3", "0.1", "2.78"])
    d = serve.solve(serve.ServeRequest.from_args(args))
    np.testing.assert_allclose(d.result.launch.impact_point, [0.7, 0.1, 2.78], atol=1e-12)   # paper frame


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and "value" not in v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def test_beyond_the_records_designs_with_warnings(tmp_path, capsys):
    """Beyond the recorded range and inside the physical limits: designed, each value named in a
    warning on stderr and in results.json (the records read here with tomllib)."""
    import tomllib

    from servelib.params import data_dir

    lim = tomllib.loads((data_dir() / "serve.toml").read_text())["limits"]
    f = tmp_path / "req.toml"
    f.write_text('[ball]\nspeed = 65\n[aim]\ntarget = "wide"\n[player]\nheight = 2.2\nmass = 115\nsex = "female"\n'
                 "[model]\nT = 0.4\n", encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["serve", str(f), "--out", str(out), "--no-figures", "--no-recording"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(e.startswith("servelib: warning: ") for e in err), err
    assert f"fastest women's serve on record, {lim['speed_record_women']['value']:g} m/s" in err[0]
    assert f"tallest professional players' {lim['stature_record']['value']:.2f} m" in err[1]
    lo, hi = lim["mass_recorded"]["value"]
    assert f"115 kg is outside the professionals' {lo:.0f}-{hi:.0f} kg" in err[2]
    assert "model T 0.400 s is outside the 0.25-0.35 s" in err[3]
    res = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert res["warnings"] == [e.removeprefix("servelib: warning: ") for e in err]
    quiet = serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": 60}, "aim": {"target": "wide"}}))
    assert quiet.warnings == ()


def test_at_least_twenty_impossible_requests():
    assert len(BAD) >= 20


def test_unknown_chain_flag_exits_2_naming_the_chains(tmp_path, capsys):
    """``servelib serve --chain NAME`` with a chain not in data/chains/: exit 2, one line naming them."""
    out = tmp_path / "o"
    assert cli.main(["serve", "--speed", "40", "--chain", "arm15", "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and CHAIN_CHOICES in lines[0] and "'arm15'" in lines[0]
    assert not out.exists()


def test_flags_override_the_file_and_bad_file(tmp_path, capsys):
    f = tmp_path / "req.toml"
    f.write_text("[ball\nspeed = 4", encoding="utf-8")
    assert cli.main(["serve", str(f), "--out", str(tmp_path / "o")]) == 2
    assert "req.toml" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # --out is required
        cli.main(["serve", "--speed", "40"])
    assert e.value.code == 2
    assert "--out" in capsys.readouterr().err


def test_flags_override_the_request_file(tmp_path):
    f = tmp_path / "req.toml"
    f.write_text('[ball]\nspeed = 50\nspin_rpm = 2000\nspin_axis = [-1, 0, 0]\n[aim]\ntarget = "wide"\n'
                 '[player]\nhand = "left"\n', encoding="utf-8")
    args = cli.build_parser().parse_args(["serve", str(f), "--out", "x", "--speed", "200 km/h", "--topspin", "1000",
                                          "--aim", "1.5", "17.0", "--court", "ad"])
    req = serve.ServeRequest.from_args(args)
    assert req.speed == pytest.approx(200 / 3.6, rel=1e-12)
    np.testing.assert_allclose(req.spin, [-1000 * RPM, 0.0, 0.0], rtol=1e-12)
    assert req.aim.tolist() == [1.5, 17.0] and req.court == "ad" and req.player.hand == "left"
    d = serve.solve(req)
    np.testing.assert_allclose(d.result.launch.flight.bounce_point[:2], [-1.5, 17.0], atol=1e-6)  # paper frame
    assert "bounces at (1.500, 17.000) m (fixed court frame) in the ad box" in d.result.launch.judgement.message


def test_swing_outside_rom_against_the_limits_in_degrees():
    """The excess of the swing over the data/ik.toml limits, recomputed sample by sample in degrees;
    the impact posture itself is inside them."""
    d = serve.solve(_req())
    lo = load("ik").array("limits.candidate.lower", "deg", (12,))
    hi = load("ik").array("limits.candidate.upper", "deg", (12,))
    q = np.rad2deg(d.result.q)
    ref = {}
    for j in range(12):
        e = max(max(qi - hi[j], lo[j] - qi) for qi in q[:, j])
        if e > 0:
            ref[f"theta{j + 1}"] = e
    got = serve.swing_outside_rom(d.result)
    assert set(got) == set(ref) and all(abs(got[k] - ref[k]) < 1e-9 for k in ref)
    assert np.all(q[-1] <= hi + 1e-9) and np.all(q[-1] >= lo - 1e-9)


def test_request_errors_are_servelib_errors():
    with pytest.raises(InputError):
        serve.ServeRequest(speed=40, spin=[0, 0, 0], aim=[0, 17], chain="anatomical")
    with pytest.raises(ServelibError):
        body.Player(height=1.8, mass=70, hand="ambidextrous")
    assert load("serve").array("request.T", "s", (2,)).tolist() == [0.15, 0.6]


def test_package_level_design_takes_a_request_a_dict_or_a_toml_path(tmp_path):
    """servelib.design is servelib.serve.design for any spelling of the request: the three give the
    same impact posture, and a request of another type is refused before anything is written."""
    import servelib
    from servelib.errors import InputError

    tables = {"ball": {"speed": 50}, "aim": {"target": "T"}, "player": {"height": 1.9, "mass": 85}}
    toml = tmp_path / "req.toml"
    toml.write_text('[ball]\nspeed = 50\n[aim]\ntarget = "T"\n[player]\nheight = 1.9\nmass = 85\n')
    a = servelib.design(tables, tmp_path / "a", figures=False, recording=False)
    b = servelib.design(str(toml), tmp_path / "b", figures=False, recording=False)
    c = serve.design(serve.ServeRequest.from_dict(tables), tmp_path / "c", figures=False, recording=False)
    assert np.array_equal(a.result.posture.ik.q, c.result.posture.ik.q)
    assert np.array_equal(b.result.posture.ik.q, c.result.posture.ik.q)
    assert (tmp_path / "a" / "results.json").is_file()
    with pytest.raises(InputError, match="request must be a ServeRequest, a dict of request tables or a TOML path"):
        servelib.design(42, tmp_path / "d")
    assert not (tmp_path / "d").exists()


def test_literature_comparison_on_arm14_against_the_joint_torques():
    """On arm14 the shoulder's internal-rotation axis is joint 8's axis, so the moment at maximal
    external rotation equals tau_8 of the virtual-power projection at the MER sample (an
    independent path: interface wrenches vs inverse dynamics); the references are the women's means
    of data/literature.toml for a woman (pooled where the source pools); the speeds are the mapped
    joints' signed peaks (elbow extension = the largest negative rate of joint 9, flexion positive)."""
    from servelib import anatomy

    req = serve.ServeRequest.from_dict({"ball": {"speed": 45, "topspin_rpm": 800, "sidespin_rpm": 2500},
                                        "aim": {"target": "wide"}, "player": {"height": 1.70, "mass": 60, "sex": "female"},
                                        "model": {"chain": "arm14", "law": "min_jerk"}})
    d = serve.solve(req)
    rows = {row["quantity"]: row for row in serve.literature_comparison(d)}
    lit = load("literature")
    ir = rows["shoulder internal rotation moment at MER"]
    assert ir["literature"] == lit.number("elliott2003.women.shoulder_internal_rotation_moment", "N m")
    assert (ir["event"], ir["group"]) == ("MER", "women")
    k = anatomy.mer_sample(d.result.model, d.result.q, np.deg2rad(load("laws").number("events.mer_min_elbow_flexion", "deg")),
                           branch_low=np.deg2rad(load("laws").number("events.er_branch_low", "deg")))
    assert ir["model"] == pytest.approx(d.result.torques.tau[k, 7], rel=1e-9)
    assert ir["ratio"] == pytest.approx(ir["model"] / ir["literature"], rel=1e-15)
    assert rows["elbow varus moment at MER"]["literature"] == lit.number("elliott2003.women.elbow_varus_moment", "N m")
    el = rows["elbow extension speed, peak"]
    assert el["model"] == pytest.approx(np.rad2deg(-d.result.qd[:, 8]).max(), rel=1e-12)
    assert el["literature"] == pytest.approx(lit.number("fleisig2003.peak_speed.pooled.elbow_extension", "deg/s"), rel=1e-12)
    assert (el["event"], el["group"]) == ("peak before impact", "pooled")
    assert "racket-head speed at impact" not in rows     # Reid et al.'s reference group is men only


@pytest.mark.parametrize("sex, height, mass, group", [("male", 1.85, 80, "men"), ("female", 1.70, 60, "women")])
def test_a_player_is_compared_with_and_capped_at_the_own_sex(sex, height, mass, group):
    """One design per sex (arm14, torque law, flat serve at the sex's measured ball speed order):
    every row takes the reference of the player's group where data/literature.toml gives one (read
    here with tomllib), else the pooled value; the shoulder internal-rotation cap is 1.9 x the
    sex's measured peak (2420 / 1370 deg/s); results.json says whether a joint sits at its cap."""
    import tomllib

    from servelib.params import data_dir

    raw = tomllib.loads((data_dir() / "literature.toml").read_text())
    speed = 50 if sex == "male" else 38
    req = serve.ServeRequest.from_dict({"ball": {"speed": speed}, "aim": {"target": "T"},
                                        "player": {"height": height, "mass": mass, "sex": sex},
                                        "model": {"chain": "arm14", "law": "torque"}})
    d = serve.solve(req)
    rows = {row["quantity"]: row for row in serve.literature_comparison(d)}
    el = raw["elliott2003"][group]
    assert rows["shoulder internal rotation moment at MER"]["literature"] == el["shoulder_internal_rotation_moment"]["value"]
    assert rows["elbow varus moment at MER"]["literature"] == el["elbow_varus_moment"]["value"]
    assert rows["shoulder horizontal adduction moment, peak"]["literature"] == el["shoulder_horizontal_adduction_moment"]["value"]
    assert rows["shoulder horizontal adduction moment, peak"]["event"] == "peak of one sign"
    fl = raw["fleisig2003"]["peak_speed"]
    ir = rows["shoulder internal rotation speed, peak"]
    assert (ir["literature"], ir["group"]) == (fl[group]["shoulder_internal_rotation"]["value"], group)
    for name in fl["pooled"]:
        row = rows[f"{name.replace('_', ' ')} speed, peak"]
        assert (row["literature"], row["group"]) == (fl["pooled"][name]["value"], "pooled")
    cap = load("laws").number("limits.cap_factor", "1") * fl[group]["shoulder_internal_rotation"]["value"]
    pl = serve.plausibility(d)
    assert pl["caps_deg_s"]["theta8"] == pytest.approx(cap, rel=1e-12)
    at = [j for j in range(14) if abs(d.result.qd[-1, j]) >= pl["cap_fraction"] * np.deg2rad(pl["caps_deg_s"].get(f"theta{j + 1}", np.inf))]
    assert pl["at_speed_cap_at_impact"] == [f"theta{j + 1}" for j in at]
    _assert_reasons_by_hand(d, pl)
    assert serve.results(d)["plausibility"] == pl
    assert np.rad2deg(np.abs(d.result.qd[:, 7]).max()) <= cap * (1 + 1e-6)
    # The trunk and the wrist at impact are inputs (the chain's [ik.inputs], the grip ik.fixed):
    # results.json says so with the values, origins and ranges of the chain file (read here with
    # tomllib), and lists every other joint as an IK outcome; the stated angles are the design's.
    chain = tomllib.loads((data_dir() / "chains" / "arm14.toml").read_text())
    res = serve.results(d)
    inputs, outcomes = res["impact_posture_inputs"], res["impact_posture_outcomes"]
    stated = {chain["ik"]["input_joints"][k]["value"]: (k, v) for k, v in chain["ik"]["inputs"].items()}
    held = sorted(set(stated) | set(chain["ik"]["fixed"]["value"]))
    assert list(inputs) == [f"theta{j}" for j in held]
    assert sorted(int(k[5:]) for k in outcomes if k.startswith("theta")) == sorted(set(range(1, 15)) - set(held))
    for j in held:
        e = inputs[f"theta{j}"]
        assert e["value_deg"] == pytest.approx(np.rad2deg(d.result.q[-1, j - 1]), abs=1e-9)
        assert e["range_deg"] == pytest.approx([chain["limits"]["lower"]["value"][j - 1],
                                                chain["limits"]["upper"]["value"][j - 1]], abs=1e-12)
        if j in stated:
            name, entry = stated[j]
            assert (e["name"], e["origin"], e["stated_by"]) == (name, entry["origin"], "chain")
            assert e["value_deg"] == pytest.approx(entry["value"], abs=1e-9)
        else:
            assert e["value_deg"] == pytest.approx(chain["ik"]["reference"]["value"][j - 1], abs=1e-9)
    b = list(d.result.model.bodies)
    o = d.result.chain.o_body[-1]
    spine = o[b.index("clavicle")] - o[b.index("torso")]
    tilt = rows["trunk tilt above horizontal at impact"]
    assert tilt["model"] == pytest.approx(np.rad2deg(np.arcsin(spine[2] / np.linalg.norm(spine))), abs=1e-9)
    assert (tilt["literature"], tilt["event"], tilt["group"]) == (raw["fleisig2003"]["posture"]["trunk_tilt_at_impact"]["value"],
                                                                  "impact", "pooled")
    assert "an input" in tilt["model_frame"]


def test_the_swing_is_cross_checked_by_osqp_only_when_asked(tmp_path, capsys):
    """``servelib serve`` skips the cvxpy/OSQP solve of the swing's QP unless ``--cross-check``: the
    swing is the closed-form KKT solution either way (the same samples); with the cross-check the
    two solvers agree within AGREEMENT_RTOL and results.json records their relative difference,
    without it null."""
    req = serve.ServeRequest.from_dict({"ball": {"speed": 50.0}, "aim": {"target": "body"}})
    plain, checked = serve.solve(req), serve.solve(req, cross_check=True)
    assert plain.result.swing.osqp is None and plain.result.swing.agreement is None
    assert checked.result.swing.osqp.status == "optimal"
    assert 0.0 <= checked.result.swing.agreement <= trajectory.AGREEMENT_RTOL
    np.testing.assert_array_equal(plain.result.q, checked.result.q)
    for flags, agreement in (([], None), (["--cross-check"], checked.result.swing.agreement)):
        out = tmp_path / ("checked" if flags else "plain")
        assert cli.main(["serve", "--speed", "50", "--target", "body", "--out", str(out), "--no-figures",
                         "--no-recording", *flags]) == 0
        got = json.loads((out / "results.json").read_text(encoding="utf-8"))["serves"]["serve"]["solver_agreement"]
        assert got == (None if agreement is None else pytest.approx(agreement, rel=1e-2, abs=1e-15)), (flags, got)
    capsys.readouterr()


# -- the plausibility verdict, reason by reason --------------------------------------------------------
def _expected_failures(d) -> dict:
    """The checks a design fails, recomputed from the swing's arrays and the data files read with
    tomllib: ``{(check, quantity): the reason's numbers as the sentence prints them}``."""
    import tomllib

    from servelib.params import data_dir

    raw = lambda name: tomllib.loads((data_dir() / name).read_text())  # noqa: E731
    laws_t, r, pl = raw("laws.toml")["plausibility"], d.result, serve.plausibility(d)
    frac, trunk_max = laws_t["at_cap_fraction"]["value"], laws_t["trunk_max"]["value"]
    lo, hi, sf = laws_t["ir_low"]["value"], laws_t["ir_high"]["value"], laws_t["speed_factor"]["value"]
    tol = raw("serve.toml")["plausibility"]["rom_tolerance"]["value"]
    if r.model.name == "paper12":
        lim, trunk = raw("ik.toml")["limits"]["candidate"], [1, 2, 3]
        symbol = raw("chains/paper12.toml")["presentation"]["symbol"]["value"]
    else:
        chain = raw(f"chains/{r.model.name}.toml")
        lim, trunk = chain["limits"], chain["torque"]["groups"]["trunk"]["value"]
        symbol = chain["presentation"]["symbol"]["value"]
    out = {}
    q, qd = np.rad2deg(r.q), np.rad2deg(r.qd)
    for key, c in pl["caps_deg_s"].items():          # the caps themselves are checked above (theta8)
        v = abs(qd[-1, int(key[5:]) - 1])
        if v >= frac * c:
            out[("speed cap at impact", key)] = [f"{100 * v / c:.0f} %", f"{v:.0f} of {c:.0f} deg/s"]
    for j in range(q.shape[1]):
        e = max(np.max(q[:, j] - lim["upper"]["value"][j]), np.max(lim["lower"]["value"][j] - q[:, j]))
        if e > tol:
            out[("range of motion", f"theta{j + 1}")] = [f"by {e:.0f} deg", f"tolerance {tol:g} deg"]
    peaks = {j: np.max(np.abs(r.torques.tau[:, j - 1])) for j in trunk}
    j = max(peaks, key=peaks.get)
    if peaks[j] > trunk_max:
        out[("trunk torque", f"theta{j}")] = [f"{peaks[j]:.0f} N m at {symbol}{j} (", f"above {trunk_max:g} N m"]
    for row in serve.literature_comparison(d):
        if row["model"] is None:
            continue
        ratio = row["model"] / row["literature"]
        if row["quantity"] == "shoulder internal rotation moment at MER":
            bad = not lo <= ratio <= hi
        elif row["unit"] in ("N m", "% BW height"):
            bad = ratio > hi
        elif row["unit"] in ("deg/s", "m/s"):
            bad = ratio > sf
        else:
            continue
        if bad:
            out[("literature", row["quantity"])] = [f"is {ratio:.2f} x the", f"{row['literature']:g} {row['unit']}"]
    return out


def _assert_reasons_by_hand(d, pl):
    """Every failed check of ``pl`` and only those, each reason carrying the hand-computed numbers;
    the verdict in results.json and the terminal line."""
    want = _expected_failures(d)
    failed = {(c["check"], c["quantity"]): c["reason"] for c in pl["checks"] if not c["passed"]}
    assert set(failed) == set(want), (sorted(failed), sorted(want))
    for k, needles in want.items():
        for n in needles:
            assert n in failed[k], f"{n!r} not in {failed[k]!r}"
    assert pl["reasons"] == [failed[k] for k in failed]
    assert pl["plausible"] == (not want)
    res = serve.results(d)
    verdict = "plausible" if not want else "NOT PLAUSIBLE: " + "; ".join(pl["reasons"])
    assert res["verdict"] == verdict
    assert serve.summary_line(d).endswith("; " + verdict)


def test_paper12_verdict_names_every_failed_check():
    """The paper's cubic on paper12: a 50 m/s flat serve leaves the trunk's range of motion, loads
    the trunk far beyond the plausible peak and the shoulder's horizontal adduction beyond twice the
    men's mean; the values at MER cannot be shown (no elbow) and are listed as not evaluable."""
    d = serve.solve(serve.ServeRequest.from_dict({"ball": {"speed": 50}, "aim": {"target": "T"}}))
    pl = serve.plausibility(d)
    _assert_reasons_by_hand(d, pl)
    kinds = {c["check"] for c in pl["checks"] if not c["passed"]}
    assert {"range of motion", "trunk torque", "literature"} <= kinds and not pl["plausible"]
    assert sorted(n.split(" (")[0] for n in pl["not_evaluable"]) == sorted(
        ["shoulder external rotation at MER", "shoulder internal rotation moment at MER", "elbow varus moment at MER"])
    assert "trunk tilt above horizontal at impact" in pl["not_judged"]


def test_cubic_on_arm14_is_not_plausible_with_its_loads_and_excursions():
    """The cubic on arm14 (a woman's slice wide): the swing leaves several ranges of motion by tens
    of degrees and the verdict says so with the numbers."""
    req = serve.ServeRequest.from_dict({"ball": {"speed": 45, "topspin_rpm": 800, "sidespin_rpm": 2500},
                                        "aim": {"target": "wide"}, "player": {"height": 1.70, "mass": 60, "sex": "female"},
                                        "model": {"chain": "arm14", "law": "min_jerk"}})
    d = serve.solve(req)
    pl = serve.plausibility(d)
    _assert_reasons_by_hand(d, pl)
    assert sum(c["check"] == "range of motion" and not c["passed"] for c in pl["checks"]) >= 3


def test_the_verdict_note_fits_under_the_axes():
    """The note added to a design's figure lies inside the canvas, below every axes, and the axes
    keep their size in inches (constrained layout and axes placed by hand)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from servelib.figures.style import figure

    pl = {"plausible": False, "reasons": ["first reason 1.0 N m", "x" * 300]}
    note = serve.verdict_note(pl)
    assert note.splitlines()[0] == "Design: NOT PLAUSIBLE (2 reasons)" and len(note.splitlines()) >= 4
    assert serve.verdict_note({"plausible": True, "reasons": []}) == "Design: plausible"
    for layout in ("constrained", None):
        fig, ax = figure(layout=layout)
        ax.plot([0, 1], [0, 1])
        canvas = FigureCanvasAgg(fig)
        canvas.draw()
        h0 = ax.get_window_extent().height
        serve.annotate_verdict(fig, note)
        canvas.draw()
        rend = canvas.get_renderer()
        (txt,) = [t for t in fig.texts if t.get_gid() == "servelib-verdict"]
        box = txt.get_window_extent(rend)
        assert txt.get_text() == note
        assert box.y0 >= 0 and box.y1 < ax.get_tightbbox(rend).y0
        assert ax.get_window_extent().height == pytest.approx(h0, rel=0.02 if layout else 1e-9)


def test_km_per_h_echo_and_a_law_swing_read_back(tmp_path):
    """A km/h request is echoed as given beside SI (its SI number in its own field), and a design on
    the effort law describes the effort swing in results.json: no field of the paper's cubic, the
    law's T, how it was chosen (the least cost of its own grid) and its solver's diagnostics."""
    req = serve.ServeRequest.from_dict({"ball": {"speed": "150 km/h"}, "aim": {"target": "T"},
                                        "model": {"law": "effort"}})
    d = serve.design(req, tmp_path / "eff", figures=False, recording=False)
    res = json.loads((tmp_path / "eff" / "results.json").read_text(encoding="utf-8"))
    assert res["request"]["speed"] == pytest.approx(150.0 / 3.6, rel=1e-12)
    assert res["request"]["speed_requested"] == "150 km/h (41.67 m/s)"
    line = serve.summary_line(d)
    assert "150 km/h (41.67 m/s)" in line and "(effort law)" in line
    entry, sw = res["serves"]["serve"], res["swing"]
    assert not set(serve.CUBIC_FIELDS) & set(entry) and entry["law"] == "effort"
    assert sw["law"] == "effort" and sw["T"] == entry["T"] == pytest.approx(d.result.t[-1], abs=1e-15)
    grid = sw["T_grid"]   # the chosen T is the least cost of the law's own grid
    assert sw["T"] == grid["T"][int(np.argmin(grid["cost"]))] and "least cost" in sw["T_chosen_by"]
    assert sw["solver"] == "DAQP" and sw["iterations"] == sw["diagnostics"]["qp_iterations"] > 0
    # the impact velocity residual, recomputed from the stored swing: J(q_T) qd_T - v_target
    from servelib.kinematics import forward_kinematics, head_jacobian

    L = d.result.law_result
    q, qd, _ = L.evaluate(np.array([L.T]))
    v = head_jacobian(d.result.model, forward_kinematics(d.result.model, q))[0] @ qd[0]
    assert sw["residuals"]["impact_velocity_m_s"] == pytest.approx(np.linalg.norm(v - L.v_target), abs=1e-12)
    assert np.linalg.norm(v - d.result.posture.racket.v_racket_W) < 1e-8
    # a requested T on the torque law: chosen by the request, the Gauss-Newton stop reason recorded
    req = serve.ServeRequest.from_dict({"ball": {"speed": 45}, "aim": {"target": "body"},
                                        "model": {"law": "torque", "T": 0.3}})
    serve.design(req, tmp_path / "tq", figures=False, recording=False)
    sw = json.loads((tmp_path / "tq" / "results.json").read_text(encoding="utf-8"))["swing"]
    assert sw["law"] == "torque" and sw["T"] == 0.3 and sw["T_chosen_by"] == "requested (model.T)"
    assert sw["T_grid"] is None and sw["stop"] and sw["iterations"] >= 1 and sw["status"] == "converged"
    assert sw["diagnostics"]["qp_solves"] >= sw["iterations"]


def test_named_targets_bounce_inside_the_box_by_the_margin():
    """Each named target's designed bounce lies inside the service box lines (data/court.toml read
    here with tomllib) by at least the margin of data/serve.toml less the aim solver's tolerance,
    on both courts and for either hand; the paper's own serves keep the paper's targets."""
    import tomllib

    from servelib.court import CourtParams

    root = serve.Path(serve.__file__).resolve().parents[1] / "data"
    court = tomllib.loads((root / "court.toml").read_text(encoding="utf-8"))["court"]
    margin = tomllib.loads((root / "serve.toml").read_text(encoding="utf-8"))["targets"]["margin"]["value"]
    aero_toml = tomllib.loads((root / "aero.toml").read_text(encoding="utf-8"))
    # the aim solver stops at aim.tolerance on its fast RK4 path, whose landing agrees with the
    # reference flight (where the bounce is judged) to < 0.1 mm (data/aero.toml fast_step)
    tol = aero_toml["aim"]["tolerance"]["value"] + 1e-4
    h, net, line = (court[k]["value"] for k in ("singles_half_width", "net_y", "service_line_y"))
    assert margin > 0 and CourtParams.from_data().service_line_y == line
    for hand in ("right", "left"):
        for c in serve.COURTS:
            for t, spin in (("wide", {"sidespin_rpm": 2000}), ("body", {}), ("T", {"topspin_rpm": 2500})):
                req = serve.ServeRequest.from_dict({"ball": {"speed": 45, **spin}, "aim": {"target": t, "court": c},
                                                    "player": {"hand": hand}})
                model, side = serve.chain_for(req)
                launch = serve.solve_ball(req, model, side)
                bx, by = serve.to_paper_frame(launch.flight.bounce_point[:2], req.player)  # fixed court frame
                x0, x1 = (-h, 0.0) if c == "deuce" else (0.0, h)   # the diagonal box, court frame
                inside = min(bx - x0, x1 - bx, by - net, line - by)
                assert inside >= margin - tol, (hand, c, t, bx, by)
                assert line - by == pytest.approx(margin, abs=1e-4)
    paper = tomllib.loads((root / "paper.toml").read_text(encoding="utf-8"))["targets"]
    for s, name in (("flat", "body"), ("slice", "wide"), ("kick", "t_zone")):
        np.testing.assert_array_equal(aero.ServeSpec.from_data(s).target, paper[name]["value"])


def _lines_3d(fig) -> list:
    """The (n, 3) data of every line on the figure's 3-D axes, axes by axes."""
    return [np.column_stack(line.get_data_3d()) for ax in fig.axes if ax.name == "3d" for line in ax.lines]


def test_a_left_hander_is_drawn_and_recorded_mirrored(tmp_path):
    """A left-hander's deuce serve is computed as the right-hander's ad serve with the mirrored aim;
    its kinogram and its recording show it in the court frame: the right-hander's of the mirrored
    request with x negated (every line of the 3-D axes, within 1e-9; a closed face outline may run
    the other way round), and the recorded joint positions and stance read back mirrored."""
    import matplotlib.pyplot as plt
    from rerun.chunk import RrdReader

    left = serve.ServeRequest.from_dict({"ball": {"speed": 45}, "aim": {"target": "T"}, "player": {"hand": "left"}})
    right = serve.ServeRequest.from_dict({"ball": {"speed": 45}, "aim": {"target": "T", "court": "ad"}})
    np.testing.assert_array_equal(left.aim * [-1.0, 1.0], right.aim)
    dl, dr = serve.solve(left), serve.solve(right)
    fl, fr = serve.design_figures(dl), serve.design_figures(dr)
    try:
        a, b = _lines_3d(fl["flatServe3D"]), _lines_3d(fr["flatServe3D"])
        assert len(a) == len(b) > 6
        for la, lb in zip(a, b):
            m = lb * [-1.0, 1.0, 1.0]
            assert la.shape == m.shape
            assert np.max(np.abs(la - m)) <= 1e-9 or np.max(np.abs(la - m[::-1])) <= 1e-9
        assert max(np.max(np.abs(la[:, 0] - lb[:, 0])) for la, lb in zip(a, b)) > 1.0   # not the same drawing
        assert "left-handed" in fl["flatServe3D"]._suptitle.get_text()
    finally:
        for f in (*fl.values(), *fr.values()):
            plt.close(f)

    def read(d, name):
        out = tmp_path / name / "serve.rrd"
        serve.write_design_recording(d, out, provenance={"made_by": "test"})
        got = {}
        for c in RrdReader(out).stream():
            rb = c.to_record_batch()
            if c.entity_path == "/world/serve/joints" and "Points3D:positions" in rb.schema.names:
                got["joints"] = np.array([np.array(x) for x in rb.column("Points3D:positions").to_pylist()])
            if c.entity_path == "/world/serve/body" and "Transform3D:translation" in rb.schema.names:
                got["stance"] = np.array(rb.column("Transform3D:translation").to_pylist()[0][0])
        return got

    gl, gr = read(dl, "left"), read(dr, "right")
    assert gl["joints"].shape == gr["joints"].shape and gl["joints"].shape[0] > 100
    np.testing.assert_allclose(gl["joints"], gr["joints"] * [-1.0, 1.0, 1.0], atol=1e-6)   # float32 in the file
    assert gl["stance"][0] > 0 > gr["stance"][0]   # the deuce half is x > 0 in the court frame
    np.testing.assert_allclose(gl["stance"], gr["stance"] * [-1.0, 1.0, 1.0], atol=0)


def test_a_swing_the_law_does_not_solve_is_refused_with_a_duration_that_does(monkeypatch):
    """A swing law that fails (here the effort law made to fail at the duration it would choose and at
    the next one of its window) is refused with a duration of the window for which it was solved;
    applying that T designs, at that T; with the law failing everywhere the fix names the
    other optimising law, and applying it designs too."""
    from servelib import laws
    from servelib.errors import SolverError
    from servelib.laws.common import LawSettings, T_grid

    tables = {"ball": {"speed": 45}, "aim": {"target": "T"}, "model": {"law": "effort"}}
    chosen = serve.solve(serve.ServeRequest.from_dict(tables)).result.t[-1]
    grid = T_grid(LawSettings.from_data(serve.chain_for(serve.ServeRequest.from_dict(tables))[0]))
    near = grid[np.argsort(np.abs(grid - chosen), kind="stable")]
    bad = {round(float(chosen), 9), round(float(near[1]), 9)}   # the law's own choice and its neighbour
    real = laws.plan

    def failing(law, *a, **kw):
        out = real(law, *a, **kw)
        if law == "effort" and round(float(out.T), 9) in bad:
            raise SolverError(f"effort law: made to fail at T = {out.T:g} s")
        return out

    monkeypatch.setattr(laws, "plan", failing)
    with pytest.raises(SolverError, match="made to fail") as e:
        serve.solve(serve.ServeRequest.from_dict(tables))
    import re

    m = re.search(r"the effort law solves it with T = ([0-9.]+) s \(model.T, --T ([0-9.]+)\)", str(e.value))
    want = float(m.group(2))
    assert round(want, 9) not in bad and np.min(np.abs(grid - want)) < 1e-3
    d = serve.solve(serve.ServeRequest.from_dict({**tables, "model": {"law": "effort", "T": want}}))
    assert d.result.t[-1] == pytest.approx(want)

    monkeypatch.setattr(laws, "plan", lambda law, *a, **kw: (_ for _ in ()).throw(SolverError("fails"))
                        if law == "effort" else real(law, *a, **kw))
    with pytest.raises(SolverError, match='the torque law solves it') as e:
        serve.solve(serve.ServeRequest.from_dict(tables))
    assert serve.solve(serve.ServeRequest.from_dict({**tables, "model": {"law": "torque"}})).result.law == "torque"


def test_verdict_names_joints_in_the_chains_own_symbol():
    # The paper's chain says theta<j>, an anatomical chain q<j>, each with the label its file gives.
    import tomllib

    arm = ChainModel.from_data(chain="arm14")
    label = tomllib.loads((data_dir() / "chains" / "arm14.toml").read_text())["joint"]["10"]["label"]["value"]
    assert serve._joint(arm, "theta10") == f"q10 ({label})"
    assert serve._joint(ChainModel.from_data(), "theta3").startswith("theta3 (")
