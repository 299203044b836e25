"""servelib.precision: written digits, the array grid, round-off bounds and the verdict of a pair,
against values worked by hand; data/replication.toml's own consistency rules."""

import math

import numpy as np
import pytest

from servelib import precision
from servelib.errors import DataFileError
from servelib.precision import Family, Precision, bound_text, round_sig, snap


def fam(**kw):
    base = dict(name="f", paths=("*",), digits=3, abs=0.0, rel=1e-2, compare="number", unit="1", reason="r")
    base.update(kw)
    return Family(**base)


@pytest.mark.parametrize("x, digits, want", [(19.999999999999982, 7, 20.0), (0.123456789, 3, 0.123),
                                              (-98765.4321, 2, -99000.0), (0.000123456, 2, 0.00012),
                                              (0.0, 4, 0.0), (7, 1, 7.0)])
def test_round_sig_by_hand(x, digits, want):
    assert round_sig(x, digits) == want


def test_round_sig_keeps_non_finite():
    assert math.isinf(round_sig(math.inf, 3)) and math.isnan(round_sig(math.nan, 3))


def test_snap_is_a_grid_relative_to_the_largest_magnitude():
    # largest |a| = 123.4 (decade 1e2): with 4 digits the grid is 0.1, so 1e-14 noise becomes exactly 0
    a = np.array([123.4, 1.23456, 1e-14, -0.04999])
    got = snap(a, 4)
    assert np.array_equal(got, [123.4, 1.2, 0.0, 0.0])
    assert not np.signbit(got[3])  # no negative zero
    assert np.array_equal(snap(np.zeros(3), 5), np.zeros(3))


def test_snap_moves_each_entry_by_at_most_half_a_grid_step():
    rng = np.random.default_rng(3)
    a = rng.normal(scale=40.0, size=500)
    q = 10.0 ** (math.floor(math.log10(np.abs(a).max())) - 6)
    assert np.abs(snap(a, 7) - a).max() <= 0.5 * q * (1 + 1e-12)


def test_bound_text_and_written_round_off():
    assert bound_text(1e-12) == "< 1e-12"
    f = fam(compare="bound", abs=1e-12, rel=0.0, digits=1)
    assert f.written(7.1e-15) == "< 1e-12" and f.written(-3e-13) == "< 1e-12"
    assert f.written(2.3e-9) == 2e-9  # above the bound the value is written (a residual that is not round-off)


def test_agree_number_at_the_edge_of_the_tolerance():
    f = fam(abs=1e-6, rel=1e-3)
    # tolerance = 1e-6 + 1e-3 * 10 = 0.010001
    assert f.agree(10.0, 10.01)[0]
    ok, d, tol = f.agree(10.0, 10.0102)
    assert not ok and d == pytest.approx(0.0102) and tol == pytest.approx(0.010001)


def test_agree_bound_exact_and_report():
    b = fam(compare="bound", abs=1e-12, rel=0.0, digits=1)
    assert b.agree("< 1e-12", "< 1e-12")[0]
    assert not b.agree("< 1e-12", 3e-9)[0]   # a residual that left round-off is a disagreement
    e = fam(compare="exact")
    assert e.agree("met", "met")[0] and not e.agree("met", "not met")[0]
    r = fam(compare="report")
    assert r.agree(17, 23) == (True, 6.0, None)


def test_nan_agrees_only_with_nan():
    f = fam()
    assert f.agree(math.nan, math.nan)[0] and not f.agree(math.nan, 1.0)[0]


def _write(tmp_path, body):
    (tmp_path / "replication.toml").write_text(body)
    return str(tmp_path / "replication.toml")


FAM = 'name = "{n}"\npaths = {p}\ndigits = {d}\nabs = 0.0\nrel = {r}\ncompare = "number"\nunit = "1"\nreason = "x"\n'


def test_rel_finer_than_the_last_written_digit_is_refused(tmp_path):
    path = _write(tmp_path, "[[family]]\n" + FAM.format(n="a", p='["*"]', d=3, r=1e-5))
    with pytest.raises(DataFileError, match=r"family 'a' rel 1e-05 is finer than one unit of its last written digit"):
        precision._load(path, 0)


def test_the_last_family_must_match_everything(tmp_path):
    path = _write(tmp_path, "[[family]]\n" + FAM.format(n="a", p='["serves.*"]', d=3, r=1e-2))
    with pytest.raises(DataFileError, match=r"last family must match every path"):
        precision._load(path, 0)


def test_the_committed_families_are_consistent_and_first_match_wins():
    p = Precision.from_data()
    assert p.family("serves.flat.kkt_residual").compare == "bound"
    assert p.family("serves.flat.q_final_deg").name == "posture"
    assert p.family("table1.theta_5").name == "posture"
    assert p.family("serves.flat.laws.torque.iterations").compare == "report"
    assert p.family("something.new").paths == ("*",)
    for f in p.families:   # every family gives its reason, and no number tolerance is finer than its digits
        assert f.reason.strip()
        if f.compare == "number" and f.rel:
            assert f.rel >= 10.0 ** (1 - f.digits)
    assert precision.roundoff_bound() == 1e-12
