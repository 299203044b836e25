"""The views of a chain other than the paper's: arm14 (14 joints, six bodies, an elbow).

On the minimum-jerk test swing of tests/arm14_swing.py: the figures ``servelib serve`` writes have
one panel per joint, titled with the chain's joint labels and grouped by body (checked against the
chain's support masks, not against the grouping code); the kinogram draws the chain points of the
forward kinematics, and at the zero posture (arm hanging) the closed-form points of the lengths in
data/chains/arm14.toml; the recording read back from the .rrd holds one angle and three torque
series per joint, named by the labels, and one capsule per body whose composed transforms are the
forward kinematics' frames and whose lengths are the segment lengths.
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.lines import Line2D
from rerun.chunk import RrdReader

import arm14_swing as A
from servelib import recording, tables
from servelib.errors import InputError
from servelib.figures import body as fig_body
from servelib.figures import dynamics as fig_dyn
from servelib.figures import trajectory as fig_traj
from servelib.figures.style import SERVE_COLORS
from servelib.kinematics import ChainModel, forward_kinematics
from servelib.params import load

MODEL = A.MODEL
PROV = {"inputs_sha256": "a" * 64, "packages": {"rerun-sdk": "0.41.0"}, "python": "3.11",
        "command": "servelib serve"}


def _lines(ax):
    return list(ax.get_lines())


def _body_of_joint(model: ChainModel) -> dict:
    """Joint number -> the body it moves last, from the support masks: the body whose support has
    the joint while its parent's has not."""
    out, parent = {}, None
    for b in model.bodies:
        own = model.support(b) & ~(model.support(parent) if parent else np.zeros(model.n_joints, bool))
        out.update({int(j) + 1: b for j in np.flatnonzero(own)})
        parent = b
    return out


def _row_bodies(fig, panels):
    """Joint number -> the body named by the first panel of its row (its y label's first line)."""
    rows = {}
    for j, ax in panels.items():
        y = round(ax.get_position().y0, 6)
        rows.setdefault(y, []).append((ax.get_position().x0, j, ax))
    out = {}
    for cells in rows.values():
        cells.sort()
        body = cells[0][2].get_ylabel().split("\n")[0].replace(" ", "_")
        out.update({j: body for _, j, _ in cells})
    return out


@pytest.fixture(scope="module")
def runs():
    return {"flat": A.swing(1.0), "kick": A.swing(0.85)}


def test_joint_angles_one_panel_per_joint_with_the_labels(runs):
    fig, panels = fig_traj.joint_angles({k: (r[1], r[2]) for k, r in runs.items()}, MODEL)
    assert sorted(panels) == list(range(1, 15))
    assert [panels[j].get_title() for j in range(1, 15)] == list(MODEL.labels)
    assert _row_bodies(fig, panels) == _body_of_joint(MODEL)
    assert _body_of_joint(MODEL)[9] == "forearm" and panels[9].get_title() == "elbow flexion"
    for j, ax in panels.items():
        for serve, (_, s, q, _, _) in runs.items():
            (ln,) = [ln for ln in _lines(ax) if ln.get_color() == SERVE_COLORS[serve]]
            np.testing.assert_array_equal(ln.get_xdata(), s)
            np.testing.assert_allclose(ln.get_ydata(), np.degrees(q[:, j - 1]), rtol=1e-14)
    assert "theta" not in " ".join(t.get_text() for t in fig.findobj(match=lambda a: hasattr(a, "get_text")))


def test_joint_torques_one_panel_per_joint_with_three_parts_per_serve(runs):
    fig, panels = fig_dyn.joint_torques({k: r[4] for k, r in runs.items()}, {k: r[1] for k, r in runs.items()},
                                        MODEL)
    assert [panels[j].get_title() for j in range(1, 15)] == list(MODEL.labels)
    assert _row_bodies(fig, panels) == _body_of_joint(MODEL)
    for j, ax in panels.items():
        for serve, r in runs.items():
            drawn = [ln.get_ydata() for ln in _lines(ax) if ln.get_color() == SERVE_COLORS[serve]]
            assert len(drawn) == 3
            for got, want in zip(drawn, (r[4].tau, r[4].tau_in, r[4].tau_g)):
                np.testing.assert_array_equal(got, want[:, j - 1])
        assert "(N m)" in ax.get_ylabel()


def test_serve_figures_dispatch_on_the_chain(runs):
    s = {k: r[1] for k, r in runs.items()}
    assert set(fig_dyn.torque_figures({k: r[4] for k, r in runs.items()}, s, MODEL)) == {"jointTorques"}
    assert fig_traj.angle_figure({k: (r[1], r[2]) for k, r in runs.items()}, MODEL)[0] == "jointAngles"
    with pytest.raises(InputError, match="model="):
        fig_dyn.torque_figures({k: r[4] for k, r in runs.items()}, s)
    with pytest.raises(InputError, match="model="):
        fig_traj.angle_figure({k: (r[1], r[2]) for k, r in runs.items()})
    with pytest.raises(InputError, match="q \\(n, 14\\)"):
        fig_traj.joint_angles({"flat": (s["flat"], runs["flat"][2][:, :12])}, MODEL)


def _stick(ax, color):
    (ln,) = [ln for ln in ax.get_lines() if ln.get_color() == color and ln.get_marker() == "o"]
    return np.array(ln.get_data_3d()).T


def test_kinogram_draws_the_forward_kinematics_points_with_the_elbow():
    sn = A.snapshots(np.array([0.0, 0.5, 1.0]))
    fig, axes = fig_traj.serve3d(sn, "flat")
    for i, ax in enumerate(axes[:3]):
        drawn = _stick(ax, SERVE_COLORS["flat"])
        ref = forward_kinematics(MODEL, sn.q[i])
        assert drawn.shape == (6, 3)
        np.testing.assert_allclose(drawn, ref.o_body, atol=1e-12)
        elbow, wrist = drawn[3], drawn[4]
        L = load("chains/arm14")
        assert np.linalg.norm(elbow - drawn[2]) == pytest.approx(L.number("lengths.upper_arm", "m"), rel=1e-12)
        assert np.linalg.norm(wrist - elbow) == pytest.approx(L.number("lengths.forearm", "m"), rel=1e-12)


def test_zero_posture_is_drawn_as_the_anatomical_position():
    """At q = 0 the arm hangs from the shoulder (data/chains/arm14.toml): hip at hip_height, the
    sternal notch L_torso above it, the shoulder L_clav toward +x, elbow, wrist and grip straight
    below the shoulder by L_upper_arm, L_forearm, L_hand."""
    L = load("chains/arm14")
    n = {k: L.number(f"lengths.{k}", "m") for k in ("hip_height", "torso", "clavicle", "upper_arm", "forearm", "hand")}
    hip = np.array([0.0, 0.0, n["hip_height"]])
    sh = hip + [n["clavicle"], 0.0, n["torso"]]
    expect = np.array([hip, hip + [0, 0, n["torso"]], sh, sh - [0, 0, n["upper_arm"]],
                       sh - [0, 0, n["upper_arm"] + n["forearm"]],
                       sh - [0, 0, n["upper_arm"] + n["forearm"] + n["hand"]]])
    from servelib.figures.style import figure

    fig, ax = figure(subplot_kw={"projection": "3d"}, layout=None)
    fig_body.draw_chain(ax, forward_kinematics(MODEL, np.zeros(14)), color="#123456")
    np.testing.assert_allclose(_stick(ax, "#123456"), expect, atol=1e-12)


def test_body_figure1_of_arm14_labels_every_joint():
    fig, ax, _ = fig_body.body_figure1(MODEL, A.Q0_DEG)
    texts = {t.get_text() for t in ax.texts}
    assert {rf"$q_{{{j}}}$" for j in range(1, 15)} <= texts
    with pytest.raises(InputError, match="q_deg"):
        fig_body.body_figure1(MODEL)


def test_joints_by_body_against_the_support_masks():
    for name in ("paper12", "arm14"):
        m = ChainModel.from_data(chain=name)
        groups = fig_body.joints_by_body(m)
        assert list(groups) == list(m.bodies)
        assert {j: b for b, js in groups.items() for j in js} == _body_of_joint(m)
    assert fig_body.joints_by_body(ChainModel.from_data())["arm"] == (6, 7, 8)


# ---- the recording -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    data = {"flat": A.recording_data(1.0, ghost=True), "kick": A.recording_data(0.85, launch=(1.0, 25.0, 1.0))}
    files = recording.write_recordings(data, tmp_path_factory.mktemp("arm14"), mode="physics",
                                       table1_md="request", params={}, provenance=PROV)
    return data, files


def _series(store, entity, component="Scalars:scalars"):
    vals, idx = [], []
    for ch in store.stream().filter(content=entity, is_static=False, components=component).to_chunks():
        if ch.entity_path != entity:
            continue
        b = ch.to_record_batch()
        if "sample" not in b.schema.names:
            continue
        idx.append(b.column("sample").cast("int64").to_numpy())
        vals.extend(b.column(component).to_pylist())
    order = np.argsort(np.concatenate(idx), kind="stable")
    return [vals[i] for i in order]


def _static(store, entity, component):
    for ch in store.stream().filter(content=entity, is_static=True, components=component).to_chunks():
        if ch.entity_path == entity:
            return ch.to_record_batch().column(component).to_pylist()[0]
    raise AssertionError(f"no static {component} at {entity}")


def _entities(path):
    return {p for p in RrdReader(path).store().schema().entity_paths() if not p.startswith("/__properties")}


def test_recording_has_one_angle_and_three_torque_series_per_joint(rrd):
    data, files = rrd
    store = RrdReader(files[-1]).store()
    ents = _entities(files[-1])
    keys = [e.split("/")[2] for e in ents if e.startswith("/angles/") and e.endswith("/flat")]
    assert len(keys) == 14 and "elbow_flexion" in keys
    for j, label in enumerate(MODEL.labels, 1):
        key = recording.chain_layout(MODEL).keys[j - 1]
        for serve, d in data.items():
            e = f"/angles/{key}/{serve}"
            assert label in _static(store, e, "SeriesLines:names")[0]
            np.testing.assert_allclose(np.concatenate(_series(store, e)), np.degrees(d.q[:, j - 1]), rtol=1e-14)
            for part, ref in zip(recording.TORQUE_PARTS, (d.tau, d.tau_in, d.tau_g)):
                e = f"/torques/{key}/{serve}/{part}"
                kind = "SeriesPoints" if part == "gravity" else "SeriesLines"   # gravity drawn as points
                assert label in _static(store, e, f"{kind}:names")[0]
                np.testing.assert_array_equal(np.concatenate(_series(store, e)), ref[:, j - 1])
    assert not [e for e in ents if "theta" in e]


def test_recording_has_a_capsule_per_body_on_the_forward_kinematics(rrd):
    data, files = rrd
    store = RrdReader(files[0]).store()
    d = data["flat"]
    L = load("chains/arm14")
    c = MODEL.server_position_C
    o = np.array(_static(store, "/world/flat/body", "Transform3D:translation"))  # the server's position
    R = None
    path = "/world/flat/body"
    for k, b in enumerate(MODEL.bodies):
        path += f"/{b}"
        tr = np.array(_series(store, path, "Transform3D:translation"), float).reshape(-1, 3)
        mat = np.array(_series(store, path, "Transform3D:mat3x3"), float).reshape(-1, 3, 3).transpose(0, 2, 1)
        o, R = (o + tr, mat) if R is None else (o + np.einsum("nij,nj->ni", R, tr), R @ mat)
        np.testing.assert_allclose(o, d.chain.o_body[:, k] + c, atol=1e-5)
        np.testing.assert_allclose(R, d.chain.R_body[:, k], atol=1e-6)
        length = _static(store, path, "Capsules3D:lengths")[0]
        if b in ("upper_arm", "forearm", "hand", "clavicle", "torso"):
            assert length == pytest.approx(L.number(f"lengths.{b}", "m"), rel=1e-6), b
        assert _static(store, path, "Capsules3D:labels") == [b]
    ghost = "/world/flat/ghost"
    for b in MODEL.bodies:  # the replay's capsules too, one per body
        ghost += f"/{b}"
        assert _static(store, ghost, "Capsules3D:labels") == [b]
    joints = np.array(_series(store, "/world/flat/joints", "Points3D:positions"))
    assert joints.shape == (A.N_SAMPLES, 6, 3)
    np.testing.assert_allclose(joints[:, 3], d.chain.points()["elbow"] + c, atol=1e-5)
    labels = _static(store, "/world/flat/joints", "Points3D:labels")
    assert labels[3] == "elbow (q9-10)"
    axes = np.array(_series(store, "/world/flat/joint_axes", "Arrows3D:vectors"))
    assert axes.shape == (A.N_SAMPLES, 14, 3)
    how = _static(store, "/info/how_to_read", "TextDocument:text")[0]
    assert "6 capsules (torso, clavicle, upper arm, forearm, hand, racket" in how and "14 joint axes" in how


def test_recording_blueprint_has_a_tab_per_joint_named_by_its_label(rrd):
    _, files = rrd
    rd = RrdReader(files[0])
    (bp,) = rd.blueprints()
    rows = [r for ch in rd.stream(store=bp).to_chunks() for r in ch.to_record_batch().to_pylist()]
    names = [r["ContainerBlueprint:display_name"][0] for r in rows if r.get("ContainerBlueprint:display_name")]
    assert all(f"q{j} {lb}" in names for j, lb in enumerate(MODEL.labels, 1))
    assert "torso, clavicle and upper arm joints" in names and "forearm, hand and racket joints" in names
    ents = _entities(files[0])
    origins = [r["ViewBlueprint:space_origin"][0] for r in rows if r.get("ViewBlueprint:space_origin")]
    for o in origins:
        assert any(e == "/" + o.strip("/") or e.startswith("/" + o.strip("/") + "/") for e in ents), o


def test_recording_refuses_mixed_chains_and_a_missing_model():
    from servelib.kinematics import ChainModel as CM

    arm = A.recording_data()
    kw = {k: getattr(arm, k) for k in arm.__dataclass_fields__}
    with pytest.raises(InputError, match="model="):
        recording.ServeRecordingData(**{**kw, "model": None})
    with pytest.raises(InputError, match="5 bodies of the chain .paper12."):
        recording.ServeRecordingData(**{**kw, "model": CM.from_data()} | {
            "q": kw["q"][:, :12], "tau": kw["tau"][:, :12], "tau_in": kw["tau_in"][:, :12],
            "tau_g": kw["tau_g"][:, :12]})
    m12 = CM.from_data()
    q12 = np.zeros((arm.t.size, 12))
    paper = recording.ServeRecordingData(**{**kw, "model": None, "q": q12, "tau": q12, "tau_in": q12, "tau_g": q12,
                                            "chain": forward_kinematics(m12, q12)})
    with pytest.raises(InputError, match="share a chain"):
        recording.serve_recording({"flat": arm, "kick": paper}, mode="physics", table1_md="", params={},
                                  provenance=PROV)


def test_table1_is_the_paper_chains_only():
    with pytest.raises(InputError, match="paper12"):
        tables.table1_frame({"flat": SimpleNamespace(model=MODEL, mode="physics")})


def test_stand_in_follows_the_hip_drive(tmp_path):
    """A chain with a hip drive: the pelvis-and-legs stand-in is logged per sample, its pelvis at the
    hip of the forward kinematics (shifted by the drive) and its feet on the ground."""
    from servelib.hipdrive import drive_for, shifted_state
    from servelib.ik import model_at_hip

    d = A.recording_data(1.0)
    model = model_at_hip(d.model, float(d.chain.o_body[0, 0, 2]) + 0.3)
    drive = drive_for(model)
    T = float(d.t[-1])
    moved = dataclasses.replace(d, chain=shifted_state(forward_kinematics(model, d.q), drive, d.t, T), model=model)
    files = recording.write_recordings({"flat": moved}, tmp_path, mode="physics", table1_md="request",
                                       params={}, provenance=PROV)
    store = RrdReader(next(f for f in files if f.name == "serve_flat.rrd")).store()
    trans = _series(store, "/world/flat/body/stand_in", "Capsules3D:translations")
    lengths = _series(store, "/world/flat/body/stand_in", "Capsules3D:lengths")
    hip = np.asarray(moved.chain.o_body[:, 0])
    assert len(trans) == len(d.t)
    w = recording.STAND_IN["pelvis_half_width"]
    for k in (0, len(d.t) // 2, len(d.t) - 1):
        pelvis = np.asarray(trans[k][0])
        assert np.allclose(pelvis, hip[k] - [w, 0, 0], atol=1e-6)          # float32 in the recording
        leg_z = np.asarray(trans[k][1])[2]
        assert leg_z == pytest.approx(recording.STAND_IN["leg_radius"], abs=1e-6)   # feet on the ground
        assert lengths[k][1] == pytest.approx(np.linalg.norm(hip[k] + [-w, 0, 0] - np.asarray(trans[k][1])), abs=1e-5)
    assert hip[0, 2] == pytest.approx(drive.h_start, abs=1e-9) and hip[-1, 2] == pytest.approx(drive.h_impact, abs=1e-9)
