"""Chains described as data (data/chains/*.toml): the paper's chain read from its file is the chain
of Sec. 2 written out here from the paper's equations, and a malformed chain file is refused with a
message naming the key."""

import re

import numpy as np
import pytest

from servelib.errors import DataFileError, InputError
from servelib.kinematics import ChainModel, chain_names, forward_kinematics, rodrigues
from servelib.params import load

EX, EY, EZ = np.eye(3)


def _paper_chain_by_hand(conv: str):
    """The serial form of Eqs. 1-10 (Sec. 2.3) written out here: (number, axis, offset, R0) in
    chain order, with the lengths and axis symbols of data/kinematics.toml."""
    d = load("kinematics")
    L = {k: d.number(f"lengths.{k}", "m") for k in ("torso", "clavicle", "distal_arm", "hand")}
    c = f"convention.{conv}."
    hinge, palm, thumb = (d.array(c + k, "1", (3,)) for k in ("elbow_hinge", "palm", "thumb"))
    straight = np.deg2rad(d.number(c + "elbow_straight", "deg"))
    z = np.zeros(3)
    return [(3, EZ, z, np.eye(3)), (2, EX, z, np.eye(3)), (1, EY, z, np.eye(3)),   # Eq. 1
            (5, EZ, L["torso"] * EZ, np.eye(3)), (4, -EY, z, np.eye(3)),           # Eq. 4
            (6, EX, L["clavicle"] * EX, np.eye(3)),                                # Eq. 5
            (7, hinge, z, rodrigues(hinge, -straight)), (8, EX, z, np.eye(3)),     # Eq. 6
            (10, EZ, L["distal_arm"] * EX, np.eye(3)), (9, EY, z, np.eye(3)),      # Eq. 7
            (11, palm, L["hand"] * EX, np.eye(3)), (12, thumb, z, np.eye(3))]      # Eqs. 8-9


@pytest.mark.parametrize("conv", ["candidate", "elbow_plus_y", "palm_up"])
def test_paper12_file_is_the_chain_of_section_2(conv):
    m = ChainModel.from_data(conv)
    assert m.name == "paper12" and m.n_joints == 12
    for jt, (n, axis, p0, R0) in zip(m.joints, _paper_chain_by_hand(conv), strict=True):
        assert jt.number == n
        assert np.array_equal(jt.axis, axis) and np.array_equal(jt.p0, p0) and np.array_equal(jt.R0, R0)
    assert m.bodies == ("torso", "clavicle", "arm", "hand", "racket")
    assert m.body_frame_joint == {"torso": 1, "clavicle": 4, "arm": 8, "hand": 9, "racket": 12}


def test_paper12_results_agree_with_the_committed_artifacts(pipeline_run):
    """The paper-mode impact posture computed through the data-described chain agrees with the
    committed results.json within the posture family's tolerance (data/replication.toml: the IK
    optimum's spread between machines, far below Table 1's printed 0.01 deg); a change of the
    chain reader that moved a joint beyond it would show here."""
    import json
    from pathlib import Path

    from servelib import pipeline
    from servelib.precision import Precision

    committed = json.loads((Path(__file__).resolve().parent.parent / "paper" / "results.json").read_text())
    fresh = pipeline.results_dict(pipeline_run("paper", ("flat",)))
    fam = Precision.from_data().family("serves.flat.q_final_deg")
    for a, b in zip(committed["serves"]["flat"]["q_final_deg"], fresh["serves"]["flat"]["q_final_deg"]):
        ok, d, tol = fam.agree(a, b)
        assert ok, (a, b, d, tol)


def test_chains_listed_and_unknown_chain_named():
    assert {"paper12", "arm14"} <= set(chain_names())
    with pytest.raises(InputError, match=r"chain must be one of \(.*'arm14'.*'paper12'.*\), got 'arm15'"):
        ChainModel.from_data(chain="arm15")
    with pytest.raises(InputError, match="has its own axes"):
        ChainModel.from_data("candidate", chain="arm14")


def test_arm14_has_its_own_lengths_and_an_elbow():
    m = ChainModel.from_data(chain="arm14")
    assert m.n_joints == 14 and m.points[3] == "elbow"
    p = forward_kinematics(m, np.zeros(14)).points()
    # anatomical position: the arm hangs straight below the shoulder
    assert np.allclose(p["elbow"] - p["shoulder"], [0, 0, -m.lengths["upper_arm"]], atol=1e-15)
    assert np.allclose(p["wrist"] - p["elbow"], [0, 0, -m.lengths["forearm"]], atol=1e-15)


def _edit(folder, name, old, new):
    path = folder / "chains" / f"{name}.toml"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize("old, new, message", [
    ('axis = { value = "+z", unit = "-", origin = "paper", source = "Rz of Eq. 1" }',
     'axis = { value = "+w", unit = "-", origin = "paper", source = "Rz of Eq. 1" }',
     r"joint\.3\.axis = '\+w' is not an axis"),
    ('offset = { value = ["torso", "+z"]', 'offset = { value = ["spine", "+z"]',
     r"joint\.5\.offset must be \[length name, axis\]"),
    ('[joint.12]', '[joint.13]', r"joints must be numbered 1\.\.12"),
    ('body = { value = "hand", unit', 'body = { value = "arm", unit', r"must be the body of exactly one joint"),
    ('head_length = { value = "racket"', 'head_length = { value = "shaft"', r"chain\.head_length = 'shaft'"),
])
def test_malformed_chain_file_names_the_key(data_copy, old, new, message):
    _edit(data_copy, "paper12", old, new)
    with pytest.raises(DataFileError, match=message):
        ChainModel.from_data()
