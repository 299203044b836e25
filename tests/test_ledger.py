"""The claims ledger: every check and predicate on both sides of its threshold (hand-built results
with closed-form values), every status, the file's coverage of the paper and its validation, the
written table, the results keys the new claims read, and the expected statuses on fresh runs of both
modes."""

import re
import tomllib

import numpy as np
import pytest

from servelib import ledger, params
from servelib.errors import DataFileError
from servelib.params import data_dir, load

PAPER = load("paper")
SERVES = ("flat", "slice", "kick")


def _pub(key):
    return np.array(PAPER.entries[key].value, dtype=float)


def _row(rows, cid):
    (r,) = [r for r in rows if r.id == cid]
    return r


def test_claims_file_expands_and_is_unique():
    claims = ledger.load_claims()
    ids = [c["id"] for c in claims]
    assert len(ids) == len(set(ids))
    table1 = [i for i in ids if i.startswith("table1.")]
    assert len(table1) == 36
    assert {f"table1.{s}.theta{j}" for s in SERVES for j in range(1, 13)} == set(table1)
    for c in claims:
        assert c["expected"] in ledger.STATUSES and c["reason"].strip()
        assert "{serve}" not in c["id"] + c["where"] and "{j}" not in c["id"] + c["where"]


def test_every_published_result_is_claimed():
    """Each published result of data/paper.toml (not the inputs: spins, targets, Figure 1) has a claim."""
    used = set()
    for c in ledger.load_claims():
        p = c.get("published", [])
        used |= {p} if isinstance(p, str) else set(p)
    results = {f"serve.{s}.{k}" for s in SERVES for k in ("launch_velocity", "speed", "aim_point", "q_final")}
    results |= {"claims.normal_dot_min", "claims.swing_time_min", "claims.swing_time_max",
                "claims.inertial_dominance_from"}
    assert results <= used


def _base_results():
    serves = {}
    for s in SERVES:
        serves[s] = {"launch_velocity": {"paper": _pub(f"serve.{s}.launch_velocity"),
                                         "physics": _pub(f"serve.{s}.launch_velocity") + 1.0},
                     "landing_point": _pub(f"serve.{s}.aim_point"), "legal": True,
                     "q_final_deg": _pub(f"serve.{s}.q_final"), "normal_dot": 0.995, "T": 0.3,
                     "kkt_residual": 1e-14, "kkt_residual_sweep": {"T": [0.2, 0.4], "residual": [1e-15, 2e-15]},
                     "racket_velocity": [0.0, 40.0, 0.0], "angle_normal_racket_deg": 0.5,
                     "angle_normal_ball_deg": 0.2,
                     "head_path": {"torso_axis_distance": [1.0, 0.8, 0.6], "height_above_shoulder": [-0.1, 0.2, 0.5],
                                   "lateral": [3.0, 2.5, 2.0]}}
    return {"mode": "paper", "serves": serves}


@pytest.mark.parametrize("delta,status,cell", [(0.0049, "reproduced", "reproduced"),
                                               (0.0051, "differs", ledger.WITHIN_1DEG)])
def test_close_check_at_the_tolerance(delta, status, cell):
    """0.005 m/s and 0.005 deg (half the printed digit) on both sides; a Table 1 cell that misses
    it by a hair is 'within 1°', not 'differs'."""
    res = _base_results()
    res["serves"]["slice"]["launch_velocity"]["paper"] = _pub("serve.slice.launch_velocity") + [0, -delta, 0]
    res["serves"]["kick"]["q_final_deg"] = _pub("serve.kick.q_final") + delta
    rows = ledger.evaluate_claims(res)
    assert _row(rows, "launch_velocity.slice.paper").status == status
    assert _row(rows, "launch_velocity.slice.paper").value == pytest.approx(delta, abs=1e-12)
    assert _row(rows, "table1.kick.theta7").status == cell
    assert _row(rows, "table1.flat.theta7").status == "reproduced"
    # |v| of the published vectors is the published speed to the printed digit (52.0, 46.4, 40.8);
    # the aim solve imposes the speed, so a pass is by construction.
    assert _row(rows, "speed.flat").status == ledger.BY_CONSTRUCTION
    assert _row(rows, "launch_velocity.flat.physics").status == "differs"


def test_range_and_bound_checks():
    res = _base_results()
    res["serves"]["flat"].update(T=0.36, normal_dot=0.989, kkt_residual=1e-6, legal=False)
    res["serves"]["kick"]["kkt_residual_sweep"]["residual"] = [1e-15, 1e-8]
    rows = ledger.evaluate_claims(res)
    st = {r.id: r.status for r in rows}
    assert st["swing_time.flat"] == "differs" and st["swing_time.slice"] == ledger.BY_CONSTRUCTION
    assert st["normal_dot.flat"] == "differs" and st["normal_dot.kick"] == ledger.BY_CONSTRUCTION
    assert st["kkt_residual.flat"] == "differs" and st["in_target_zone.flat"] == "differs"
    assert st["residual_flat_in_T.kick"] == "differs" and st["residual_flat_in_T.flat"] == ledger.BY_CONSTRUCTION
    exp = {r.id: r.expected for r in rows}
    assert exp["landing.slice"] == "reproduced" and exp["in_target_zone.kick"] == "differs"
    res["mode"] = "physics"  # the expected statuses follow the mode
    exp = {r.id: r.expected for r in ledger.evaluate_claims(res)}
    assert exp["landing.slice"] == "differs" and exp["in_target_zone.kick"] == "reproduced"
    assert exp["table1.kick.theta11"] == ledger.BY_CONSTRUCTION and exp["table1.kick.theta2"] == "differs"
    assert exp["table1.kick.theta1"] == ledger.WITHIN_1DEG


def _swing_results(tau7=None, tau9=None, tau10=None, q9=None, tau_in=2.0, tau_g=1.0, n=201, T=0.3, qj=None):
    """Results with closed-form torque and angle curves of s = t/T for every serve (torques are
    functions ``f(s, serve)``, ``q9`` a function of s, ``qj`` {joint: f(s, serve)} in rad; the other
    joints carry 1 N m and 0 rad)."""
    s = np.linspace(0.0, 1.0, n)  # step 0.005: s = 0.25, 0.7, 0.85, 0.9 are samples
    out = _base_results()
    for name in SERVES:
        tau = np.ones((n, 12))
        for j, f in ((7, tau7), (9, tau9), (10, tau10)):
            if f is not None:
                tau[:, j - 1] = f(s, name)
        q = np.zeros((n, 12))
        if q9 is not None:
            q[:, 8] = q9(s)
        for j, f in (qj or {}).items():
            q[:, j - 1] = f(s, name)
        out["serves"][name].update(t=s * T, T=T, q=q, tau=tau, tau_in=np.full((n, 12), tau_in),
                                   tau_g=np.full((n, 12), tau_g))
    return out


def _rows(**kw):
    return {r.id: r for r in ledger.evaluate_claims(_swing_results(**kw))}


def test_flat_theta7_plateau_then_reversal_on_closed_forms():
    """(Migrated from the old dynamics.torque_claims test.) tau7 = 10 + 2 s up to s = 0.9, then -10:
    on s in [0, 0.85] it runs from 10 to 11.7 N m (spread 1.7 / 11.7), its mean is 10 + 2 * 0.425,
    and it is -10 N m from s = 0.9 on."""
    st = _rows(tau7=lambda s, n: np.where(s < 0.9, 10.0 + 2.0 * s, -10.0))
    assert st["torque7.flat.plateau"].status == "reproduced"
    assert st["torque7.flat.plateau"].value == pytest.approx(1.7 / 11.7, rel=1e-12)
    rev = st["torque7.flat.reversal"]
    assert rev.status == "reproduced" and rev.value == pytest.approx(10.0 / 10.85, rel=1e-12)
    assert "first reversal at s = 0.900" in rev.regenerated


def test_almost_constant_bounds_every_value():
    """A linear drift from 0.5 to 1.5 times its mean over s in [0, 0.85] has std/mean = 1/sqrt(12)
    = 0.29 (it passed the old ledger's 0.3) but relative spread 1 / 1.5: not 'almost constant'.
    A torque growing from zero (s^2) has spread 1; one that keeps its sign does not reverse."""
    drift = lambda s, n: 1.0 + (s / 0.85 - 0.5)
    st = _rows(tau7=drift)
    assert st["torque7.flat.plateau"].value == pytest.approx(1.0 / 1.5, rel=1e-12)
    assert st["torque7.flat.plateau"].status == "differs"
    st = _rows(tau7=lambda s, n: -(s**2))
    assert st["torque7.flat.plateau"].value == pytest.approx(1.0, rel=1e-12)
    assert st["torque7.flat.reversal"].status == "differs" and st["torque7.flat.reversal"].value < 0


@pytest.mark.parametrize("n,status", [(2, "differs"), (3, "differs"), (4, "reproduced"), (8, "reproduced")])
def test_small_then_rising_for_powers_of_s(n, status):
    """tau7 = -s^n: max on [0, 0.7] / max on [0.85, 1] = 0.7^n (0.49, 0.343, 0.240, 0.058) against
    the limit 0.33 ('faster than cubic')."""
    st = _rows(tau7=lambda s, name: -(s**n))
    for serve in ("slice", "kick"):
        r = st[f"torque7.{serve}.small_then_rising"]
        assert r.value == pytest.approx(0.7**n, rel=1e-12) and r.status == status


def test_small_then_rising_windows():
    """A step to 50 N m at s = 0.85 (from 1 N m): ratio 1/50. A rise confined to s in (0.7, 0.85)
    is 'near impact' too (ratio 0); a constant is not small (ratio 1)."""
    st = _rows(tau7=lambda s, n: np.where(s < 0.85, 1.0, 50.0))
    assert st["torque7.slice.small_then_rising"].value == pytest.approx(1.0 / 50.0)
    st = _rows(tau7=lambda s, n: np.clip((s - 0.7) / 0.15, 0.0, 1.0))
    assert st["torque7.kick.small_then_rising"].value == pytest.approx(0.0, abs=1e-12)
    assert st["torque7.kick.small_then_rising"].status == "reproduced"
    st = _rows(tau7=lambda s, n: 40.0 + 0.0 * s)
    assert st["torque7.kick.small_then_rising"].status == "differs"


def test_profile_difference_closed_forms():
    """Same shape sin(2 pi s), amplitudes k:1 -> d = 1 - 1/k; equal amplitudes -> 0; sin against cos
    (uncorrelated) -> about sqrt(2)."""
    amp = {"flat": 1.0, "slice": 1.2, "kick": 1.0}
    st = _rows(tau9=lambda s, n: amp[n] * np.sin(2 * np.pi * s), tau7=lambda s, n: np.sin(2 * np.pi * s))
    assert st["torque9_similar_across_serves"].value == pytest.approx(1 - 1 / 1.2, rel=1e-9)
    assert st["torque9_similar_across_serves"].status == "reproduced"
    assert st["torque7_differs_across_serves"].value == pytest.approx(0.0, abs=1e-12)
    assert st["torque7_differs_across_serves"].status == "differs"
    st = _rows(tau9=lambda s, n: (3.0 if n == "kick" else 1.0) * np.sin(2 * np.pi * s),
               tau7=lambda s, n: np.cos(2 * np.pi * s) if n == "slice" else np.sin(2 * np.pi * s))
    assert st["torque9_similar_across_serves"].value == pytest.approx(2.0 / 3.0, rel=1e-9)
    assert st["torque9_similar_across_serves"].status == "differs"
    # On the 101 points of s in [0, 1] (both ends): sum cos^2 = 51, sum sin^2 = 50, sum (sin - cos)^2 = 101,
    # so d = 1 / sqrt(51 / 101) (sqrt(2) = 1.414 in the continuum).
    assert st["torque7_differs_across_serves"].value == pytest.approx(np.sqrt(101 / 51), rel=1e-9)
    assert st["torque7_differs_across_serves"].status == "reproduced"


def test_wrist_claims_on_closed_forms():
    """tau9 = A sin(2 pi s) with A = 3 N m for the slice, 1 N m otherwise; tau10 = the same 1 N m
    sine for every serve; theta9 = 5 deg * s, theta10 constant."""
    sine = lambda s, n: (3.0 if n == "slice" else 1.0) * np.sin(2 * np.pi * s)
    st = _rows(tau9=sine, tau10=lambda s, n: np.sin(2 * np.pi * s), q9=lambda s: np.deg2rad(5.0) * s)
    r = st["torque9_variation_largest_for_slice"]
    assert r.status == "reproduced" and r.value == pytest.approx(3.0, rel=1e-9)
    r = st["torque10_variation_largest_for_slice"]
    assert r.status == "differs" and r.value == pytest.approx(1.0, rel=1e-9)  # a tie is not "largest"
    assert st["torque10_largest_for_slice"].status == "differs"
    for serve in SERVES:  # a full sine: relative spread 2; peaks 1 or 3 N m against 2 N m
        for j in (9, 10):
            assert st[f"wrist_torques_vary.{serve}.theta{j}"].value == pytest.approx(2.0, rel=1e-9)
            assert st[f"wrist_torques_vary.{serve}.theta{j}"].status == "reproduced"
        assert st[f"wrist_torques_substantial.{serve}.theta10"].value == pytest.approx(1.0, rel=1e-9)
        assert st[f"wrist_torques_substantial.{serve}.theta10"].status == "differs"
        assert st[f"quiet_angles.{serve}.theta9"].value == pytest.approx(5.0)
        assert st[f"quiet_angles.{serve}.theta9"].status == "reproduced"
        assert st[f"quiet_angles.{serve}.theta10"].value == 0.0
    assert st["wrist_torques_substantial.slice.theta9"].value == pytest.approx(3.0, rel=1e-9)
    assert st["wrist_torques_substantial.slice.theta9"].status == "reproduced"
    st = _rows(tau9=sine, tau10=lambda s, n: (2.5 if n == "slice" else 2.0) + 0.0 * s, q9=lambda s: np.deg2rad(30.0) * s)
    assert st["torque10_largest_for_slice"].value == pytest.approx(1.25) and st["torque10_largest_for_slice"].status == "reproduced"
    assert st["wrist_torques_substantial.slice.theta10"].value == pytest.approx(2.5)
    assert st["wrist_torques_substantial.slice.theta10"].status == "reproduced"
    assert st["wrist_torques_vary.flat.theta10"].value == 0.0 and st["wrist_torques_vary.flat.theta10"].status == "differs"
    assert st["quiet_angles.slice.theta9"].status == "differs"  # 30 deg > 10 deg


def test_expected_by_id_overrides_one_expanded_claim(tmp_path):
    """data/claims.toml expects the flat's theta10 to be quiet in paper mode only: the override
    reaches that one expanded claim in that one mode."""
    exp = {m: {r.id: r.expected for r in ledger.evaluate_claims({**_swing_results(), "mode": m})}
           for m in ("paper", "physics")}
    assert exp["paper"]["quiet_angles.flat.theta10"] == "reproduced"
    assert exp["physics"]["quiet_angles.flat.theta10"] == "differs"
    assert exp["paper"]["quiet_angles.flat.theta9"] == exp["paper"]["quiet_angles.slice.theta10"] == "differs"
    text = (data_dir() / "claims.toml").read_text()
    line = 'expected_by_id = { "quiet_angles.flat.theta10" = { paper = "reproduced" } }'
    assert line in text
    p = tmp_path / "claims.toml"
    p.write_text(text.replace(line, 'expected_by_id = { "quiet_angles.lob.theta10" = "reproduced" }', 1))
    with pytest.raises(DataFileError, match="does not expand to"):
        ledger.load_claims(p)
    p.write_text(text.replace(line, 'expected_by_id = { "quiet_angles.flat.theta10" = { paper = "maybe" } }', 1))
    with pytest.raises(DataFileError, match="expects 'maybe'"):
        ledger.load_claims(p)


@pytest.mark.parametrize("tau_in,status", [(2.0, "reproduced"), (0.5, "differs")])
def test_inertial_dominance_per_joint(tau_in, status):
    st = _rows(tau_in=tau_in, tau_g=-1.0)
    for serve in SERVES:
        for j in range(6, 11):
            r = st[f"inertial_dominance.{serve}.theta{j}"]
            assert r.value == pytest.approx(tau_in) and r.status == status


def test_inertial_dominance_is_a_mean_magnitude():
    """tau_in alternating +-2 N m, tau_g = 1 N m: mean magnitude ratio 2 (a signed mean would give 0);
    only samples with s > 0.7 count, so a huge early inertial torque changes nothing."""
    res = _swing_results()
    for serve in SERVES:
        r = res["serves"][serve]
        s = np.asarray(r["t"]) / r["T"]
        ti = np.where(np.arange(s.size) % 2 == 0, 2.0, -2.0)[:, None] * np.ones((1, 12))
        ti[s <= 0.7] = 1e6
        r["tau_in"] = ti
    st = {r.id: r for r in ledger.evaluate_claims(res)}
    assert st["inertial_dominance.kick.theta8"].value == pytest.approx(2.0)


def test_predicate_fields_are_checked(tmp_path):
    text = (data_dir() / "claims.toml").read_text()
    bad = text.replace("window = [[0.0, 0.7], [0.85, 1.0]]", "window = [[0.0, 0.7]]", 1)
    p = tmp_path / "claims.toml"
    p.write_text(bad)
    with pytest.raises(DataFileError, match="torque7.{serve}.small_then_rising.*window"):
        ledger.load_claims(p)
    p.write_text(text.replace('regenerated = "torque_plateau"\nserves = ["flat"]\njoints = [7]',
                              'regenerated = "torque_plateau"\nserves = ["flat"]\njoints = [7, 8]', 1))
    with pytest.raises(DataFileError, match="exactly one joint"):
        ledger.load_claims(p)


def test_missing_results_are_not_reproducible():
    rows = ledger.evaluate_claims({"serves": {"flat": {}}})
    assert {r.status for r in rows} == {"not reproducible"}
    res = _base_results()
    res["serves"]["kick"]["launch_velocity"]["physics"] = None  # the aero aim solve failed
    assert _row(ledger.evaluate_claims(res), "launch_velocity.kick.physics").status == "not reproducible"


def _count_assumed_entries():
    """Independent count: walk the raw TOML of every parameter file."""
    def walk(t):
        if "value" in t:
            return int(t.get("origin") in ("assumption", "literature"))
        return sum(walk(v) for v in t.values() if isinstance(v, dict))
    return sum(walk(tomllib.loads(p.read_text())) for p in sorted(data_dir().glob("*.toml"))
               if p.name not in params.NON_PARAMETER_FILES)


def test_write_claims_table_and_assumptions(tmp_path):
    rows = ledger.evaluate_claims(_swing_results())
    path = ledger.write_claims(rows, tmp_path / "paper", mode="paper")
    text = path.read_text()
    assert path.name == "claims.md"
    assert "| id | where | published | regenerated | threshold | status | reason |" in text
    counts = {st: sum(r.status == st for r in rows) for st in ledger.STATUSES}
    assert "Summary: " + ", ".join(f"{n} {st}" for st, n in counts.items()) + f" of {len(rows)} claims" in text
    for r in rows:
        assert f"| `{r.id}` |" in text
    claims_part, assumptions = text.split("## Assumptions and literature inputs")
    n = sum(line.startswith("| ") and not line.startswith("| file") for line in assumptions.splitlines())
    assert n == _count_assumed_entries() > 0
    assert "| paper |" not in assumptions  # the paper's own numbers are not assumptions
    assert all(line.count(" | ") == 6 for line in claims_part.splitlines() if line.startswith("| `"))
    again = ledger.write_claims(rows, tmp_path / "other", mode="paper")
    assert again.read_bytes() == path.read_bytes()
    assert sorted(p.name for p in path.parent.iterdir()) == ["claims.md"]


@pytest.mark.parametrize("edit,match", [
    ('check = "close"', "check"),
    ('published = "serve.{serve}.launch_velocity"', "not a key of paper.toml"),
    ('expected = "reproduced"', "expects"),
])
def test_malformed_claims_file(tmp_path, edit, match):
    text = (data_dir() / "claims.toml").read_text()
    bad = {'check = "close"': 'check = "roughly"',
           'published = "serve.{serve}.launch_velocity"': 'published = "serve.{serve}.launch_speed"',
           'expected = "reproduced"': 'expected = "maybe"'}[edit]
    p = tmp_path / "claims.toml"
    p.write_text(text.replace(edit, bad, 1))
    with pytest.raises(DataFileError, match=match):
        ledger.load_claims(p)


def test_duplicate_id_rejected(tmp_path):
    text = (data_dir() / "claims.toml").read_text()
    first = text[text.index("\n[[claim]]\n") + 1:]
    first = first[:first.index("\n[[", 1)]
    p = tmp_path / "claims.toml"
    p.write_text(text + "\n" + first + "\n")
    with pytest.raises(DataFileError, match="duplicate"):
        ledger.load_claims(p)


# --------------------------------------------------------------------------------------------
# Every comparison on both sides of its threshold: synthetic claims with nonzero tolerances, so a
# tolerance applied the wrong way (subtracted instead of added, <= for >=) flips a status
# --------------------------------------------------------------------------------------------
def _claim(check, tolerance, unit, regenerated, **kw):
    c = {"id": f"synthetic.{check}", "where": "test", "statement": "test", "regenerated": regenerated,
         "check": check, "tolerance": tolerance, "unit": unit, "expected": "reproduced", "reason": "test",
         "serves": ["flat"]}
    c.update(kw)
    if "published" not in c:
        c.setdefault("published_text", "test")
    return c


def _status_of(claim, **flat):
    res = _base_results()
    res["serves"]["flat"].update(flat)
    (row,) = ledger.evaluate_claims(res, [claim])
    return row


@pytest.mark.parametrize("value,status", [(0.29, "reproduced"), (-0.29, "reproduced"), (0.31, "differs"),
                                          (-0.31, "differs")])
def test_close_tolerance_both_sides(value, status):
    """|regenerated - published| <= 0.3: 0.99 + 0.29 and 0.99 - 0.29 pass, +-0.31 fail."""
    c = _claim("close", 0.3, "1", "serves.{serve}.normal_dot", published="claims.normal_dot_min")
    r = _status_of(c, normal_dot=0.99 + value)
    assert r.status == status and r.value == pytest.approx(abs(value), abs=1e-12)
    assert r.tolerance == "abs diff ≤ 0.3"


@pytest.mark.parametrize("d,status,detail", [
    (0.004, "reproduced", "within half the printed digit, 0.005 deg"),
    (-0.006, ledger.WITHIN_1DEG, "off by 0.006 deg"),
    (0.99, ledger.WITHIN_1DEG, "off by 0.99 deg"),
    (-1.01, "differs", "by 1.01 deg"),
    (29.17, "differs", "by 29.17 deg"),
])
def test_table1_grades(d, status, detail):
    """A Table 1 cell: within half the printed digit -> reproduced; within 1 deg -> 'within 1°';
    beyond -> differs, each with the difference in the row."""
    res = _base_results()
    q = _pub("serve.slice.q_final")
    q[4] += d
    res["serves"]["slice"]["q_final_deg"] = q
    r = _row(ledger.evaluate_claims(res), "table1.slice.theta5")
    assert r.status == status and r.detail == detail and r.value == pytest.approx(abs(d), abs=1e-9)
    assert f"regenerated - published {'+' if d >= 0 else '-'}{abs(d):g} deg" in r.regenerated
    assert r.tolerance == "abs diff ≤ 0.005 deg; ≤ 1 deg: within 1°"
    assert r.verdict == f"{status} ({detail})"


@pytest.mark.parametrize("value,status", [(0.95, "reproduced"), (0.93, "differs")])
def test_at_least_tolerance_lowers_the_bound(value, status):
    """>= published - tolerance: 0.99 - 0.05 = 0.94 (0.95 passes; with the tolerance added, 1.04,
    it would not)."""
    c = _claim("at_least", 0.05, "1", "serves.{serve}.normal_dot", published="claims.normal_dot_min")
    r = _status_of(c, normal_dot=value)
    assert r.status == status and r.tolerance == "≥ 0.94"


@pytest.mark.parametrize("value,status", [(0.2, "reproduced"), (-0.2, "reproduced"), (0.4, "differs"),
                                          (-0.4, "differs")])
def test_at_most_bounds_the_magnitude(value, status):
    c = _claim("at_most", 0.3, "m/s", "serves.{serve}.kkt_residual")
    r = _status_of(c, kkt_residual=value)
    assert r.status == status and r.tolerance == "≤ 0.3 m/s"


@pytest.mark.parametrize("value,status", [(1.5, "reproduced"), (0.5, "differs"), (1.0, "differs")])
def test_above_is_strict(value, status):
    c = _claim("above", 1.0, "deg", "serves.{serve}.angle_normal_racket_deg")
    r = _status_of(c, angle_normal_racket_deg=value)
    assert r.status == status and r.tolerance == "> 1 deg"


@pytest.mark.parametrize("T,status", [(0.36, "reproduced"), (0.24, "reproduced"), (0.38, "differs"),
                                      (0.22, "differs")])
def test_within_tolerance_widens_the_range(T, status):
    """[0.25 - 0.02, 0.35 + 0.02] s."""
    c = _claim("within", 0.02, "s", "serves.{serve}.T", published=["claims.swing_time_min", "claims.swing_time_max"])
    r = _status_of(c, T=T)
    assert r.status == status and r.tolerance == "0.23 to 0.37 s"


@pytest.mark.parametrize("residual,status", [([0.0, 0.5e-9], "reproduced"), ([0.0, 2e-9], "differs"),
                                             ([2e-9, 2e-9], "differs")])
def test_flat_bounds_range_and_size(residual, status):
    """Range and maximum both <= 1e-9: a constant 2e-9 is flat but not at numerical precision."""
    c = _claim("flat", 1e-9, "m/s", "serves.{serve}.kkt_residual_sweep.residual")
    r = _status_of(c, kkt_residual_sweep={"T": [0.2, 0.4], "residual": residual})
    assert r.status == status


def test_enforced_claim_passes_as_by_construction():
    c = _claim("at_most", 0.3, "m/s", "serves.{serve}.kkt_residual", enforced_by="an equality constraint",
               expected=ledger.BY_CONSTRUCTION)
    r = _status_of(c, kkt_residual=0.2)
    assert r.status == ledger.BY_CONSTRUCTION and r.verdict == "holds by construction (an equality constraint)"
    assert _status_of(c, kkt_residual=0.4).status == "differs"  # an enforced claim can still fail


# Predicates of data/claims.toml at values just inside and just outside their thresholds
def _pred_rows(res):
    return {r.id: r for r in ledger.evaluate_claims(res)}


def _ramp(a):
    """tau = a + (1 - a) min(s / 0.85, 1): on s in [0, 0.85] from a to 1, relative spread 1 - a."""
    return lambda s, n: a + (1.0 - a) * np.minimum(s / 0.85, 1.0)


@pytest.mark.parametrize("a,status", [(0.78, "reproduced"), (0.72, "differs")])
def test_plateau_threshold(a, status):
    r = _rows(tau7=_ramp(a))["torque7.flat.plateau"]
    assert r.value == pytest.approx(1.0 - a, rel=1e-9) and r.status == status and r.tolerance == "≤ 0.25"


@pytest.mark.parametrize("late,status", [(-0.01, "reproduced"), (0.01, "differs")])
def test_sign_reversal_threshold(late, status):
    """1 N m up to s = 0.9 (mean 1 on [0, 0.85]), then -0.01 (reverses: r = 0.01) or +0.01 N m (keeps
    its sign: r = -0.01)."""
    r = _rows(tau7=lambda s, n: np.where(s < 0.9, 1.0, late))["torque7.flat.reversal"]
    assert r.value == pytest.approx(-late, rel=1e-9) and r.status == status and r.tolerance == "> 0"


@pytest.mark.parametrize("r0,status", [(0.30, "reproduced"), (0.36, "differs")])
def test_small_then_rising_threshold(r0, status):
    st = _rows(tau7=lambda s, n: np.where(s < 0.85, r0, 1.0))
    for serve in ("slice", "kick"):
        r = st[f"torque7.{serve}.small_then_rising"]
        assert r.value == pytest.approx(r0, rel=1e-9) and r.status == status and r.tolerance == "≤ 0.33"


@pytest.mark.parametrize("deg,status", [(9.5, "reproduced"), (10.5, "differs")])
def test_angle_range_threshold(deg, status):
    r = _rows(q9=lambda s: np.deg2rad(deg) * s)["quiet_angles.kick.theta9"]
    assert r.value == pytest.approx(deg, rel=1e-9) and r.status == status and r.tolerance == "≤ 10 deg"


@pytest.mark.parametrize("peak,status", [(2.1, "reproduced"), (1.9, "differs")])
def test_torque_peak_threshold(peak, status):
    r = _rows(tau9=lambda s, n: -peak * s)["wrist_torques_substantial.flat.theta9"]
    assert r.value == pytest.approx(peak, rel=1e-9) and r.status == status and r.tolerance == "≥ 2 N m"


@pytest.mark.parametrize("v,status", [(0.55, "reproduced"), (0.45, "differs")])
def test_torque_variation_threshold(v, status):
    r = _rows(tau10=lambda s, n: 1.0 - v * s)["wrist_torques_vary.slice.theta10"]
    assert r.value == pytest.approx(v, rel=1e-9) and r.status == status and r.tolerance == "≥ 0.5"


@pytest.mark.parametrize("k,status", [(1.05, "reproduced"), (0.95, "differs")])
def test_ranking_ratio_threshold(k, status):
    """The slice's tau9, tau10 k times the others': ratio k against 1 (a dimensionless threshold)."""
    f = lambda s, n: (k if n == "slice" else 1.0) * np.sin(2 * np.pi * s)
    st = _rows(tau9=f, tau10=f)
    for cid in ("torque9_variation_largest_for_slice", "torque10_variation_largest_for_slice",
                "torque10_largest_for_slice"):
        assert st[cid].value == pytest.approx(k, rel=1e-9) and st[cid].status == status
        assert st[cid].tolerance == "> 1"


@pytest.mark.parametrize("k,similar,differ", [(1.3, "reproduced", "differs"), (1.4, "differs", "differs"),
                                              (1.9, "differs", "differs"), (2.1, "differs", "reproduced")])
def test_profile_difference_thresholds(k, similar, differ):
    """Amplitudes k:1 give d = 1 - 1/k: 0.231, 0.286 around 0.25; 0.474, 0.524 around 0.5."""
    f = lambda s, n: (k if n == "kick" else 1.0) * np.sin(2 * np.pi * s)
    st = _rows(tau9=f, tau7=f)
    for cid, status, op in (("torque9_similar_across_serves", similar, "≤ 0.25"),
                            ("torque7_differs_across_serves", differ, "≥ 0.5")):
        assert st[cid].value == pytest.approx(1 - 1 / k, rel=1e-9) and st[cid].status == status
        assert st[cid].tolerance == op


@pytest.mark.parametrize("k,status", [(1.3, "reproduced"), (1.4, "differs")])
def test_angle_profile_thresholds(k, status):
    """theta9 and theta10 from a common start, 20 deg sin(pi s / 2) with amplitude k for the kick:
    d = 1 - 1/k (0.231, 0.286) against 0.25; a constant offset of every angle changes nothing
    (the profiles are changes from theta_j(0))."""
    f = lambda s, n: np.deg2rad(60.0 + (k if n == "kick" else 1.0) * 20.0 * np.sin(np.pi * s / 2))
    st = _rows(qj={9: f, 10: f})
    for cid in ("theta9_angles_similar", "theta10_slice_kick_angles_similar"):
        assert st[cid].value == pytest.approx(1 - 1 / k, rel=1e-9) and st[cid].status == status
        assert st[cid].tolerance == "≤ 0.25"


@pytest.mark.parametrize("slice_change,status", [(0.1, "holds by construction"), (0.0, "differs"), (-0.1, "differs")])
def test_angle_increase_threshold(slice_change, status):
    """theta7 rises 30 deg for flat and kick; the slice's net change is +0.1, 0 or -0.1 deg (a bump
    mid-swing does not count: the trend is the net change; no change is no increase)."""
    f = lambda s, n: np.deg2rad((slice_change if n == "slice" else 30.0) * s + 5.0 * s * (1.0 - s))
    r = _rows(qj={7: f})["theta7_increases"]
    assert r.value == pytest.approx(slice_change, abs=1e-9) and r.status == status and r.tolerance == "> 0 deg"


@pytest.mark.parametrize("ratio,status", [(1.05, "reproduced"), (0.95, "differs")])
def test_inertial_dominance_threshold(ratio, status):
    r = _rows(tau_in=ratio, tau_g=1.0)["inertial_dominance.slice.theta7"]
    assert r.value == pytest.approx(ratio) and r.status == status and r.tolerance == "≥ 1"


def _elevated(deg, speed=40.0):
    e = np.deg2rad(deg)
    return [0.0, speed * np.cos(e), speed * np.sin(e)]


@pytest.mark.parametrize("kick_deg,status", [(6.5, "reproduced"), (5.5, "differs")])
def test_racket_elevation_threshold(kick_deg, status):
    """Elevation kick 6.5 or 5.5 deg against slice 1 deg, flat 0: difference 5.5 / 4.5 deg against 5."""
    res = _base_results()
    for s, deg in (("flat", 0.0), ("slice", 1.0), ("kick", kick_deg)):
        res["serves"][s]["racket_velocity"] = _elevated(deg)
    r = _row(ledger.evaluate_claims(res), "racket_velocity_most_upward.kick")
    assert r.value == pytest.approx(kick_deg - 1.0, rel=1e-9) and r.status == status and r.tolerance == "> 5 deg"


@pytest.mark.parametrize("k,status", [(1.02, "reproduced"), (0.98, "differs")])
def test_head_path_ratio_thresholds(k, status):
    """The slice's head k times as far from the torso axis as the flat's (on average), and its lateral
    range k times the largest other's (a kick that the torso claim does not compare with is farther)."""
    res = _base_results()
    flat = np.array([1.0, 0.8, 0.6])
    res["serves"]["flat"]["head_path"]["torso_axis_distance"] = flat.tolist()
    res["serves"]["slice"]["head_path"]["torso_axis_distance"] = (k * flat).tolist()
    res["serves"]["kick"]["head_path"]["torso_axis_distance"] = (2.0 * flat).tolist()
    res["serves"]["slice"]["head_path"]["lateral"] = [2.0, 2.0 + k, 2.5]  # range k
    res["serves"]["flat"]["head_path"]["lateral"] = [3.0, 2.5, 2.0]      # range 1
    res["serves"]["kick"]["head_path"]["lateral"] = [2.0, 2.5, 2.8]      # range 0.8
    st = _pred_rows(res)
    for cid in ("head_far_from_torso_axis.slice", "head_lateral_excursion.slice"):
        assert st[cid].value == pytest.approx(k, rel=1e-9) and st[cid].status == status and st[cid].tolerance == "> 1"


@pytest.mark.parametrize("below_kick,status", [(3, "reproduced"), (2, "differs"), (1, "differs")])
def test_below_shoulder_threshold(below_kick, status):
    """Of 10 samples the slice's head is below the shoulder for 2; the kick's for 3 (longer), 2 (a tie)
    or 1."""
    res = _base_results()
    res["serves"]["slice"]["head_path"]["height_above_shoulder"] = [-0.1] * 2 + [0.1] * 8
    res["serves"]["kick"]["head_path"]["height_above_shoulder"] = [-0.1] * below_kick + [0.1] * (10 - below_kick)
    res["serves"]["flat"]["head_path"]["height_above_shoulder"] = [-0.1] * 10  # not compared
    r = _row(ledger.evaluate_claims(res), "head_below_shoulder_longer.kick")
    assert r.value == pytest.approx((below_kick - 2) / 10) and r.status == status and r.tolerance == "> 0"


@pytest.mark.parametrize("angle,aligned,deviates", [(0.9, "reproduced", "differs"), (1.1, "differs", "reproduced")])
def test_face_normal_angle_thresholds(angle, aligned, deviates):
    """angle(n, v_racket) <= 1 deg for the flat's 'aligns perfectly', > 1 deg for the slice's deviation."""
    res = _base_results()
    for s in SERVES:
        res["serves"][s]["angle_normal_racket_deg"] = angle
        res["serves"][s]["angle_normal_ball_deg"] = 0.0  # the other angle is not read
    st = _pred_rows(res)
    assert st["face_aligned.flat"].status == aligned and st["face_deviates.slice"].status == deviates


def test_launch_vz_ranking():
    res = _base_results()
    assert _row(ledger.evaluate_claims(res), "launch_vz.kick.least_negative").status == "reproduced"
    res["serves"]["kick"]["launch_velocity"]["paper"] = _pub("serve.kick.launch_velocity") * [1, 1, 4]  # -4.68
    r = _row(ledger.evaluate_claims(res), "launch_vz.kick.least_negative")
    assert r.status == "differs" and r.value == pytest.approx(-4.68 - (-3.49))


# --------------------------------------------------------------------------------------------
# Every status on one hand-built results dict
# --------------------------------------------------------------------------------------------
def test_every_status_on_hand_built_results():
    """Table 1 cells at 0, 0.5 and 2 deg off, the frozen grip, and the swings left out (the Sec. 5
    claims): the five statuses."""
    res = _base_results()
    q = _pub("serve.flat.q_final")
    q[1] += 0.5
    q[2] += 2.0
    res["serves"]["flat"]["q_final_deg"] = q
    st = {r.id: r.status for r in ledger.evaluate_claims(res)}
    assert st["table1.flat.theta1"] == "reproduced"
    assert st["table1.flat.theta11"] == st["table1.flat.theta12"] == ledger.BY_CONSTRUCTION
    assert st["table1.flat.theta2"] == ledger.WITHIN_1DEG
    assert st["table1.flat.theta3"] == "differs"
    assert st["face_aligned.flat"] == "reproduced"
    res["serves"]["flat"].pop("angle_normal_racket_deg")
    assert _row(ledger.evaluate_claims(res), "face_aligned.flat").status == "not reproducible"
    assert st["torque7.flat.plateau"] == "not reproducible"  # no t, q, tau in these results
    assert set(st.values()) == set(ledger.STATUSES)


def test_threshold_units():
    """Each threshold carries the unit of what the check compares: ratios and spreads none, the
    torque peak N m, angles deg, speeds m/s."""
    rows = {r.id: r for r in ledger.evaluate_claims(_swing_results())}
    claims = {c["id"]: c for c in ledger.load_claims()}
    dimensionless = {"torque_plateau", "torque_sign_reversal", "torque_small_then_rising", "torque_variation",
                     "largest_variation_for", "largest_peak_for", "profiles_similar", "profiles_differ",
                     "inertial_dominance", "angle_profiles_similar"}
    for cid, c in claims.items():
        if c["check"] == "predicate":
            pred = c["regenerated"]
            want = {"angle_range": "deg", "torque_peak_at_least": "N m", "angle_increases": "deg"}.get(pred)
            if pred == "ranked_first":
                want = c["quantity_unit"] if c["compare"] == "difference" else "1"
            assert c["unit"] == (want or "1"), cid
            if pred in dimensionless or c["unit"] == "1":
                assert rows[cid].tolerance == f"{ledger.PREDICATE_OPS[pred]} {c['tolerance']:g}", cid
            else:
                assert rows[cid].tolerance == f"{ledger.PREDICATE_OPS[pred]} {c['tolerance']:g} {c['unit']}", cid
    assert rows["torque9_variation_largest_for_slice"].tolerance == "> 1"


def test_one_launch_vector_tolerance():
    """The launch-vector claims (vacuum and aerodynamic) use one tolerance: half the printed digit."""
    tols = {c["tolerance"] for c in ledger.load_claims() if c["id"].startswith("launch_velocity.")}
    assert tols == {0.005}


# --------------------------------------------------------------------------------------------
# Validation of the status fields
# --------------------------------------------------------------------------------------------
_SPEED = 'enforced_by = "the aim solve takes v_0 as its speed"\nexpected = "holds by construction"'


@pytest.mark.parametrize("old,new,match", [
    (_SPEED, 'expected = "holds by construction"', "names no enforced_by"),
    (_SPEED, 'enforced_by = "the aim solve takes v_0 as its speed"\nexpected = "reproduced"', "not 'reproduced'"),
    (_SPEED, 'enforced_by = ""\nexpected = "holds by construction"', "non-empty"),
    ('near_tolerance = 1.0\nunit = "deg"', 'near_tolerance = 2.0\nunit = "deg"', "near_tolerance"),
    ('near_tolerance = 1.0\nunit = "deg"\n', 'unit = "deg"\n', "has no near_tolerance"),
    ('measure = "elevation_deg"', 'measure = "median"', "measure"),
    ('compare = "ratio"\nagainst = ["flat"]', 'compare = "ratio"\nagainst = ["slice"]', "against"),
    ('quantity_unit = "deg"\ncheck = "predicate"\ntolerance = 5.0\nunit = "deg"',
     'quantity_unit = "deg"\ncheck = "predicate"\ntolerance = 5.0\nunit = "1"', "unit = quantity_unit"),
])
def test_status_and_ranking_fields_are_checked(tmp_path, old, new, match):
    text = (data_dir() / "claims.toml").read_text()
    assert old in text
    p = tmp_path / "claims.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(DataFileError, match=match):
        ledger.load_claims(p)


def test_by_construction_claims_name_their_input():
    """The claims an input enforces: the prescribed speeds, the frozen grip, the IK's face normal,
    the T interval, the KKT equality (21 rows) and the end postures that fix theta_7's net change
    (theta7_increases); nothing else."""
    enforced = {c["id"] for c in ledger.load_claims() if c.get("enforced_by")}
    want = ({f"speed.{s}" for s in SERVES} | {f"table1.{s}.theta{j}" for s in SERVES for j in (11, 12)}
            | {f"{k}.{s}" for k in ("normal_dot", "swing_time", "kkt_residual", "residual_flat_in_T") for s in SERVES}
            | {"theta7_increases"})
    assert enforced == want and len(want) == 22


def test_claims_files_stand_alone():
    """Reasons and sources cite the paper and primary sources, not project notes or history."""
    for name in ("claims.toml", "paper.toml"):
        text = (data_dir() / name).read_text()
        for bad in ("shared/", "notes/", "old ledger", "This checkout", "this checkout", "old version", "issue",
                    "brief", "New: ", "tests also keep"):
            assert bad not in text, (name, bad)


# --------------------------------------------------------------------------------------------
# The results keys the Sec. 4.3 claims read (pipeline.results_dict)
# --------------------------------------------------------------------------------------------
def test_head_path_measures_closed_form():
    """Hip at the origin, sternal notch straight above, head at (0.3, 0.4, 1.0), shoulder at 0.5 m:
    distance from the torso axis 0.5 m, 0.5 m above the shoulder, court x = 0.3 + 3 m. A tilted
    spine (hip to notch along (1, 0, 1)/sqrt 2) and the head at (1, 0, 0): distance 1/sqrt 2."""
    from types import SimpleNamespace

    from servelib.pipeline import head_path_measures

    pts = {"hip": np.zeros((2, 3)), "sternum": np.array([[0.0, 0.0, 0.5], [0.4, 0.0, 0.4]]),
           "shoulder": np.array([[0.2, 0.0, 0.5], [0.0, 0.0, 0.2]]),
           "head": np.array([[0.3, 0.4, 1.0], [1.0, 0.0, 0.0]])}
    chain = SimpleNamespace(points=lambda: pts)
    model = SimpleNamespace(server_position_C=np.array([3.0, 0.0, 0.0]))
    out = head_path_measures(chain, model)
    np.testing.assert_allclose(out["torso_axis_distance"], [0.5, 1 / np.sqrt(2)], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["height_above_shoulder"], [0.5, -0.2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["lateral"], [3.3, 4.0], rtol=0, atol=1e-15)


@pytest.fixture(scope="module")
def fresh(pipeline_run):
    """The pipeline's results dicts (paper/README.md schema) of both modes."""
    from servelib import pipeline

    return {m: pipeline.results_dict(pipeline_run(m)) for m in ("paper", "physics")}


def test_new_results_keys(fresh):
    """angle(n, v_racket) and angle(n, v_ball) agree with the vectors results.json gives; the head path
    ends at the impact point (court x) and has one value per sample."""
    for r in fresh.values():
        for s, d in r["serves"].items():
            n, v = np.array(d["face_normal"]), np.array(d["racket_velocity"])
            cos = n @ v / np.linalg.norm(v)
            assert d["angle_normal_racket_deg"] == pytest.approx(np.degrees(np.arccos(cos)), abs=1e-9)
            vb = np.array(d["launch_velocity"]["paper" if r["mode"] == "paper" else "physics_mode"])
            if r["mode"] == "paper":
                vb = _pub(f"serve.{s}.launch_velocity")  # paper mode launches the published vector
            cosb = n @ vb / np.linalg.norm(vb)
            assert d["angle_normal_ball_deg"] == pytest.approx(np.degrees(np.arccos(cosb)), abs=1e-6)
            hp = d["head_path"]
            assert all(len(hp[k]) == len(d["t"]) for k in ("torso_axis_distance", "height_above_shoulder", "lateral"))
            assert hp["lateral"][-1] == pytest.approx(d["impact_point"][0], abs=1e-5)
            assert min(hp["torso_axis_distance"]) > 0.0


# --------------------------------------------------------------------------------------------
# The statuses of data/claims.toml on fresh runs of both modes
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["paper", "physics"])
def test_statuses_are_the_expected_ones(fresh, mode):
    """Fails when a stage change moves any claim off the status data/claims.toml expects for this
    mode; every claim is computable from a full run, and the table's summary counts each status."""
    rows = ledger.evaluate_claims(fresh[mode])
    assert len(rows) == len(ledger.load_claims())
    off = [f"{r.id}: {r.verdict} (expected {r.expected}; {r.regenerated})" for r in ledger.mismatches(rows)]
    assert not off, "\n".join(off)
    assert not [r.id for r in rows if r.status == "not reproducible"]
    by_status = {st: [r for r in rows if r.status == st] for st in ledger.STATUSES}
    assert {r.id for r in by_status[ledger.BY_CONSTRUCTION]} == {c["id"] for c in ledger.load_claims()
                                                                  if c.get("enforced_by")}
    assert all(r.id.startswith("table1.") for r in by_status[ledger.WITHIN_1DEG])
    assert all(r.value is not None and 0.005 < r.value <= 1.0 for r in by_status[ledger.WITHIN_1DEG])
    text = ledger.claims_markdown(rows, mode)
    assert "Summary: " + ", ".join(f"{len(v)} {st}" for st, v in by_status.items()) in text
    assert "every status as data/claims.toml expects" in text
    # Cells up to the status hold no pipe, escaped or not: a plain split on "|" finds the status.
    table = [ln for ln in text.splitlines() if ln.startswith("| `")]
    assert len(table) == len(rows)
    for ln, r in zip(table, rows):
        assert [c.strip() for c in ln.split("|")][6] == r.verdict, r.id


def test_reversal_edges():
    """Zero torque before the reversal is not a reversal (the first one is where tau7 changes sign,
    s = 0.9); a zero mean before has no sign to reverse (value 0, not reproduced)."""
    st = _rows(tau7=lambda s, n: np.where(s <= 0.85, 10.0 + 2.0 * s, np.where(s < 0.9, 0.0, -10.0)))
    assert "first reversal at s = 0.900" in st["torque7.flat.reversal"].regenerated
    z = _rows(tau7=lambda s, n: np.where(s <= 0.85, 0.0, -10.0))["torque7.flat.reversal"]
    assert z.value == 0.0 and "is 0: no sign to reverse" in z.regenerated and z.status != "reproduced"


@pytest.mark.parametrize("bad", [None, [], {"serves": []}, {"mode": "paper"}])
def test_results_without_serves_are_an_input_error(bad):
    from servelib.errors import InputError

    with pytest.raises(InputError, match="results must be a dict with a 'serves' dict"):
        ledger.evaluate_claims(bad)


def test_claims_markdown_format_and_regenerated_texts(tmp_path):
    """Every table line of claims.md is a Markdown row ('| ... |'); the legend names Table 1; the
    regenerated text lists the serves' angle changes separated by ', '."""
    rows = ledger.evaluate_claims(_swing_results(qj={7: lambda s, n: 0.5 * s}))
    text = ledger.write_claims(rows, tmp_path / "paper", mode="paper").read_text()
    table = [ln for ln in text.splitlines() if ln.startswith("| ")]
    assert table and all(ln.endswith(" |") for ln in table)
    assert "*within 1°* (a Table 1 angle" in text
    inc = {r.id: r for r in rows}["theta7_increases"].regenerated
    deg = np.degrees(0.5)
    assert f"theta7(T) - theta7(0): flat +{deg:.2f}, slice +{deg:.2f}, kick +{deg:.2f} deg" in inc

