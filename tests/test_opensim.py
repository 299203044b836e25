"""The OpenSim export: OpenSim 4.6 loads the model, and its inverse dynamics and forward kinematics
on the exported swing are servelib's."""

import subprocess
import sys

import numpy as np
import pytest

from servelib import engines, ik, opensim_export, pipeline
from servelib.errors import InputError

osim = pytest.importorskip("opensim", reason="OpenSim (dev extra opensim==4.6.*) is not installed")
osim.Logger.removeFileSink()  # no opensim.log in the working folder
osim.Logger.setLevelString("warn")


@pytest.fixture(scope="module", params=pipeline.MODES)
def exported(request, tmp_path_factory, pipeline_run):
    res = pipeline_run(request.param)
    out = {}
    for s, r in res.serves.items():
        folder = tmp_path_factory.mktemp(f"osim_{request.param}_{s}")
        paths = opensim_export.export_result(folder, r)
        model = osim.Model(str(paths["model"]))
        state = model.initSystem()
        out[s] = (r, paths, model, state)
    return out


def test_model_loads_with_servelibs_bodies_and_ranges(exported):
    for s, (r, _, model, state) in exported.items():
        assert model.getNumCoordinates() == 12 and state.getNU() == 12
        bs = model.getBodySet()
        for k, b in enumerate(("torso", "clavicle", "arm", "hand", "racket")):
            body = bs.get(b)
            assert body.getMass() == r.body.masses[k]
            com = body.getMassCenter()
            assert [com.get(i) for i in range(3)] == list(r.body.com_local[k])
            I = body.getInertia()
            m, p = I.getMoments(), I.getProducts()
            Ik = r.body.inertia_local[k]
            assert np.allclose([m.get(i) for i in range(3)], np.diag(Ik), rtol=1e-15, atol=0)
            assert np.allclose([p.get(i) for i in range(3)], [Ik[0, 1], Ik[0, 2], Ik[1, 2]], rtol=1e-15, atol=1e-18)
        total = sum(bs.get(i).getMass() for i in range(bs.getSize()))
        assert total == pytest.approx(r.body.total_mass, rel=1e-14)
        lim = ik.IKParams.from_data(r.model.convention)
        cs = model.getCoordinateSet()
        for i, name in enumerate(opensim_export.coordinate_names()):
            c = cs.get(name)
            assert (c.getRangeMin(), c.getRangeMax()) == (lim.lower[i], lim.upper[i])
            assert not c.getDefaultClamped()
        g = model.getGravity()
        assert [g.get(i) for i in range(3)] == list(r.body.g)


def test_opensim_inverse_dynamics_equals_servelib_tau(exported):
    """OpenSim's InverseDynamicsSolver at the exact q, qd, qdd of every sample (no filtering) gives
    servelib's tau. Measured: below 2e-15 of the peak torque."""
    for s, (r, paths, _, _) in exported.items():
        chain = engines.opensim_chain(paths["model"])
        tau = engines.opensim_inverse_dynamics(chain, r.q, r.qd, r.qdd)
        err = np.abs(tau - r.torques.tau).max() / np.abs(r.torques.tau).max()
        assert err <= 1e-6, (r.mode, s, err)


def test_opensim_racket_head_equals_servelibs(exported):
    """OpenSim's forward kinematics puts the racket_head marker (and every body frame) where
    servelib's does, along the whole swing."""
    for s, (r, paths, _, _) in exported.items():
        chain = engines.opensim_chain(paths["model"])
        head = engines.opensim_marker(chain, "racket_head", r.q)
        worst = np.abs(head - r.chain.r_head_W).max()
        assert worst <= 1e-9, (r.mode, s, worst)
        for name, p in r.chain.points().items():
            if name != "head":
                assert np.abs(engines.opensim_marker(chain, name, r.q[::30]) - p[::30]).max() <= 1e-12
        for k, b in enumerate(("torso", "clavicle", "arm", "hand", "racket")):
            R, o = engines.opensim_body_pose(chain, b, r.q[::10])
            assert np.abs(R - r.chain.R_body[::10, k]).max() <= 1e-12
            assert np.abs(o - r.chain.o_body[::10, k]).max() <= 1e-12


def test_motion_and_forces_files_read_back_through_opensim(exported):
    """The .mot (degrees) and .sto read by OpenSim's TimeSeriesTable: time column, coordinate
    columns, values equal to the swing and to servelib's tau."""
    r, paths, _, _ = exported["slice"]
    names = opensim_export.coordinate_names()
    mot = osim.TimeSeriesTable(str(paths["motion"]))
    assert mot.getTableMetaDataAsString("inDegrees") == "yes"
    assert list(mot.getColumnLabels()) == names
    assert np.allclose(np.array(mot.getIndependentColumn()), r.t, rtol=0, atol=1e-15)
    q = np.column_stack([mot.getDependentColumn(n).to_numpy() for n in names])
    assert np.abs(np.deg2rad(q) - r.q).max() <= 1e-14
    sto = osim.TimeSeriesTable(str(paths["forces"]))
    assert list(sto.getColumnLabels()) == [n + "_moment" for n in names]
    tau = np.column_stack([sto.getDependentColumn(n + "_moment").to_numpy() for n in names])
    np.testing.assert_array_equal(tau, r.torques.tau)


def test_cli_export_opensim(tmp_path):
    out = tmp_path / "osim"
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "export", "opensim", str(out), "--serve", "flat",
                        "--mode", "physics"], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert sorted(x.name for x in out.iterdir()) == ["MANIFEST.json", "serve_flat_physics.mot",
                                                     "serve_flat_physics.osim", "serve_flat_physics.sto"]
    from servelib import io

    st = io.verify_set(out)  # one published set: every file's digest matches its manifest
    assert st.complete and sorted(st.manifest["files"]) == ["serve_flat_physics.mot", "serve_flat_physics.osim",
                                                            "serve_flat_physics.sto"]
    model = osim.Model(str(out / "serve_flat_physics.osim"))
    model.initSystem()
    blocker = tmp_path / "file.txt"
    blocker.write_text("x\n")
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "export", "opensim", str(blocker), "--serve", "flat"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "not a folder" in p.stderr


def test_frame_fixed_xyz_angles(pipeline_run):
    from servelib.kinematics import rodrigues

    ex, ey, ez = np.eye(3)
    rng = np.random.default_rng(5)
    for a, b, c in list(rng.uniform(-3, 3, (10, 3))) + [(0.3, np.pi / 2, 0.0), (0.3, -np.pi / 2, 0.0)]:
        R = rodrigues(ex, a) @ rodrigues(ey, b) @ rodrigues(ez, c)
        x, y, z = opensim_export.xyz_body_fixed(R)
        assert np.allclose(rodrigues(ex, x) @ rodrigues(ey, y) @ rodrigues(ez, z), R, atol=1e-12)
    r = pipeline_run("paper", ("flat",)).serves["flat"]
    with pytest.raises(InputError, match="finite angles"):
        opensim_export.chain_to_osim(r.model, r.body, np.zeros(11), np.zeros(12))


def test_arm14_model_loads_and_its_inverse_dynamics_equals_servelib(tmp_path):
    """The anatomical chain as an OpenSim model: coordinates joint_1..joint_14, its six bodies
    (plus one massless link between the collinear shoulder axes 6 and 8), and OpenSim's inverse
    dynamics and marker positions equal servelib's."""
    from servelib import dynamics, kinematics

    model = kinematics.ChainModel.from_data(chain="arm14")
    body = dynamics.BodyParams.from_data(model)
    path = tmp_path / "arm14.osim"
    path.write_text(opensim_export.chain_to_osim(model, body, -np.full(14, 3.0), np.full(14, 3.0)))
    chain = engines.opensim_chain(path)
    m, state, _ = chain
    assert m.getNumCoordinates() == 14 and state.getNU() == 14
    assert opensim_export.coordinate_names(model) == [f"joint_{n}" for n in range(1, 15)]
    bs = m.getBodySet()
    for k, b in enumerate(model.bodies):
        assert bs.get(b).getMass() == body.masses[k]
    rng = np.random.default_rng(6)
    q, qd, qdd = rng.uniform(-2, 2, (4, 14)), rng.normal(0, 5, (4, 14)), rng.normal(0, 50, (4, 14))
    ours = dynamics.inverse_dynamics(model, body, q, qd, qdd).tau
    tau = engines.opensim_inverse_dynamics(chain, q, qd, qdd)
    assert np.abs(tau - ours).max() <= 1e-9 * np.abs(ours).max()
    st = kinematics.forward_kinematics(model, q)
    np.testing.assert_allclose(engines.opensim_marker(chain, "elbow", q), st.o_body[:, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(engines.opensim_marker(chain, "racket_head", q), st.r_head_W, rtol=0, atol=1e-12)


def test_an_export_that_fails_midway_leaves_the_previous_export_whole(exported, tmp_path, monkeypatch):
    # The three files are one set: a failure while the third is written leaves the folder's previous
    # export (and a file of the user's) as they were, and no staging debris.
    from servelib import io

    r = next(iter(exported.values()))[0]
    folder = tmp_path / "osim"
    paths = opensim_export.export_result(folder, r)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    (folder / "notes.txt").write_text("mine\n")
    assert io.verify_set(folder).complete
    real = opensim_export.storage_text

    def failing(name, *a, **k):
        if name.endswith("_forces"):
            raise OSError(28, "No space left on device", str(paths["forces"]))
        return real(name, *a, **k)

    monkeypatch.setattr(opensim_export, "storage_text", failing)
    with pytest.raises(OSError):
        opensim_export.export_result(folder, r)
    assert {p.name: p.read_bytes() for p in folder.iterdir() if p.name != "notes.txt"} == before
    assert (folder / "notes.txt").read_text() == "mine\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["osim"], "staging debris left beside the folder"
