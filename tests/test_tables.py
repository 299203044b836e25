"""Table 1's bound marks: the cells marked are the ones on a limit of data/ik.toml (judged from the
printed numbers and the data file, not from the IK's own report), and constructed active sets
reach the right cells in all three formats."""

import csv
import dataclasses

import numpy as np
import pytest

from servelib.ik import ActiveBound, IKParams, solve_serves
from servelib.kinematics import ChainModel
from servelib.tables import BOUND_MARKS, write_table1


@pytest.fixture(scope="module")
def postures():
    from servelib.aero import serve_launches
    return solve_serves(ChainModel.from_data("candidate"), serve_launches("paper"), IKParams.from_data("candidate"))


def _md_cells(path):
    """``{(row label, column header): cell}`` of the two markdown tables."""
    out, head = {}, None
    for ln in path.read_text().splitlines():
        if not ln.startswith("|"):
            head = None
            continue
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if head is None:
            head = cells
        elif not set(cells[0]) <= {"-", ":"}:
            out.update({(cells[0], h): c for h, c in zip(head[1:], cells[1:])})
    return out


def _csv_rows(path):
    rows = list(csv.reader(ln for ln in path.read_text().splitlines() if not ln.startswith("#")))
    return {r[0]: dict(zip(rows[0], r)) for r in rows[1:]}


def test_marked_cells_are_the_cells_on_a_limit(tmp_path, postures):
    """Which cells sit on a range-of-motion limit, judged from the CSV's numbers against
    data/ik.toml's limits (within tolerance.active, 1e-6 rad = 5.7e-5 deg), equals which cells the
    markdown marks; in paper mode that is theta_10 at its 20 deg upper limit in every serve."""
    csv_path, tex_path, md_path = write_table1(postures, tmp_path)
    p = IKParams.from_data("candidate")
    lo, hi, tol = np.degrees(p.lower), np.degrees(p.upper), np.degrees(p.tol_active)
    rows, md = _csv_rows(csv_path), _md_cells(md_path)
    on_limit, marked = set(), set()
    for s in postures:
        for j in range(10):          # theta_11, 12 are fixed inputs, their +-180 limits never near
            v = float(rows[f"theta_{j + 1}"][f"{s}_ours"])
            if abs(v - hi[j]) <= tol:
                on_limit.add((j + 1, s, "upper"))
            if abs(v - lo[j]) <= tol:
                on_limit.add((j + 1, s, "lower"))
            cell = md[(f"theta_{j + 1}", f"{s} ours")]
            for side, (mark, _) in BOUND_MARKS.items():
                if cell.endswith(mark):
                    marked.add((j + 1, s, side))
        h = float(rows["hip_height_m"][f"{s}_ours"])
        assert p.hip_lower + 0.05 < h < p.hip_upper - 0.05 and not md[("hip height", s)].endswith(("†", "‡"))
    assert marked == on_limit == {(10, s, "upper") for s in postures}
    text = md_path.read_text()
    assert "† at its upper bound" in text and "within 1e-06 rad (joints) / 1e-06 m (hip)" in text
    for s in postures:
        (b,) = postures[s].ik.active_bounds
        assert f"- {s}: theta_10 (wrist radial/ulnar deviation) at its upper bound 20 deg" in text
        assert rows["active_bounds"][f"{s}_ours"].startswith("theta_10 upper 20 deg (nu ")
        assert float(rows["theta_10"][f"{s}_ours"]) == pytest.approx(20.0, abs=1e-9)  # unmarked number in the CSV
    assert r"20.00$^{\dagger}$ & 34.88" in tex_path.read_text()   # flat: ours, then the paper's


def test_constructed_active_sets_reach_their_cells(tmp_path, postures):
    """A lower joint bound and the hip's upper bound on the kick, none on the slice: the marks land on
    theta_3 (double dagger) and the hip height (dagger) of the kick only, in md, tex and csv."""
    kick = postures["kick"]
    q3, h = float(kick.ik.q[2]), float(kick.ik.hip_height)
    fake = (ActiveBound("theta_3", 3, "torso axial torsion", "lower", q3, q3, "rad", 1e-6, 0.5),
            ActiveBound("hip_height", 0, "hip height", "upper", h, h, "m", 1e-6, 2.0))
    rows = {"kick": dataclasses.replace(kick, ik=dataclasses.replace(kick.ik, active_bounds=fake)),
            "slice": dataclasses.replace(postures["slice"],
                                         ik=dataclasses.replace(postures["slice"].ik, active_bounds=()))}
    csv_path, tex_path, md_path = write_table1(rows, tmp_path)
    md = _md_cells(md_path)
    marked = {k for k, c in md.items() if c.endswith(("†", "‡"))}
    assert marked == {("theta_3", "kick ours"), ("hip height", "kick")}
    assert md[("theta_3", "kick ours")].endswith("‡") and md[("hip height", "kick")].endswith("†")
    text = md_path.read_text()
    assert "- slice: none" in text
    assert (f"- kick: theta_3 (torso axial torsion) at its lower bound {np.degrees(q3):g} deg (KKT multiplier 0.5 "
            f"1/rad); hip_height at its upper bound {h:g} m (KKT multiplier 2 1/m)") in text
    tex = tex_path.read_text()
    assert tex.count(r"$^{\ddagger}$") == 2 and tex.count(r"$^{\dagger}$") == 2   # each: one cell + the note
    assert rf"\multicolumn{{3}}{{c}}{{{h:.4f}$^{{\dagger}}$}}" in tex
    c = _csv_rows(csv_path)["active_bounds"]
    assert c["slice_ours"] == "none"
    assert c["kick_ours"] == f"theta_3 lower {np.degrees(q3):g} deg (nu 0.5 1/rad); hip_height upper {h:g} m (nu 2 1/m)"
    assert fake[0].as_dict() == {"variable": "theta_3", "side": "lower", "bound": pytest.approx(np.degrees(q3)),
                                 "unit": "deg"}
    assert fake[1].as_dict() == {"variable": "hip_height", "side": "upper", "bound": h, "unit": "m"}


def test_results_json_lists_the_bounds_the_posture_sits_on(pipeline_run):
    """serves.<s>.ik_active_bounds (paper/README.md schema) against the posture in the same dict
    and data/ik.toml's limits: theta_10 at 20 deg upper in paper mode, the hip inside its range."""
    import json

    from servelib import pipeline
    res = json.loads(json.dumps(pipeline.results_dict(pipeline_run("paper", ("flat",)))))
    r = res["serves"]["flat"]
    p = IKParams.from_data("candidate")
    lo, hi = np.degrees(p.lower), np.degrees(p.upper)
    q = np.array(r["q_final_deg"])
    expect = [{"variable": f"theta_{j + 1}", "side": side, "bound": b, "unit": "deg"}
              for j in range(10) for side, b in (("lower", lo[j]), ("upper", hi[j]))
              if abs(q[j] - b) <= np.degrees(p.tol_active)]
    assert p.hip_lower < r["hip_height"] < p.hip_upper
    assert len(r["ik_active_bounds"]) == len(expect) == 1
    for got, exp in zip(r["ik_active_bounds"], expect):
        assert got == {**exp, "bound": pytest.approx(exp["bound"], abs=1e-12)}
