"""Rerun recordings: read every file back and compare with the arrays that went in.

The swing data are built from the real forward kinematics of a few postures joined by a cubic
(zero rate at the start, not at impact; with the head velocity from the geometric Jacobian), the ball flight is a vacuum parabola from the
head at impact (its bounce where the centre is one radius above the ground); torques are arbitrary
smooth series (only their transport is tested here). The ghost is the cubic sampled every
millisecond and restarted on it every 10 ms, with a deliberate drift between restarts, so the
file's ghost must meet the swing at the restarts and only there.
"""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from servelib import recording
from servelib.court import CourtParams
from servelib.errors import InputError
from servelib.provenance import provenance
from servelib.kinematics import ChainModel, forward_kinematics, head_jacobian
from servelib.params import load
from servelib.recording import ServeRecordingData, write_recordings

N, M = 41, 25
G = 9.81          # m/s^2, the test flight's gravity
R_BALL = 0.0335   # m, the test ball's radius
REPO = Path(__file__).resolve().parent.parent
MODEL = ChainModel.from_data()
Q_START = np.deg2rad([0, 0, 0, 0, 0, 30, 100, 0, 0, 0, 50, 30])
Q_END = {"flat": [-24, 6, 24, 21, -6, 79, 172, -21, -41, 33, 50, 30],
         "slice": [-20, 8, 31, 22, 12, 77, 178, -27, -49, 11, 50, 30],
         "kick": [-26, 11, 9, 18, 10, 57, 171, -8, -58, 25, 50, 30]}
TABLE1_BODY = "| Joint | Flat |\n|---|---|\n| theta1 | -24.00 |\n"
TABLE1 = "<!-- made by a test; commit 0 -->\n" + TABLE1_BODY
PARAMS = {"lengths.torso": 0.5, "convention": "candidate", "server_position": [1.0, 0.0, 0.0]}
PROV = {"inputs_sha256": "f" * 64, "packages": {"rerun-sdk": "0.41.0"}, "python": "3.11",
        "command": "servelib reproduce"}
SEGMENT, STEP, DRIFT = 0.01, 1e-3, 1e-3   # s, s, rad/s: the test ghost


def _q(name, T, t):
    s = np.asarray(t) / T
    h, hd = (3 * s**2 - s**3) / 2, (6 * s - 3 * s**2) / (2 * T)   # leaves with the impact velocity
    dq = np.deg2rad(Q_END[name]) - Q_START
    return Q_START + dq * h[:, None], dq * hd[:, None]


def _serve(name, T):
    t = np.linspace(0.0, T, N)
    q, qd = _q(name, T, t)
    st = forward_kinematics(MODEL, q)
    v = np.einsum("nij,nj->ni", head_jacobian(MODEL, st), qd)
    r0 = st.r_head_W[-1] + MODEL.server_position_C
    tb = (v[-1, 2] + np.sqrt(v[-1, 2] ** 2 + 2 * G * (r0[2] - R_BALL))) / G   # centre at z = R
    bt = np.linspace(0.0, 1.05 * tb, M)
    br = r0 + v[-1] * bt[:, None] - 0.5 * G * np.outer(bt**2, [0, 0, 1])
    bv = v[-1] - G * np.outer(bt, [0, 0, 1])
    bp = r0 + v[-1] * tb - np.array([0.0, 0.0, r0[2]])
    bp[2] = 0.0
    k = np.arange(1, 13)
    tau_in = np.sin(np.outer(t / T, k)) * k
    tau_g = np.cos(np.outer(t / T, k))
    restarts = np.arange(0.0, T - 0.25 * SEGMENT, SEGMENT)
    gt = np.unique(np.concatenate([np.arange(a, min(a + SEGMENT, T), STEP) for a in restarts] + [[T]]))
    last = restarts[np.searchsorted(restarts, gt, side="right") - 1]
    gq = _q(name, T, gt)[0] + DRIFT * (gt - last)[:, None]
    return ServeRecordingData(t=t, q=q, tau=tau_in + tau_g, tau_in=tau_in, tau_g=tau_g, chain=st,
                              racket_velocity=v, ball_t=bt, ball_r=br, server_position=MODEL.server_position_C,
                              ball_v=bv, ball_radius=R_BALL, bounce_time=tb, bounce_point=bp,
                              ghost_t=gt, ghost_q=gq, ghost_chain=forward_kinematics(MODEL, gq),
                              ghost_restarts=restarts, ghost_q_error=DRIFT * SEGMENT)


SERVES = {"kick": _serve("kick", 0.32), "flat": _serve("flat", 0.28), "slice": _serve("slice", 0.30)}


def _write(out, mode="physics", prov=PROV):
    return write_recordings(SERVES, out, mode=mode, table1_md=TABLE1, params=PARAMS, provenance=prov)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("recordings"))


def _chunks(store, entity, component, static):
    return [ch for ch in store.stream().filter(content=entity, is_static=static, components=component).to_chunks()
            if ch.entity_path == entity]


def _series(store, entity, component, timeline="sample"):
    """(index, time ns, time_to_impact ns, values) of a temporal component, sorted by ``timeline``."""
    idx, times, tti, vals = [], [], [], []
    for ch in _chunks(store, entity, component, False):
        b = ch.to_record_batch()
        if timeline not in b.schema.names or "time" not in b.schema.names:
            continue  # a shorter swing's held first pose, on time_to_impact only
        idx.append(b.column(timeline).cast("int64").to_numpy())
        times.append(b.column("time").cast("int64").to_numpy())
        tti.append(b.column("time_to_impact").cast("int64").to_numpy())
        vals.extend(b.column(component).to_pylist())
    assert idx, f"no {component} at {entity}"
    idx, times, tti = np.concatenate(idx), np.concatenate(times), np.concatenate(tti)
    order = np.argsort(idx, kind="stable")
    return idx[order], times[order], tti[order], [vals[i] for i in order]


def _static(store, entity, component):
    for ch in _chunks(store, entity, component, True):
        return ch.to_record_batch().column(component).to_pylist()[0]
    raise AssertionError(f"no static {component} at {entity}")


def _ns(t):
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


def _entities(rd):
    return {p for p in rd.store().schema().entity_paths() if not p.startswith("/__properties")}


def _expected_paths(names):
    p = {"/world", "/world/court/lines", "/world/court/net", "/info/how_to_read", "/info/table1",
         "/info/parameters", "/info/provenance"}
    for s in names:
        for base in ("body", "ghost"):
            p |= {"/" + recording.body_path(f"world/{s}/{base}", b) for b in recording.SEGMENT_END}
            p.add(f"/world/{s}/{base}")
        racket = "/" + recording.body_path(f"world/{s}/body", "racket")
        torso = "/" + recording.body_path(f"world/{s}/body", "torso")
        p |= {f"/world/{s}/body/stand_in", f"{racket}/face", f"{racket}/strings", f"{torso}/head", f"{torso}/head/nose"}
        p |= {f"/world/{s}/{e}" for e in ("joints", "joint_axes", "racket/normal", "racket/velocity",
                                          "racket/path", "ball", "ball/path", "events/impact", "events/bounce")}
        p |= {f"/speeds/racket_head/{s}", f"/speeds/ball/{s}", f"/peaks/{s}"}
        for j in range(1, 13):
            p.add(f"/angles/theta{j}/{s}")
            p |= {f"/torques/theta{j}/{s}/{part}" for part in recording.TORQUE_PARTS}
    return p


def test_files_and_order(files):
    assert [f.name for f in files] == ["serve_flat.rrd", "serve_slice.rrd", "serve_kick.rrd", "serve_all.rrd"]
    assert not [p for p in files[0].parent.iterdir() if p.name.startswith(".")]  # no temp file left


def test_rerun_verify_passes(files):
    out = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", *map(str, files)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize("which", ["flat", "slice", "kick", "all"])
def test_entity_paths_and_ids(files, which):
    path = next(f for f in files if f.stem == f"serve_{which}")
    rd = RrdReader(path)
    (entry,) = rd.recordings()
    serves = "flat,slice,kick" if which == "all" else which  # the ids derive from the inputs digest
    h = hashlib.sha256(f"{'f' * 64}|physics|{which}|{serves}".encode()).hexdigest()[:12]
    assert entry.recording_id == f"servelib-physics-{which}-{h}"
    assert entry.application_id == ("servelib-compare" if which == "all" else "servelib-serve")
    assert _entities(rd) == _expected_paths(["flat", "slice", "kick"] if which == "all" else [which])


def test_ids_unique_across_serves_and_modes_and_equal_across_runs(files, tmp_path):
    """Eight files (two modes x four) have eight recording ids; a second run of the same inputs
    gives the same ids (and the same content, per `rerun rrd compare`); other inputs other ids."""
    paper = _write(tmp_path / "paper", mode="paper")
    again = _write(tmp_path / "again")
    other = _write(tmp_path / "other", prov={**PROV, "inputs_sha256": "e" * 64})

    def ids(fs):
        return [RrdReader(f).recordings()[0].recording_id for f in fs]

    assert len(set(ids(files) + ids(paper))) == 8
    assert ids(again) == ids(files)
    assert not set(ids(other)) & set(ids(files))
    out = subprocess.run([sys.executable, "-m", "rerun", "rrd", "compare", "--unordered", str(files[0]), str(again[0])],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr + out.stdout


@pytest.mark.parametrize("name", ["flat", "slice", "kick"])
def test_series_equal_inputs(files, name):
    d = SERVES[name]
    store = RrdReader(files[-1]).store()
    for j in (1, 7, 10, 12):
        smp, tm, tti, vals = _series(store, f"/angles/theta{j}/{name}", "Scalars:scalars")
        np.testing.assert_array_equal(smp, np.arange(N))
        np.testing.assert_array_equal(tm, _ns(d.t))
        np.testing.assert_array_equal(tti, _ns(d.t - d.T))   # negative before impact, 0 at impact
        np.testing.assert_allclose(np.concatenate(vals), d.q[:, j - 1] * 180.0 / np.pi, rtol=1e-15, atol=0)
        for part, ref in (("total", d.tau), ("inertial", d.tau_in), ("gravity", d.tau_g)):
            smp, _, _, vals = _series(store, f"/torques/theta{j}/{name}/{part}", "Scalars:scalars")
            assert smp.size == N
            np.testing.assert_array_equal(np.concatenate(vals), ref[:, j - 1])
    _, _, _, sp = _series(store, f"/speeds/racket_head/{name}", "Scalars:scalars")
    np.testing.assert_allclose(np.concatenate(sp), np.linalg.norm(d.racket_velocity, axis=1), rtol=1e-12)
    smp, tm, _, sp = _series(store, f"/speeds/ball/{name}", "Scalars:scalars")
    np.testing.assert_array_equal(tm, _ns(d.T + d.ball_t))
    np.testing.assert_allclose(np.concatenate(sp), np.linalg.norm(d.ball_v, axis=1), rtol=1e-12)
    colors = _static(store, f"/angles/theta7/{name}", "SeriesLines:colors")
    rgb = np.array(colors[0], dtype=np.uint32)
    assert [(rgb >> 24) & 255, (rgb >> 16) & 255, (rgb >> 8) & 255].index(
        max((rgb >> 24) & 255, (rgb >> 16) & 255, (rgb >> 8) & 255)) == ["flat", "slice", "kick"].index(name)
    assert "deg" in _static(store, f"/angles/theta7/{name}", "SeriesLines:names")[0]
    assert "N m" in _static(store, f"/torques/theta9/{name}/inertial", "SeriesLines:names")[0]


def _rgba(packed):
    v = int(packed)
    return np.array([(v >> 24) & 255, (v >> 16) & 255, (v >> 8) & 255, v & 255])


def _part_colour(store, entity):
    kind = "SeriesPoints" if entity.endswith("/gravity") else "SeriesLines"
    return _rgba(_static(store, entity, f"{kind}:colors")[0])


def test_torque_parts_differ_in_style_and_lightness_not_only_alpha(files):
    """Total a thick line, inertial a thin line, gravity points; ever greyer; each named in the
    legend by its part and the joint's symbol and anatomical name (as the tab is)."""
    store = RrdReader(files[0]).store()
    e = {p: f"/torques/theta7/flat/{p}" for p in recording.TORQUE_PARTS}
    w = [_static(store, e[p], "SeriesLines:widths")[0] for p in ("total", "inertial")]
    assert w[0] > w[1]
    assert _static(store, e["gravity"], "SeriesPoints:markers") and not _chunks(store, e["gravity"], "SeriesLines:widths", True)
    for p in recording.TORQUE_PARTS:
        kind = "SeriesPoints" if p == "gravity" else "SeriesLines"
        name = _static(store, e[p], f"{kind}:names")[0]
        assert _part_colour(store, e[p])[3] == 255 and p in name and "θ7 distal-arm flexion" in name, name
    chroma = [np.ptp(_part_colour(store, e[p])[:3]) for p in recording.TORQUE_PARTS]
    assert chroma[0] > chroma[1] > chroma[2]        # and ever greyer
    assert "θ7 distal-arm flexion" in _static(store, "/angles/theta7/flat", "SeriesLines:names")[0]


# Machado, Oliveira & Fernandes (2009), "A physiologically-based model for simulation of color
# vision deficiency", IEEE TVCG 15(6):1291-1298, Table 1 at severity 1.0, applied to linear RGB.
MACHADO_DEUTERANOPIA = np.array([[0.367322, 0.860646, -0.227968],
                                 [0.280085, 0.672501, 0.047413],
                                 [-0.011820, 0.042940, 0.968881]])
MACHADO_PROTANOPIA = np.array([[0.152286, 1.052583, -0.204868],
                               [0.114503, 0.786281, 0.099216],
                               [-0.003882, -0.048116, 1.051998]])


def _linear(rgb):
    c = np.asarray(rgb[:3], float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _lab(lin):
    """CIE L*a*b* (D65) of linear sRGB."""
    xyz = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]]) @ lin
    f = xyz / np.array([0.95047, 1.0, 1.08883])
    f = np.where(f > (6 / 29) ** 3, np.cbrt(f), f / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def _seen(rgb, matrix=None):
    lin = _linear(rgb)
    return _lab(np.clip(lin if matrix is None else matrix @ lin, 0.0, 1.0))


#: Smallest CIE76 colour difference between two serves under simulated colour-vision deficiency:
#: well above a just-noticeable difference (about 2.3) so that lines read apart at a glance.
MIN_DELTA_E = 20.0


def _min_delta_e(colours, matrix):
    seen = [_seen(c, matrix) for c in colours]
    return min(np.linalg.norm(a - b) for i, a in enumerate(seen) for b in seen[i + 1:])


def test_serve_colours_stay_apart_under_simulated_deuteranopia(files):
    """The serves' colours in the file, simulated for deuteranopia and protanopia (Machado 2009),
    differ by at least MIN_DELTA_E in CIELAB; the paper's red and green do not (the reason for the
    palette), so the check can fail."""
    store = RrdReader(files[-1]).store()
    colours = [_rgba(_static(store, f"/angles/theta7/{s}", "SeriesLines:colors")[0]) for s in ("flat", "slice", "kick")]
    assert [tuple(c[:3]) for c in colours] == [recording.SERVE_RGB[s] for s in ("flat", "slice", "kick")]
    for m in (MACHADO_DEUTERANOPIA, MACHADO_PROTANOPIA):
        assert _min_delta_e(colours, m) >= MIN_DELTA_E
    assert _min_delta_e(colours, None) >= MIN_DELTA_E
    paper = [(214, 39, 40), (44, 160, 44), (31, 119, 180)]   # matplotlib's red, green, blue (the figures)
    assert _min_delta_e(paper, MACHADO_DEUTERANOPIA) < MIN_DELTA_E
    # the matrix itself: it keeps white white (rows sum to 1) and maps red and green close together
    np.testing.assert_allclose(MACHADO_DEUTERANOPIA.sum(axis=1), 1.0, atol=1e-5)


def test_head_sits_above_the_torso_and_faces_its_anterior_axis(files):
    """The head's centre lies on the torso's segment line beyond its end, one neck length plus one
    radius away; the nose starts there and points along the torso frame's +y made normal to the
    segment (the anterior axis)."""
    end = np.array([0.02, 0.05, 0.5])
    centre, tip = recording.head_geometry(end)
    u = end / np.linalg.norm(end)
    np.testing.assert_allclose(centre, end + (recording.HEAD["neck"] + recording.HEAD["radius"]) * u, atol=1e-15)
    nose = (tip - centre) / np.linalg.norm(tip - centre)
    assert abs(nose @ u) < 1e-12 and nose[1] > 0.99
    store = RrdReader(files[0]).store()
    torso = recording.body_path("world/flat/body", "torso")
    assert _static(store, f"/{torso}/head", "Ellipsoids3D:centers")
    assert _static(store, f"/{torso}/head/nose", "Capsules3D:lengths")


def _luminance(rgb):
    c = np.asarray(rgb[:3], float) / 255.0
    c = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(c @ [0.2126, 0.7152, 0.0722])


def _contrast(a, b):
    la, lb = sorted((_luminance(a), _luminance(b)))
    return (lb + 0.05) / (la + 0.05)


def test_colours_read_on_the_light_and_the_dark_theme(files):
    """WCAG 2 contrast ratio >= 3 (graphics) of the court lines, the net, the ball, the serves and
    the torque parts against both viewer themes' backgrounds (near black, near white)."""
    dark, light = (18, 18, 18), (248, 248, 248)
    store = RrdReader(files[-1]).store()
    colours = {"court lines": _rgba(_static(store, "/world/court/lines", "LineStrips3D:colors")[0]),
               "net": _rgba(_static(store, "/world/court/net", "LineStrips3D:colors")[0]),
               "ball": _rgba(_static(store, "/world/flat/ball", "Points3D:colors")[0])}
    for s in ("flat", "slice", "kick"):
        for part in recording.TORQUE_PARTS:
            colours[f"{s} {part}"] = _part_colour(store, f"/torques/theta7/{s}/{part}")
    for k, c in colours.items():
        assert min(_contrast(c, dark), _contrast(c, light)) >= 3.0, (k, c)
    assert not np.array_equal(colours["court lines"][:3], colours["net"][:3])


def test_court_and_static_documents(files):
    store = RrdReader(files[0]).store()
    court = CourtParams.from_data()
    net = np.array(_static(store, "/world/court/net", "LineStrips3D:strips")[0])
    np.testing.assert_allclose(net[:, 1], court.net_y, atol=1e-6)
    np.testing.assert_allclose(net[:, 2], court.net_height(net[:, 0]), atol=1e-6)
    lines = np.concatenate([np.array(s) for s in _static(store, "/world/court/lines", "LineStrips3D:strips")])
    assert np.isclose(lines[:, 1].max(), 2 * court.net_y) and np.isclose(lines[:, 0].max(), court.doubles_half_width)
    assert np.isclose(np.abs(lines[:, 1] - court.service_line_y).min(), 0.0, atol=1e-6)
    assert _static(store, "/info/table1", "TextDocument:text")[0] == TABLE1_BODY  # HTML comment dropped
    prov = _static(store, "/info/provenance", "TextDocument:text")[0]
    assert "f" * 40 in prov and "physics" in prov
    assert _static(store, "/info/parameters", "lengths.torso") == [0.5]
    how = _static(store, "/info/how_to_read", "TextDocument:text")[0]
    assert "not modelled" in how and "time_to_impact" in how and "10 ms" in how


def _pose(store, base, timeline="sample"):
    """Compose the transform tree from the file: {body: (index (K,), origin (K, 3), R (K, 3, 3))}
    in the court frame (static server translation, then each body relative to its parent)."""
    t0 = np.array(_static(store, f"/{base}", "Transform3D:translation"))
    out, o, R, ref = {}, None, None, None
    for b in recording.SEGMENT_END:
        e = "/" + recording.body_path(base, b)
        idx, _, _, tr = _series(store, e, "Transform3D:translation", timeline)
        _, _, _, mat = _series(store, e, "Transform3D:mat3x3", timeline)
        tr = np.array(tr, float).reshape(-1, 3)
        mat = np.array(mat, float).reshape(-1, 3, 3).transpose(0, 2, 1)   # stored column-major
        if o is None:
            o, R, ref = t0 + tr, mat, idx
        else:
            assert np.array_equal(idx, ref)
            o, R = o + np.einsum("nij,nj->ni", R, tr), R @ mat
        out[b] = (idx, o, R)
    return out


@pytest.mark.parametrize("name", ["flat", "kick"])
def test_scene_equals_kinematics(files, name):
    d = SERVES[name]
    store = RrdReader(files[-1]).store()
    c = MODEL.server_position_C
    pose = _pose(store, f"world/{name}/body")
    for k, b in enumerate(recording.SEGMENT_END):
        idx, o, R = pose[b]
        np.testing.assert_array_equal(idx, np.arange(N))
        np.testing.assert_allclose(o, d.chain.o_body[:, k] + c, atol=1e-5)
        np.testing.assert_allclose(R, d.chain.R_body[:, k], atol=1e-6)
    # Each capsule runs from its body's origin toward the next chain point (the racket's to the throat).
    points = d.chain.points()
    for b, end in recording.SEGMENT_END.items():
        caps = RrdReader(files[-1]).store()
        ln = _static(caps, "/" + recording.body_path(f"world/{name}/body", b), "Capsules3D:lengths")[0]
        full = np.linalg.norm(points[end][0] - d.chain.o_body[0, list(recording.SEGMENT_END).index(b)])
        kin = load("kinematics")
        expect = full - (kin.number("drawing.racket_face_half_length", "m") if b == "racket" else 0.0)
        assert ln == pytest.approx(expect, rel=1e-6), b
    _, _, _, joints = _series(store, f"/world/{name}/joints", "Points3D:positions")
    np.testing.assert_allclose(np.array(joints)[:, 0], d.chain.o_body[:, 0] + c, atol=1e-5)
    head = d.chain.r_head_W + c
    _, _, _, axes = _series(store, f"/world/{name}/joint_axes", "Arrows3D:vectors")
    np.testing.assert_allclose(np.array(axes), recording.JOINT_AXIS_LENGTH * d.chain.axis_W, atol=1e-6)
    path = np.array(_static(store, f"/world/{name}/racket/path", "LineStrips3D:strips")[0])
    np.testing.assert_allclose(path, head, atol=1e-5)
    _, _, _, vec = _series(store, f"/world/{name}/racket/velocity", "Arrows3D:vectors")
    np.testing.assert_allclose(np.array(vec)[:, 0] / recording.VELOCITY_ARROW_SCALE, d.racket_velocity, rtol=1e-5, atol=1e-3)
    # Stand-in: reaches the ground (lowest capsule point at z = 0 in the court frame), under the hip.
    st = RrdReader(files[-1]).store()
    tr = np.array(_static(st, f"/world/{name}/body/stand_in", "Capsules3D:translations"))
    rad = np.array(_static(st, f"/world/{name}/body/stand_in", "Capsules3D:radii"))
    assert (tr[:, 2] - rad).min() + c[2] == pytest.approx(0.0, abs=1e-6)
    assert tr[0, 2] == pytest.approx(d.chain.o_body[0, 0, 2], abs=1e-6)


@pytest.mark.parametrize("name", ["flat", "kick"])
def test_ball_markers_at_impact_and_bounce(files, name):
    d = SERVES[name]
    store = RrdReader(files[-1]).store()
    c = MODEL.server_position_C
    head = d.chain.r_head_W[-1] + c
    smp, tm, tti, pos = _series(store, f"/world/{name}/ball", "Points3D:positions")
    np.testing.assert_array_equal(smp, N - 1 + np.arange(M))
    np.testing.assert_array_equal(tm, _ns(d.T + d.ball_t))
    np.testing.assert_array_equal(tti, _ns(d.ball_t))
    pos = np.array(pos)[:, 0]
    np.testing.assert_allclose(pos[1:], d.ball_r[1:], atol=1e-5)
    # at contact: one radius in front of the strings, on the side the ball leaves to
    n = d.chain.n_rkt_W[-1]
    assert (pos[0] - head) @ n * np.sign(n @ d.racket_velocity[-1]) == pytest.approx(R_BALL, abs=1e-6)
    np.testing.assert_allclose(np.linalg.norm(pos[0] - head), R_BALL, atol=1e-6)
    _, tm, tti, imp = _series(store, f"/world/{name}/events/impact", "Points3D:positions")
    assert tm.tolist() == [_ns(d.T)] and tti.tolist() == [0]
    np.testing.assert_allclose(imp[0][0], head, atol=1e-5)
    _, tm, tti, bnc = _series(store, f"/world/{name}/events/bounce", "Points3D:positions")
    assert tm.tolist() == [_ns(d.T + d.bounce_time)] and tti.tolist() == [_ns(d.bounce_time)]
    np.testing.assert_allclose(bnc[0][0], d.bounce_point, atol=1e-5)
    # the bounce (centre at z = R) lies on the flight, between two samples
    k = np.searchsorted(d.ball_t, d.bounce_time)
    assert d.ball_r[k - 1, 2] > R_BALL > d.ball_r[k, 2]


@pytest.mark.parametrize("name", ["flat", "slice"])
def test_ghost_meets_the_swing_at_the_restarts(files, name):
    """The ghost's composed poses: at each restart time equal to the swing's forward kinematics
    there (recomputed here from the cubic), and off it by the drift in between."""
    d = SERVES[name]
    store = RrdReader(files[-1]).store()
    pose = _pose(store, f"world/{name}/ghost", timeline="time")
    idx, o_hand, _ = pose["hand"]
    np.testing.assert_array_equal(idx, _ns(d.ghost_t))
    at = np.searchsorted(d.ghost_t, d.ghost_restarts)
    ref = forward_kinematics(MODEL, _q(name, d.T, d.ghost_restarts)[0])
    for k, b in enumerate(recording.SEGMENT_END):
        np.testing.assert_allclose(pose[b][1][at], ref.o_body[:, k] + MODEL.server_position_C, atol=1e-6)
        np.testing.assert_allclose(pose[b][2][at], ref.R_body[:, k], atol=1e-6)
    between = np.setdiff1d(np.arange(d.ghost_t.size), at)
    sw = forward_kinematics(MODEL, _q(name, d.T, d.ghost_t[between])[0])
    assert np.abs(o_hand[between] - sw.o_body[:, 3] - MODEL.server_position_C).max() > 1e-6
    alpha = _rgba(_static(store, "/" + recording.body_path(f"world/{name}/ghost", "arm"), "Capsules3D:colors")[0])[3]
    assert alpha < 128                                  # translucent
    assert "ghost" in _static(store, "/info/how_to_read", "TextDocument:text")[0].lower()


def _blueprint(path):
    rd = RrdReader(path)
    (bp,) = rd.blueprints()
    rows = []
    for ch in rd.stream(store=bp).to_chunks():
        rows += [(ch.entity_path, r) for r in ch.to_record_batch().to_pylist()]
    return rd, rows


def _named(rows, component):
    return [(p, r[component]) for p, r in rows if r.get(component) is not None]


@pytest.mark.parametrize("which", [0, 3])
def test_blueprint_names_existing_entities(files, which):
    """Every view origin, content rule and override of the default layout names entities of the
    file; the joint tabs carry anatomical names; the time panel shows time_to_impact."""
    rd, rows = _blueprint(files[which])
    entities = _entities(rd)
    origins = [v[0] for _, v in _named(rows, "ViewBlueprint:space_origin")]
    assert origins
    for o in origins:
        assert any(e == "/" + o.strip("/") or e.startswith("/" + o.strip("/") + "/") for e in entities) or o == "/", o
    origin_of = {p: v[0] for p, v in _named(rows, "ViewBlueprint:space_origin")}
    exprs = [(p, x) for p, v in _named(rows, "ViewContents:query") for x in v]
    assert exprs
    for p, x in exprs:  # contents live under their view's entity
        view = next(k for k in origin_of if p.startswith(k + "/"))
        x = x.replace("$origin", "/" + origin_of[view].strip("/"))
        target = x.lstrip("+- ").rstrip("*").rstrip("/")
        assert any(e == target or e.startswith(target + "/") for e in entities), x
    overridden = [p for p, r in rows if "EntityBehavior:visible" in r and r["EntityBehavior:visible"] is not None]
    for p in overridden:  # /view/<id>/ViewContents/overrides/<entity>[/visualizers]
        tail = "/" + p.split("/overrides/", 1)[1].removesuffix("/visualizers") if "/overrides/" in p else None
        assert tail is None or tail in entities, p
    names = [v[0] for _, v in _named(rows, "ContainerBlueprint:display_name")]
    assert "θ7 distal-arm flexion" in names and all(recording.joint_tab_name(j) in names for j in range(1, 13))
    views = [v[0] for _, v in _named(rows, "ViewBlueprint:display_name")]
    assert sum("court frame" in v for v in views) == (3 if which == 3 else 1)
    assert {"how to read", "Table 1", "parameters", "provenance"} <= set(views)
    assert [v[0] for _, v in _named(rows, "TimePanelBlueprint:timeline")] == ["time_to_impact"]


def test_single_serve_files_share_one_layout(files):
    """The three single-serve files share an application id, so their layouts must not name a
    serve: equal apart from the camera (which looks at each swing)."""
    def layout(f):
        _, rows = _blueprint(f)
        keep = ("ViewBlueprint:display_name", "ViewBlueprint:space_origin", "ViewContents:query",
                "ContainerBlueprint:display_name")
        return sorted(str(r[k]) for _, r in rows for k in keep if r.get(k) is not None)

    ref = layout(files[0])
    assert ref and all(layout(f) == ref for f in files[1:3])
    assert layout(files[3]) != ref


def test_shorter_swings_hold_their_first_pose_until_they_start(files):
    """In serve_all the shorter swings (flat 0.28 s, slice 0.30 s) show their initial posture from
    time_to_impact = -0.32 s (the kick's start) on; the longest has no extra row."""
    store = RrdReader(files[-1]).store()
    T_max = max(d.T for d in SERVES.values())
    for name, d in SERVES.items():
        e = "/" + recording.body_path(f"world/{name}/body", "arm")
        rows = [b for ch in _chunks(store, e, "Transform3D:translation", False)
                for b in [ch.to_record_batch()] if "time" not in b.schema.names]
        if d.T == T_max:
            assert not rows
            continue
        (b,) = rows
        assert b.column("time_to_impact").cast("int64").to_pylist() == [-_ns(T_max)]
        k = list(recording.SEGMENT_END).index("arm")
        R_p = d.chain.R_body[0, k - 1]
        np.testing.assert_allclose(np.ravel(b.column("Transform3D:translation").to_pylist()[0]),
                                   R_p.T @ (d.chain.o_body[0, k] - d.chain.o_body[0, k - 1]), atol=1e-6)


def test_torque_panels_hold_at_most_nine_series(files):
    rd = RrdReader(files[-1])
    torque = [p for p in _entities(rd) if p.startswith("/torques/theta7/")]
    assert len(torque) == 9


def test_serve_recording_in_memory(tmp_path):
    raw = recording.serve_recording({"flat": SERVES["flat"], "kick": SERVES["kick"]}, mode="paper",
                                    table1_md=TABLE1, params=PARAMS, provenance=PROV)
    f = tmp_path / "mem.rrd"
    f.write_bytes(raw)
    recording.verify_rrd(f, recording.recording_id("paper", "all", PROV, ("flat", "kick")))
    assert RrdReader(f).recordings()[0].application_id == "servelib-compare"
    assert list(tmp_path.iterdir()) == [f]


def test_failure_leaves_previous_file_intact(tmp_path, monkeypatch):
    first = write_recordings({"flat": SERVES["flat"]}, tmp_path, mode="paper", table1_md=TABLE1,
                             params=PARAMS, provenance=PROV)
    before = {p.name: p.read_bytes() for p in first}

    def broken(rec, name, d, *a):
        rec.send_columns(f"angles/theta1/{name}", indexes=[rr.TimeColumn("time", duration=d.t[:3])],
                         columns=rr.Scalars.columns(scalars=d.q[:2, 0]), strict=True)  # length mismatch

    monkeypatch.setattr(recording, "_log_serve", broken)
    with pytest.raises(Exception):
        write_recordings({"flat": SERVES["flat"]}, tmp_path, mode="paper", table1_md=TABLE1,
                         params=PARAMS, provenance=PROV)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


@pytest.mark.parametrize("field,value", [("q", np.zeros((N, 11))), ("tau_g", np.full((N, 12), np.nan)),
                                         ("t", np.zeros(N)), ("ball_r", np.zeros((M + 1, 3))),
                                         ("ball_radius", -0.01), ("bounce_point", None),
                                         ("ghost_q", np.zeros((3, 12))), ("ghost_chain", None)])
def test_bad_serve_data(field, value):
    d = SERVES["flat"]
    kw = {k: getattr(d, k) for k in d.__dataclass_fields__} | {field: value}
    with pytest.raises(InputError):
        ServeRecordingData(**kw)


def test_bad_arguments(tmp_path):
    with pytest.raises(InputError):
        write_recordings(SERVES, tmp_path, mode="fast", table1_md=TABLE1, params=PARAMS, provenance=PROV)
    with pytest.raises(InputError):
        write_recordings({"lob": SERVES["flat"]}, tmp_path, mode="paper", table1_md=TABLE1, params=PARAMS,
                         provenance=PROV)
    assert list(tmp_path.iterdir()) == []


def test_real_provenance_accepted(tmp_path):
    """A real provenance() (inputs digest, installed versions) reaches the file intact."""
    import importlib.metadata

    prov = provenance()
    (f, _) = write_recordings({"slice": SERVES["slice"]}, tmp_path, mode="paper", table1_md=TABLE1,
                              params=PARAMS, provenance=prov)
    doc = _static(RrdReader(f).store(), "/info/provenance", "TextDocument:text")[0]
    assert f"- inputs (code and data) sha256: `{prov['inputs_sha256']}`" in doc and "- mode: `paper`" in doc
    assert f"| rerun-sdk | {importlib.metadata.version('rerun-sdk')} |" in doc
    assert f"| numpy | {np.__version__} |" in doc


def _screenshot_problem():
    sys.path.insert(0, str(REPO / "tools"))
    try:
        import screenshot
    finally:
        sys.path.pop(0)
    why = screenshot.driver_problem()
    if why is None and os.geteuid() != 0 and not Path("/proc/sys/kernel/unprivileged_userns_clone").exists():
        why = "unshare --net needs root or user namespaces"
    return why


def test_headless_viewer_screenshots(files, tmp_path):
    """tools/screenshot.py opens a file in a headless Rerun viewer (lavapipe Vulkan, no network)
    and saves the four moments as 1920x1080 PNGs with content (not one flat colour)."""
    why = _screenshot_problem()
    if why:
        pytest.skip(f"headless viewer screenshots not possible here: {why}")
    out = tmp_path / "shots"
    p = subprocess.run([sys.executable, str(REPO / "tools" / "screenshot.py"), str(files[0]), "--out", str(out),
                        "--settle", "1.0", "--port", "9893"], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(REPO)})
    assert p.returncode == 0, p.stderr[-2000:]
    import matplotlib.image as mpimg

    for moment in ("start", "mid", "impact", "bounce"):
        png = out / f"serve_flat_{moment}.png"
        img = mpimg.imread(png)
        assert img.shape[:2] == (1080, 1920), moment
        assert img[..., :3].std() > 0.02, moment


def test_recording_ids_differ_by_law_and_serve_and_are_stable():
    """Ids hash the inputs digest, mode, name, serves and the law named in the provenance: the
    paper's cubic (no law key) keeps its id, every other law gets its own, the same inputs give the
    same id, and a different digest a different one (so files never merge in a viewer)."""
    base = recording.recording_id("paper", "flat", PROV, ("flat",))
    assert base == recording.recording_id("paper", "flat", dict(PROV), ("flat",))
    ids = {recording.recording_id("paper", "flat", {**PROV, "law": law}, ("flat",))
           for law in ("min_jerk", "effort", "torque")}
    assert len(ids) == 3 and base not in ids
    other = {**PROV, "inputs_sha256": "0" * 64}
    assert recording.recording_id("paper", "flat", other, ("flat",)) != base
    assert recording.recording_id("physics", "flat", PROV, ("flat",)) != base
