"""The wiring of a pipeline result into its artifacts, field by field.

One :func:`servelib.pipeline.run` per mode (module fixtures) is written with
:func:`servelib.artifacts.write_artifacts` into a temporary folder; the figures are caught before
they are saved (their plotted data read back from the artists), ``results.json`` is read back from
the file and the recordings through ``rerun.chunk.RrdReader``. Each field, curve and series is
compared with the :class:`~servelib.pipeline.PipelineResult` it came from, and where a field has a
closed form in other fields (a speed, an angle between two vectors, a net clearance, the static
gravity torque, a peak) with that closed form, so that a value of the other mode, of another serve,
of the other torque part or measured from the wrong reference fails here.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_hex
from rerun.chunk import RrdReader

from servelib import anatomy, artifacts, dynamics, pipeline, recording, resultset, trajectory
from servelib.precision import Precision, roundoff_bound
from servelib.court import CourtParams
from servelib.figures import aero as fig_aero
from servelib.figures import body as fig_body
from servelib.figures import dynamics as fig_dyn
from servelib.figures import trajectory as fig_traj
from servelib.figures.style import ANGLE_LINESTYLES, SERVE_COLORS, TORQUE_LINESTYLES
from servelib.kinematics import forward_kinematics
from servelib.params import load
from servelib.provenance import provenance

SERVES = ("flat", "slice", "kick")
PARTS = {"total": "tau", "inertial": "tau_in", "gravity": "tau_g"}
_PATHS = {}  # mode -> the paths write_artifacts returned


@pytest.fixture(scope="module")
def runs(pipeline_run):
    return {m: pipeline_run(m) for m in pipeline.MODES}


@pytest.fixture(scope="module", params=pipeline.MODES)
def written(request, runs, tmp_path_factory):
    """``(mode, result, figures {label: Figure}, results.json dict, recordings folder, provenance)``."""
    mode = request.param
    res = runs[mode]
    out = tmp_path_factory.mktemp(f"out-{mode}")
    rec = tmp_path_factory.mktemp(f"rec-{mode}")
    figs, modes = {}, {}

    def catch(fig, out_dir, label, **kw):
        figs[label] = fig
        modes[label] = kw.get("mode")
        return [Path(out_dir) / f"{label}.pdf", Path(out_dir) / f"{label}.png"]  # not written

    prov = provenance(artifacts.command_line(mode, SERVES))
    with pytest.MonkeyPatch.context() as mp:
        for mod in (fig_aero, fig_body, fig_dyn, fig_traj):
            mp.setattr(mod, "save_figure", catch)
        paths = artifacts.write_artifacts(res, out, rec, provenance=prov)
    results = resultset.load_results(out)   # results.json with its series.parquet, as a reader gets them
    _PATHS[mode] = paths
    assert modes and set(modes.values()) == {mode}, modes  # each figure file is stamped with the run's mode
    yield mode, res, figs, results, rec, prov
    import matplotlib.pyplot as plt

    for f in figs.values():
        plt.close(f)


#: results.json and series.parquet write 7 significant digits (data/replication.toml; 8 for the
#: ball): a written value is within half a unit of its last digit, relative to the array's largest
#: magnitude (servelib.precision.snap) or to the value.
WRITTEN = 0.5 * 10.0 ** (1 - 7)


def _close(a, b, atol=0.0, rtol=0.0):
    b = np.asarray(b, dtype=float)
    scale = float(np.nanmax(np.abs(b))) if b.size else 0.0
    np.testing.assert_allclose(np.asarray(a, dtype=float), b, rtol=rtol, atol=max(atol, WRITTEN * scale) * (1 + 1e-9))


def _w(path, x):
    """``x`` as results.json writes the number at ``path`` (its family's digits; round-off as the bound)."""
    return Precision.from_data().written(path, x)


def _angle_deg(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


def test_write_artifacts_returns_every_file(written):
    mode, res, figs, _, rec, _ = written
    written_paths = _PATHS[mode]
    out = written_paths[[p.name for p in written_paths].index("results.json")].parent
    want = {out / "figures" / f"{label}.{ext}" for label in figs for ext in ("pdf", "png")}
    want |= {out / "results.json", out / "claims.md"} | {rec / f"serve_{w}.rrd" for w in (*SERVES, "all")}
    assert want <= set(written_paths) and len(written_paths) == len(set(written_paths))
    assert any(p.parent == out / "tables" for p in written_paths)
    for p in written_paths:
        assert p.parent.name == "figures" or p.is_file(), p


def test_stage_timings(written):
    _, res, _, _, _, _ = written
    assert len(res.timings) == 4 and all(isinstance(v, float) and v > 0 for v in res.timings.values())


def test_results_physics_launch_not_available(runs):
    """A comparison row without an aerodynamic solution gives launch_velocity.physics = None."""
    res = runs["paper"]
    rows = {s: dataclasses.replace(r, aero_solution=None) for s, r in res.comparison.rows.items()}
    alt = dataclasses.replace(res, comparison=dataclasses.replace(res.comparison, rows=rows))
    for s, r in pipeline.results_dict(alt)["serves"].items():
        assert r["launch_velocity"]["physics"] is None and r["launch_velocity"]["paper"] is not None


# -- results.json -------------------------------------------------------------------------------
def test_results_mode_and_serves(written):
    mode, res, _, results, _, prov = written
    assert results["mode"] == mode and list(results["serves"]) == list(SERVES)
    assert results["provenance"]["inputs_sha256"] == prov["inputs_sha256"]
    assert "not_available" not in results  # both modes' launches computed


@pytest.mark.parametrize("serve", SERVES)
def test_results_ball_fields(written, runs, serve):
    mode, res, _, results, _, _ = written
    r, L = results["serves"][serve], res.launches[mode][serve]
    assert L is res.serves[serve].launch and L.mode == mode
    _close(r["spin"], L.spin)
    _close(r["aim_point"], L.aim)
    _close(r["impact_point"], L.impact_point)
    _close(r["impact_point"], L.flight.r[0])
    assert r["speed"] == _w(f"serves.{serve}.speed", np.linalg.norm(L.flight.v[0]))
    lv = r["launch_velocity"]
    row = res.comparison.rows[serve]
    _close(lv["paper"], row.vacuum_solution.launch_velocity)
    _close(lv["physics"], row.aero_solution.launch_velocity)
    # the physics-mode launch is the physics run's, in both modes' results
    _close(lv["physics_mode"], runs["physics"].serves[serve].launch.launch_velocity)
    _close(L.launch_velocity, runs[mode].serves[serve].launch.launch_velocity)
    assert r["launch_model"] == L.model and r["launch_provenance"] == L.provenance
    assert r["legal"] is bool(L.judgement.legal) and r["judgement"] == L.judgement.message


@pytest.mark.parametrize("serve", SERVES)
def test_results_landing_bounce_and_net_clearance_from_the_flight_samples(written, serve):
    """landing: centre at z = 0 (the flight's last sample); bounce: the court point below the
    centre at z = R; net clearance: ball bottom over the cord, interpolated from the samples."""
    mode, res, _, results, _, _ = written
    r, f = results["serves"][serve], res.serves[serve].launch.flight
    R, court = f.ball_radius, CourtParams.from_data()
    _close(r["landing_point"], f.r[-1], atol=1e-9)
    assert r["landing_point"][2] == pytest.approx(0.0, abs=1e-6)
    i = np.flatnonzero((f.r[:-1, 2] > R) & (f.r[1:, 2] <= R))[0]
    w = (f.r[i, 2] - R) / (f.r[i, 2] - f.r[i + 1, 2])
    b = f.r[i] + w * (f.r[i + 1] - f.r[i])
    step = np.linalg.norm(f.r[i + 1] - f.r[i])
    _close(r["bounce_point"][:2], b[:2], atol=0.05 * step + 1e-6)
    assert r["bounce_point"][2] == 0.0
    j = np.flatnonzero((f.r[:-1, 1] < court.net_y) & (f.r[1:, 1] >= court.net_y))[0]
    w = (court.net_y - f.r[j, 1]) / (f.r[j + 1, 1] - f.r[j, 1])
    x, z = f.r[j, [0, 2]] + w * (f.r[j + 1, [0, 2]] - f.r[j, [0, 2]])
    d = load("court")
    hc, hp = d.number("net.height_centre", "m"), d.number("net.height_post", "m")
    cord = hc + (hp - hc) * min(abs(x) / court.post_x, 1.0)
    dz = np.linalg.norm(f.r[j + 1] - f.r[j])
    assert r["net_clearance"] == pytest.approx(z - R - cord, abs=0.02 * dz + 1e-6 + WRITTEN)


@pytest.mark.parametrize("serve", SERVES)
def test_results_racket_and_ik_fields(written, serve):
    mode, res, _, results, _, _ = written
    r, sr = results["serves"][serve], res.serves[serve]
    P = sr.posture
    assert P.mode == mode and P.serve == serve
    _close(r["racket_velocity"], P.racket.v_racket_W)
    _close(r["face_normal"], P.racket.n_face_W)
    _close(r["spin_unproducible"], P.racket.spin_unproducible_W)
    # the two angles of the face normal, from the fields themselves
    assert r["angle_normal_racket_deg"] == pytest.approx(_angle_deg(r["face_normal"], r["racket_velocity"]), abs=1e-4)
    _close(P.launch_velocity_W, sr.launch.launch_velocity)
    assert r["angle_normal_ball_deg"] == pytest.approx(_angle_deg(r["face_normal"], P.launch_velocity_W), abs=1e-4)
    # the final posture is the swing's last sample; its FK normal is the IK's
    q = np.array(r["q"])
    _close(r["q_final_deg"], np.rad2deg(q[-1]), atol=1e-9)
    _close(r["q_final_deg"], np.rad2deg(P.ik.q))
    st = forward_kinematics(P.model, np.deg2rad(r["q_final_deg"]))
    assert r["normal_dot"] == pytest.approx(float(st.n_rkt_W @ P.racket.n_face_W), abs=1e-6)
    assert r["head_position_error"] == _w(f"serves.{serve}.head_position_error", P.ik.position_error)
    assert r["hip_height"] == _w(f"serves.{serve}.hip_height", P.ik.hip_height) and P.model.r_hip_B[2] == P.ik.hip_height
    assert r["ik_active_bounds"] == [b.as_dict() for b in P.ik.active_bounds]


@pytest.mark.parametrize("serve", SERVES)
def test_results_trajectory_fields(written, serve):
    mode, res, _, results, _, _ = written
    r, sr = results["serves"][serve], res.serves[serve]
    assert r["T"] == _w(f"serves.{serve}.T", sr.swing.T) and r["t"][-1] == pytest.approx(r["T"], rel=WRITTEN)
    assert r["T_rule"] == sr.swing_time.rule
    assert r["kkt_residual"] == _w(f"serves.{serve}.kkt_residual", sr.swing.kkt.residual)
    _close(r["kkt_multipliers"], sr.swing.kkt.multipliers)
    sw = r["kkt_residual_sweep"]
    _close(sw["T"], sr.sweep.T)
    assert sw["residual"] == [_w(f"serves.{serve}.kkt_residual_sweep.residual", x) for x in sr.sweep.residual]
    _close(sw["objective"], sr.sweep.objective)
    assert r["solver_agreement"] == _w(f"serves.{serve}.solver_agreement", sr.swing.agreement)
    _close(r["t"], sr.t)
    _close(r["q"], sr.q)
    # the samples are the planned cubic's
    _close(r["q"], trajectory.evaluate(sr.swing, np.array(r["t"]))[0], atol=1e-12)


@pytest.mark.parametrize("serve", SERVES)
def test_results_torque_fields(written, serve):
    mode, res, _, results, _, _ = written
    r, sr = results["serves"][serve], res.serves[serve]
    tau, tau_in, tau_g = (np.array(r[k]) for k in ("tau", "tau_in", "tau_g"))
    _close(tau, sr.torques.tau)
    _close(tau, tau_in + tau_g, atol=3 * WRITTEN * np.abs(tau).max())   # three written values, each within half a unit
    # the gravity part is the static torque of the posture (qd = qdd = 0)
    q = sr.q   # the posture itself (the file's q is written at 7 digits, which moves gravity by more than that)
    static = dynamics.inverse_dynamics(sr.model, sr.body, q, np.zeros_like(q), np.zeros_like(q))
    _close(tau_g, static.tau, atol=1e-9)
    peaks = np.max(np.abs(tau), axis=0)
    assert r["tau_peak"] == {f"theta{j + 1}": pytest.approx(peaks[j], rel=2 * WRITTEN) for j in range(12)}
    err = np.max(np.abs(sr.torques_paper.tau - sr.torques.tau)) / np.max(np.abs(sr.torques.tau))
    assert r["recipe_error"] == _w(f"serves.{serve}.recipe_error", err)


@pytest.mark.parametrize("serve", SERVES)
def test_results_head_path_from_the_samples(written, serve):
    """Distance from the torso axis (hip to sternal notch), height over the shoulder and court x of
    the racket head, recomputed from the forward kinematics of the samples."""
    mode, res, _, results, _, _ = written
    r, sr = results["serves"][serve], res.serves[serve]
    st = forward_kinematics(sr.model, sr.q)   # the samples themselves; the file holds them at 7 digits
    p = st.points()
    u = p["sternum"] - p["hip"]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    d = p["head"] - p["hip"]
    hp = r["head_path"]
    _close(hp["torso_axis_distance"], np.linalg.norm(np.cross(d, u), axis=1), atol=1e-12)
    _close(hp["height_above_shoulder"], p["head"][:, 2] - p["shoulder"][:, 2], atol=1e-12)
    _close(hp["lateral"], p["head"][:, 0] + sr.model.server_position_C[0], atol=1e-12)


# -- figures ------------------------------------------------------------------------------------
def _lines(ax):
    """(colour hex, linestyle, linewidth, data) of every line on ``ax`` (2-D or 3-D data)."""
    out = []
    for ln in ax.get_lines():
        data = ln.get_data_3d() if hasattr(ln, "get_data_3d") else ln.get_data()
        out.append((to_hex(ln.get_color()), ln.get_linestyle(), ln.get_linewidth(),
                    np.array([np.asarray(c, dtype=float) for c in data])))
    return out


def _find(lines, color, ls=None, lw=None, n=None):
    hits = [d for c, s, w, d in lines if c == to_hex(color) and (ls is None or s == ls)
            and (lw is None or w == lw) and (n is None or d.shape[1] == n)]
    assert hits, f"no line of colour {color} style {ls} width {lw}"
    return hits


def test_every_figure_drawn(written):
    _, _, figs, _, _, _ = written
    assert set(figs) == {"BodyFigure1", "impactPostures", "ballFlight", "Angle7To10", "flatServe3D",
                         "sliceServe3D", "kickServe3D", "TSweep", "torque7", "torque8", "torque9", "torque10"}


@pytest.mark.parametrize("label,joint", [("torque7", 7), ("torque8", 8), ("torque9", 9), ("torque10", 10)])
def test_torque_figures_plot_each_part_of_each_serve(written, label, joint):
    _, res, figs, _, _, _ = written
    lines = _lines(figs[label].axes[0])
    for s in SERVES:
        sr = res.serves[s]
        for part, attr in PARTS.items():
            st = TORQUE_LINESTYLES[part]
            (d,) = _find(lines, SERVE_COLORS[s], st["linestyle"], st["linewidth"])
            _close(d[0], sr.t / sr.swing.T, atol=1e-15)
            _close(d[1], getattr(sr.torques, attr)[:, joint - 1])


def test_angle_figure_plots_each_serve(written):
    _, res, figs, _, _, _ = written
    lines = _lines(figs["Angle7To10"].axes[0])
    for s in SERVES:
        sr = res.serves[s]
        for j, st in ANGLE_LINESTYLES.items():
            (d,) = _find(lines, SERVE_COLORS[s], st["linestyle"], st["linewidth"])
            _close(d[0], sr.t / sr.swing.T, atol=1e-15)
            _close(d[1], np.rad2deg(sr.q[:, j - 1]))


@pytest.mark.parametrize("serve", SERVES)
def test_kinograms_draw_the_serve_at_the_snapshot_times(written, serve):
    _, res, figs, _, _, _ = written
    sr, cfg = res.serves[serve], res.config
    fig = figs[fig_traj.LABELS_3D[serve]]
    axes = [ax for ax in fig.axes if ax.get_title()]
    assert len(axes) == len(cfg.snapshot_s)
    q = trajectory.evaluate(sr.swing, cfg.snapshot_s * sr.swing.T)[0]
    st = forward_kinematics(sr.model, q)
    n_path = cfg.head_path_samples
    qp = trajectory.evaluate(sr.swing, np.linspace(0.0, 1.0, n_path) * sr.swing.T)[0]
    path = forward_kinematics(sr.model, qp).r_head_W
    for i, ax in enumerate(axes):
        lines = _lines(ax)
        (stick,) = _find(lines, SERVE_COLORS[serve], "-", n=len(fig_body.STICK))
        pts = st.points()
        _close(stick.T, np.array([pts[k][i] for k in fig_body.STICK]), atol=1e-12)
        (hp,) = _find(lines, "0.5", ":", n=n_path)
        _close(hp.T, path, atol=1e-12)
        assert ax.get_title().startswith(f"s = {cfg.snapshot_s[i]:.2f}")


def test_tsweep_plots_each_serve_sweep_and_chosen_T(written):
    _, res, figs, _, _, _ = written
    ax_r, ax_o, ax_e = figs["TSweep"].axes[:3]
    tp = trajectory.TrajectoryParams.from_data()
    for s in SERVES:
        sr, c = res.serves[s], SERVE_COLORS[s]
        # a residual above the round-off bound at its value; one at or below it on the bound line
        pts = np.concatenate(_find(_lines(ax_r), c), axis=1)
        pts = pts[:, np.argsort(pts[0], kind="stable")]
        _close(pts[0], sr.sweep.T)
        low = np.asarray(sr.sweep.residual) <= roundoff_bound()
        _close(pts[1][~low], np.asarray(sr.sweep.residual)[~low])
        assert np.all((pts[1][low] >= roundoff_bound()) & (pts[1][low] < 3 * roundoff_bound()))
        for ax, y in ((ax_o, sr.sweep.objective), (ax_e, sr.sweep.effort)):
            curve = _find(_lines(ax), c, "-", n=len(sr.sweep.T))[0]
            _close(curve, [sr.sweep.T, y])
            (mark,) = _find(_lines(ax), c, "None", n=1)
            _close(mark[0], [sr.swing.T])
            _close(mark[1], [np.interp(sr.swing.T, sr.sweep.T, y)])
    for ax in (ax_r, ax_o, ax_e):
        (span,) = ax.patches
        x0, w = span.get_x(), span.get_width()
        _close([x0, x0 + w], [tp.T_min, tp.T_max], atol=1e-12)


def test_ball_flight_figure_groups(written, runs):
    """Side view (y, z) and top view (y, x) of each serve in each group: paper mode, the published
    vectors under the aerodynamic model, physics mode (the physics run's flights)."""
    mode, res, figs, _, _, _ = written
    ax_side, ax_top = figs["ballFlight"].axes[:2]
    groups = {"-": {s: runs["paper"].serves[s].launch.flight for s in SERVES},
              "--": {s: res.comparison.rows[s].aero_flight for s in SERVES},
              ":": {s: runs["physics"].serves[s].launch.flight for s in SERVES}}
    for ls, flights in groups.items():
        for s, f in flights.items():
            (side,) = _find(_lines(ax_side), SERVE_COLORS[s], ls)
            _close(side, [f.r[:, 1], f.r[:, 2]])
            (top,) = _find(_lines(ax_top), SERVE_COLORS[s], ls)
            _close(top, [f.r[:, 1], f.r[:, 0]])
    for s in SERVES:  # the bounce dots of the three groups
        dots = _find(_lines(ax_top), SERVE_COLORS[s], "None", n=1)
        got = sorted((float(d[0][0]), float(d[1][0])) for d in dots)
        want = sorted((float(g[s].bounce_point[1]), float(g[s].bounce_point[0])) for g in groups.values())
        _close(got, want)


def test_impact_postures_figure(written):
    mode, res, figs, _, _, _ = written
    axes = [ax for ax in figs["impactPostures"].axes if ax.get_title()]
    assert len(axes) == 3
    for ax, s in zip(axes, SERVES):
        P = res.serves[s].posture
        st = forward_kinematics(P.model, P.ik.q)
        (stick,) = _find(_lines(ax), SERVE_COLORS[s], "-", n=len(fig_body.STICK))
        pts = st.points()
        _close(stick.T, np.array([pts[k] for k in fig_body.STICK]), atol=1e-12)
        assert ax.get_title().startswith(f"{s} ({mode} mode), hip {P.ik.hip_height:.2f} m")
        assert f"= {np.linalg.norm(P.racket.v_racket_W):.1f} m/s" in ax.get_title()


def test_body_figure_draws_the_caption_posture(written):
    _, res, figs, _, _, _ = written
    (ax,) = [a for a in figs["BodyFigure1"].axes if hasattr(a, "get_zlim")]
    q = np.deg2rad(load("paper").array("figure1.q", "deg", (12,)))
    pts = forward_kinematics(res.model, q).points()
    (stick,) = _find(_lines(ax), "0.1", "-", n=len(fig_body.STICK))
    _close(stick.T, np.array([pts[k] for k in fig_body.STICK]), atol=1e-12)


# -- recordings ---------------------------------------------------------------------------------
def _scalar_series(store):
    """``{entity path: (time ns, values)}`` of every temporal Scalars series in ``store``."""
    out = {}
    for path in store.schema().entity_paths():
        chunks = [c for c in store.stream().filter(content=path, is_static=False,
                                                   components="Scalars:scalars").to_chunks()
                  if c.entity_path == path]
        if not chunks:
            continue
        t = np.concatenate([c.to_record_batch().column("time").cast("int64").to_numpy() for c in chunks])
        v = np.concatenate([np.array(c.to_record_batch().column("Scalars:scalars").to_pylist(), float).reshape(-1)
                            for c in chunks])
        order = np.argsort(t, kind="stable")
        out[path] = (t[order], v[order])
    return out


def _classify(path):
    """(serve, joint, quantity) of a series path from its segments; quantity 'angle' or a torque part."""
    seg = path.strip("/").split("/")
    serve = [s for s in SERVES if s in seg]
    joint = [int(x[5:]) for x in seg if x.startswith("theta") and x[5:].isdigit()]
    part = [p for p in recording.TORQUE_PARTS if p in seg]
    kind = part[0] if part else ("angle" if any("angle" in x for x in seg) else None)
    return (serve[0] if len(serve) == 1 else None, joint[0] if len(joint) == 1 else None, kind)


def _expected_series(res, serves):
    want = {}
    for s in serves:
        sr = res.serves[s]
        for j in range(1, 13):
            want[(s, j, "angle")] = np.rad2deg(sr.q[:, j - 1])
            for part, attr in PARTS.items():
                want[(s, j, part)] = getattr(sr.torques, attr)[:, j - 1]
    return want


@pytest.mark.parametrize("which", ["flat", "slice", "kick", "all"])
def test_recording_series_and_ids(written, which):
    mode, res, _, _, rec, prov = written
    serves = SERVES if which == "all" else (which,)
    rd = RrdReader(rec / f"serve_{which}.rrd")
    (entry,) = rd.recordings()
    assert entry.recording_id == recording.recording_id(mode, which, prov, serves)
    series = _scalar_series(rd.store())
    got = {}
    for path, tv in list(series.items()):
        seg = path.strip("/").split("/")
        if seg[0] == "speeds":  # |v_head| over the swing (Eq. 11), |v_ball| after impact, m/s
            which_speed, s = seg[1], seg[2]
            sr = res.serves[s]
            want_v = (np.linalg.norm(sr.v_head, axis=1) if which_speed == "racket_head"
                      else np.linalg.norm(sr.launch.flight.v, axis=1))
            _close(tv[1], want_v, rtol=1e-12, atol=1e-12)
            continue
        if seg[0] == "moments":  # anatomical moments over the swing, N m (servelib.anatomy)
            name, s = seg[1], seg[2]
            sr = res.serves[s]
            a_root = None if getattr(sr, "hip", None) is None else sr.hip.a_root(sr.t, float(sr.t[-1]))
            want_m = getattr(anatomy.anatomical_moments(sr.model, sr.body, sr.q, sr.qd, sr.qdd, a_root), name)
            _close(tv[1], want_m, rtol=1e-12, atol=1e-9)
            continue
        key = _classify(path)
        assert None not in key, f"series {path} names no serve, joint and quantity"
        assert key not in got, f"two series for {key}"
        got[key] = tv
    want = _expected_series(res, serves)
    assert set(got) == set(want)
    for key, y in want.items():
        t, v = got[key]
        sr = res.serves[key[0]]
        np.testing.assert_array_equal(t, np.round(sr.t * 1e9).astype(np.int64))
        _close(v, y, rtol=1e-12, atol=1e-12)


def test_recording_ball_paths(written):
    mode, res, _, _, rec, _ = written
    store = RrdReader(rec / "serve_all.rrd").store()
    for s in SERVES:
        f = res.serves[s].launch.flight
        found = 0
        for path in store.schema().entity_paths():
            seg = path.strip("/").split("/")
            if s not in seg or "ball" not in seg:
                continue
            for kind, comp in (("points", "Points3D:positions"), ("strips", "LineStrips3D:strips")):
                for c in store.stream().filter(content=path, components=comp).to_chunks():
                    if c.entity_path != path:
                        continue
                    rows = c.to_record_batch().column(comp).to_pylist()
                    pts = np.array([p for row in rows for p in (row if kind == "points" else row[0])],
                                   float).reshape(-1, 3)
                    if kind == "points":
                        # at contact the ball sits one radius in front of the strings (the flight's
                        # first sample is the racket-head centre), then follows the flight
                        assert abs(np.linalg.norm(pts[0] - f.r[0]) - f.ball_radius) < 1e-6
                        pts, ref = pts[1:], f.r[1:]
                    else:
                        ref = f.r
                    _close(pts, ref, atol=1e-6)  # stored as float32
                    found += 1
        assert found >= 1, f"no ball path of {s}"


@pytest.mark.parametrize("which", ["flat", "all"])
def test_recording_peaks_are_each_joints_largest_torque(written, which):
    """The per-joint peaks view: one bar per joint at its number (serves side by side inside the
    joint's unit width), height max_t |tau_j(t)| of the serve's total torque, N m."""
    mode, res, _, _, rec, _ = written
    serves = SERVES if which == "all" else (which,)
    store = RrdReader(rec / f"serve_{which}.rrd").store()
    for k, s in enumerate(serves):
        path = f"/peaks/{s}"
        (c,) = [c for c in store.stream().filter(content=path, is_static=True).to_chunks() if c.entity_path == path]
        rb = c.to_record_batch()
        values = np.array(rb.column("BarChart:values").to_pylist()[0][0]["buffer"])
        x = np.array(rb.column("BarChart:abscissa").to_pylist()[0][0]["buffer"])
        tau = res.serves[s].torques.tau
        _close(values, np.max(np.abs(tau), axis=0), rtol=1e-12, atol=1e-12)
        assert np.all(np.abs(x - np.arange(1, tau.shape[1] + 1)) < 0.4)      # inside joint j's unit width
        assert np.all(np.diff(x) == pytest.approx(1.0))
    if len(serves) > 1:   # side by side: the serves' bars of one joint do not share a place
        xs = [np.array([c for c in store.stream().filter(content=f"/peaks/{s}", is_static=True).to_chunks()
                        if c.entity_path == f"/peaks/{s}"][0].to_record_batch().column("BarChart:abscissa")
                       .to_pylist()[0][0]["buffer"])[0] for s in serves]
        assert len(set(np.round(xs, 9))) == len(serves)
