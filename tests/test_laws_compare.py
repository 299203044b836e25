"""servelib.laws.compare, the law columns of the claims ledger, the law figures and ``--law``:
the comparison numbers against independent recomputation (central differences of q, a dense
search of the segment-speed peaks), hand-built results for the ledger, figure data read back from
the artists, and the command line's errors."""

import numpy as np
import pytest

from servelib import aero, anatomy, cli, dynamics, ik, laws, ledger, trajectory
from servelib.errors import InputError
from servelib.figures import laws as fig_laws
from servelib.kinematics import ChainModel, forward_kinematics, rotational_jacobian
from servelib.laws import compare

#: The fast laws (the torque law's comparison is the same code on another LawResult).
FAST = ("paper", "min_jerk", "effort")
SAMPLES = 151


@pytest.fixture(scope="module")
def case():
    tp = trajectory.TrajectoryParams.from_data()
    model = ChainModel.from_data()
    P = ik.solve_serves(model, aero.serve_launches("paper"), ik.IKParams.from_data())["kick"]
    body = dynamics.BodyParams.from_data(P.model)
    goals = compare.Plausibility.from_data(tp)
    cmp = {law: compare.law_comparison(P.model, body, laws.plan(law, P.model, tp.q_initial, P.ik.q,
                                                                  P.racket.v_racket_W, traj=tp, body=body),
                                       SAMPLES, goals) for law in FAST}
    return P.model, body, cmp


@pytest.mark.parametrize("law", FAST)
def test_peak_speeds_are_central_differences_of_q(case, law):
    """max_k |q(t_k + h) - q(t_k - h)| / 2h at the same samples; truncation h^2 |q'''| / 6 < 1e-5 rad/s."""
    _, _, cmp = case
    c, h = cmp[law], 1e-6
    q1, q0 = c.result.evaluate(c.t + h)[0], c.result.evaluate(c.t - h)[0]
    fd = np.max(np.abs((q1 - q0) / (2 * h)), axis=0)
    d = c.as_dict(series=False)
    got = np.array([d["speed_peak"][f"theta{j + 1}"] for j in range(12)])
    assert np.max(np.abs(got - fd)) < 1e-4
    fle = c.plausibility.fleisig
    for nm, (ref, jt) in fle.items():
        assert d["speed_ratio_fleisig"][nm] == pytest.approx(fd[np.array(jt) - 1].max() / ref, rel=1e-6)


@pytest.mark.parametrize("law", FAST)
def test_anatomical_peaks_are_servelib_anatomy_on_the_samples(case, law):
    model, body, cmp = case
    c = cmp[law]
    q, qd, qdd = c.result.evaluate(np.linspace(0.0, c.T, SAMPLES))
    A = anatomy.anatomical_moments(model, body, q, qd, qdd)
    a = c.anatomical_peaks()
    # Elliott et al. 2003 report the moment at maximal external rotation; the paper's arm is one
    # rigid shoulder-to-wrist segment (no elbow), so there is no such event and nothing at it
    with pytest.raises(InputError, match="no elbow"):
        anatomy.mer_sample(model, q, c.plausibility.mer_min_elbow_flexion, branch_low=c.plausibility.er_branch_low)
    assert a["shoulder_internal_rotation"] is None and a["mer_time_before_impact"] is None
    assert "elbow_varus" not in a
    assert a["shoulder_internal_rotation_peak"] == pytest.approx(float(A.shoulder_internal_rotation.max()), rel=1e-12)
    d = c.as_dict(series=False)
    assert d["shoulder_ir_ratio"] is None and d["goals"]["shoulder_ir_in_band"] is None
    assert d["goals_not_evaluable"] == ["shoulder_ir_in_band"]
    assert d["plausible"] == all(v for k, v in d["goals"].items() if k != "shoulder_ir_in_band")
    assert d["shoulder_hadd_ratio"] == pytest.approx(
        100.0 * float(A.shoulder_horizontal_adduction.max()) / c.plausibility.bw_height / c.plausibility.hadd_reference,
        rel=1e-12)
    # the peak of the adduction sign, signed (not the largest magnitude of either sign)
    assert a["shoulder_horizontal_adduction"] == pytest.approx(float(A.shoulder_horizontal_adduction.max()), rel=1e-12)
    assert a["wrist_flexion"] == pytest.approx(float(np.abs(A.wrist_flexion).max()), rel=1e-12)
    tau = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    assert c.as_dict(series=False)["trunk_peak"] == pytest.approx(float(np.abs(tau[:, :3]).max()), rel=1e-12)


@pytest.mark.parametrize("law", FAST)
def test_sequence_times_against_a_dense_search(case, law):
    """The parabola through the largest sample and its neighbours against the argmax on 20,001
    points: within a fifth of the sample spacing (2.3 ms at T = 0.35 s)."""
    model, _, cmp = case
    c = cmp[law]
    t = np.linspace(0.0, c.T, 20001)
    q, qd, _ = c.result.evaluate(t)
    st = forward_kinematics(model, q)
    for b in compare.SEQUENCE:
        w = np.linalg.norm(np.einsum("nij,nj->ni", rotational_jacobian(model, st, b), qd), axis=-1)
        assert abs(c.sequence_time[b] - t[int(np.argmax(w))]) < 0.2 * c.T / (SAMPLES - 1)


def test_peak_time_of_a_sampled_parabola_is_its_vertex():
    t = np.linspace(0.0, 1.0, 11)
    assert compare.peak_time(t, -(t - 0.537) ** 2) == pytest.approx(0.537, abs=1e-12)
    assert compare.peak_time(t, t) == 1.0            # at the end: the sample itself


# ------------------------------------------------------------------------------------ ledger
def _claim(**kw):
    c = {"id": "peak7", "where": "Sec. 5", "statement": "tau7 stays below 100 N m", "published_text": "below 100 N m",
         "regenerated": "serves.flat.tau_peak.theta7", "check": "at_most", "tolerance": 100.0, "unit": "N m",
         "expected": "reproduced", "reason": "hand-built", "serves": ["flat"]}
    c.update(kw)
    return c


def _results():
    return {"mode": "paper", "laws_compared": ["paper", "torque"],
            "serves": {"flat": {"T": 0.3, "tau_peak": {"theta7": 50.0},
                                "laws": {"paper": {"T": 0.3, "tau_peak": {"theta7": 50.0}},
                                         "torque": {"T": 0.35, "tau_peak": {"theta7": 150.0}}}}}}


def test_ledger_evaluates_a_claim_on_each_laws_series():
    claims = [_claim(), _claim(id="peak7b", expected_by_law={"torque": "reproduced"})]
    main = ledger.evaluate_claims(_results(), claims)
    by = ledger.evaluate_claims_by_law(_results(), claims=claims)
    assert [r.status for r in main] == ["reproduced", "reproduced"]
    assert [r.status for r in by["paper"]] == ["reproduced", "reproduced"]
    assert [r.status for r in by["torque"]] == ["differs", "differs"]
    assert by["torque"][0].as_expected and not by["torque"][1].as_expected    # expected_by_law
    md = ledger.claims_markdown(main, "paper", by, {"paper": None, "torque": False})
    head = next(line for line in md.splitlines() if line.startswith("| id |"))
    assert "under law paper |" in head and "under law torque (plausibility: not met) |" in head
    row = next(line for line in md.splitlines() if line.startswith("| `peak7b`"))
    assert "**differs** (expected reproduced)" in row
    assert ledger.surviving(by) == {"paper": 2, "torque": 0}


def test_law_plausibility_is_met_only_when_every_serve_meets_it():
    r = _results()
    assert ledger.law_plausibility(r) == {"paper": None, "torque": None}
    r["serves"]["flat"]["laws"]["paper"]["plausible"] = True
    r["serves"]["flat"]["laws"]["torque"]["plausible"] = False
    r["serves"]["slice"] = {"laws": {"paper": {"plausible": True}, "torque": {"plausible": True}}}
    assert ledger.law_plausibility(r) == {"paper": True, "torque": False}
    assert ledger.law_column("torque", False) == "under law torque (plausibility: not met)"
    assert ledger.law_column("paper", True) == "under law paper (plausibility: met)"


def test_law_results_without_the_law_names_it():
    with pytest.raises(InputError, match="no law 'effort'"):
        ledger.law_results(_results(), "effort")


# ------------------------------------------------------------------------------------ figures
def _fig_results(cmp):
    return {"mode": "paper", "laws_compared": list(FAST), "plausibility": next(iter(cmp.values())).goal_values(),
            "serves": {"kick": {"laws": {n: c.as_dict() for n, c in cmp.items()}}}}


def test_law_comparison_bars_are_the_results(case):
    _, _, cmp = case
    res = _fig_results(cmp)
    fig, axes = fig_laws.law_comparison_figure(res, res["plausibility"])
    heights = [p.get_height() for p in axes[0].patches if p.get_width() < 1.0]
    # no law has a value at MER on the paper's chain (no elbow): the first panel is the adduction ratio
    assert heights == pytest.approx([res["serves"]["kick"]["laws"][n]["shoulder_hadd_ratio"] for n in FAST])
    assert "adduction" in axes[0].get_ylabel()
    trunk = [p.get_height() for p in axes[1].patches]
    assert trunk == pytest.approx([res["serves"]["kick"]["laws"][n]["trunk_peak"] for n in FAST])


def test_kinematic_sequence_marks_the_peaks(case):
    _, _, cmp = case
    res = _fig_results(cmp)
    fig, axes = fig_laws.kinematic_sequence_figure(res)
    for i, n in enumerate(FAST):
        L = res["serves"]["kick"]["laws"][n]
        marks = [ln for ln in axes[i, 0].lines if ln.get_marker() == "o"]
        xs = sorted(float(m.get_xdata()[0]) for m in marks)
        assert xs == pytest.approx(sorted(1e3 * (L["sequence_time"][b] - L["T"]) for b in compare.SEQUENCE))


# ------------------------------------------------------------------------------------ CLI
def test_unknown_law_exits_2_with_one_line_listing_the_choices(tmp_path, capsys):
    status = cli.main(["reproduce", "--law", "fastest", "--out", str(tmp_path / "o"),
                       "--recordings", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1
    for name in (*laws.LAWS, "all"):
        assert name in err
    assert not (tmp_path / "o").exists()
