"""Every artifact of a pipeline result, and ``servelib reproduce`` (floor 5 of the layout).

:func:`write_artifacts` writes the figures (``servelib.figures.*``), Table 1 (``servelib.tables``),
the claims ledger (``servelib.ledger``), ``results.json`` (``servelib.pipeline.results_dict``) and
the Rerun recordings (``servelib.recording``) of one :class:`servelib.pipeline.PipelineResult`.
:func:`reproduce` runs :func:`servelib.pipeline.run`, writes every artifact into a staging folder
on each destination's filesystem and publishes each destination as one transaction
(:class:`servelib.io.Publisher`), so a failing stage, a full disk or a signal leaves the previous
complete set. Nothing here recomputes physics.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from servelib import io, ledger, parallel, pipeline, recording, resultset, tables, trajectory
from servelib.errors import InputError
from servelib.figures import aero as fig_aero
from servelib.figures import body as fig_body
from servelib.figures import dynamics as fig_dyn
from servelib.figures import laws as fig_laws
from servelib.figures import style as fig_style
from servelib.figures import trajectory as fig_traj
from servelib.provenance import fixed as provenance_of_run
from servelib.provenance import ENVIRONMENT, environment, portable
from servelib.provenance import provenance as make_provenance
from servelib.io import atomic_write_text
from servelib.laws import DEFAULT_LAW, LAWS
from servelib.kinematics import forward_kinematics
from servelib.pipeline import MODES, SERVES, PipelineResult, _stage, results_dict, run


def write_trajectory_figures(res: PipelineResult, out_dir) -> list:
    """``Angle7To10``, ``flat/slice/kickServe3D`` and ``TSweep`` of ``res`` into ``out_dir``: the
    pipeline's samples ``(s, q)``, snapshots at ``snapshot_s``, head paths of ``head_path_samples``
    points, the paper cubic's T sweeps (none on another law) and chosen T
    (``servelib.figures.trajectory.make_trajectory_figures``)."""
    rs, cfg = res.serves, res.config
    samples = {s: (r.s, r.q) for s, r in rs.items()}
    snaps = {s: pipeline.result_snapshots(r, cfg.snapshot_s) for s, r in rs.items()}
    paths = {s: pipeline.result_snapshots(r, np.linspace(0, 1, cfg.head_path_samples)).state.r_head_W
             for s, r in rs.items()}
    tp = trajectory.TrajectoryParams.from_data()
    return fig_traj.make_trajectory_figures(
        out_dir, samples, snaps, {s: r.sweep for s, r in rs.items() if r.sweep is not None} or None,
        {s: r.T for s, r in rs.items()}, (tp.T_min, tp.T_max), paths=paths, mode=res.mode)


def write_stage_figures(res: PipelineResult, figs: Path, content: dict) -> list:
    """The figures of the stages up to the inverse dynamics (BodyFigure1, impactPostures,
    ballFlight, the trajectory figures, torque7-10) of ``res`` into ``figs``; their paths."""
    mode, rs = res.mode, res.serves
    written = [*fig_body.make_body_figure1(figs, res.model, mode=mode)]
    written += fig_body.make_impact_postures(figs, {s: r.posture for s, r in rs.items()})
    physics = res.launches.get("physics")
    groups = fig_aero.flight_groups(res.launches["paper"], res.comparison,
                                    physics if physics is not None else res.launches["paper"])
    if physics is None:  # physics-mode launches not available: the figure shows the other groups only
        groups = groups[:2]
    written += fig_aero.save_ball_flight(groups, figs, mode=mode, provenance=content)
    written += write_trajectory_figures(res, figs)
    written += fig_dyn.make_torque_figures(figs, {s: r.torques for s, r in rs.items()},
                                           {s: r.s for s, r in rs.items()}, mode=mode)
    return written


def write_artifacts(res, out, recordings, *, provenance: dict, recording_laws=(),
                    render: bool = True, with_recordings: bool = True, pool=None) -> list[Path]:
    """Write every artifact of ``res`` under ``out`` (figures/, tables/, claims.md, results.json,
    series.parquet, ENVIRONMENT.json) and ``recordings`` (``*.rrd``). Returns the written paths
    (in their final place).

    ``res``: a :class:`servelib.pipeline.PipelineResult`, or a :class:`servelib.pipeline.PendingRun`
    whose law comparisons and replays are still jobs of ``pool``: the figures of the first stages
    are drawn meanwhile. ``pool`` (a :class:`servelib.parallel.Pool`) draws each figure as one job
    (:func:`servelib.figures.style.rendering`); default: one after another, here.

    Content files carry :func:`servelib.provenance.portable` (the inputs digest and the command);
    the machine's package versions, Python, CPU and BLAS go to ``ENVIRONMENT.json`` only. Numbers
    are written at the digits of their family (``data/replication.toml``); every figure's plotted
    data, on the same grid, is summarised in ``figures/plotted.json`` (what ``servelib check``
    compares). ``render=False`` writes that summary without drawing any PDF or PNG and
    ``with_recordings=False`` skips the recordings (``servelib check``).

    With a law comparison (``run(compare=...)``): ``lawComparison``, ``kinematicSequence``,
    ``tables/laws.{csv,md}`` and the claims' law columns. Recordings: the swing of ``res.law``, and
    one set per law of ``recording_laws`` besides (``serve_<x>_<law>.rrd``)."""
    out, recordings = Path(out), Path(recordings)
    pending = res if isinstance(res, pipeline.PendingRun) else None
    early = res if pending is None else pending.early
    content = portable(provenance)
    figs = out / "figures"
    with fig_style.rendering(pool or parallel.INLINE):  # the drawings go on while the rest is written
        with fig_style.collecting(render) as plotted:
            written = write_stage_figures(early, figs, content)
            res = early if pending is None else pending.result()
            results = results_dict(res, content)
            if "laws_compared" in results:
                written += fig_laws.make_law_figures(figs, results, results["plausibility"], mode=res.mode,
                                                     provenance=content)
        written.append(_write_json(figs / PLOTTED, {"figures": dict(sorted(plotted.items())),
                                                    "provenance": {"inputs_sha256": content["inputs_sha256"]}}))
        written += write_records(res, results, out, recordings, content=content, provenance=provenance,
                                 recording_laws=recording_laws if with_recordings else None)
    return [Path(p) for p in written]


def write_records(res: PipelineResult, results: dict, out: Path, recordings: Path, *, content: dict,
                  provenance: dict, recording_laws=()) -> list:
    """Table 1, the laws table, the claims ledger, results.json, series.parquet, ENVIRONMENT.json
    of ``res`` (its ``results``) under ``out`` and, unless ``recording_laws`` is None, the
    recordings (:func:`write_artifacts`) in ``recordings``; their paths."""
    mode, rs = res.mode, res.serves
    written = list(tables.write_table1({s: r.posture for s, r in rs.items()}, out / "tables", provenance=content))
    by_law = None
    if "laws_compared" in results:
        written += tables.write_laws_table(results, out / "tables", provenance=content)
        by_law = ledger.evaluate_claims_by_law(results)
    written.append(ledger.write_claims(ledger.evaluate_claims(results), out, mode=mode, by_law=by_law,
                                       plausible=ledger.law_plausibility(results)))
    written += resultset.write(out, results)
    written.append(_write_json(out / ENVIRONMENT, environment(provenance)))
    if recording_laws is None:
        return written
    table1_md = (out / "tables" / "table1.md").read_text(encoding="utf-8")
    params = {f"{stem}.{e.key}": e for stem, e in ledger.assumption_entries()}
    sets = [(res.law, {s: recording_data(r) for s, r in rs.items()})]
    for law in recording_laws:
        if law != res.law:
            sets.append((law, {s: recording_data(r, r.laws[law]) for s, r in rs.items()}))
    for law, data in sets:
        written += write_law_recordings(data, recordings, law, mode=mode, table1_md=table1_md, params=params,
                                        provenance=provenance)
    return written


#: What each worker process of :func:`reproduce` imports when it starts (before its first job).
WORKER_MODULES = ("servelib.pipeline", "servelib.replay", "servelib.laws.compare", "servelib.figures.style",
                  "mpl_toolkits.mplot3d")

#: The plotted-data summary of a set's figures (``servelib.figures.style.plotted_data``).
PLOTTED = "plotted.json"


def keep_environment_if_unchanged(new: Path, dest: Path) -> bool:
    """When every content file staged in ``new`` equals, byte for byte, the file of the same name in
    ``dest`` (and ``dest`` holds no other), the set has been reproduced, not changed: keep
    ``dest``'s ``ENVIRONMENT.json`` (the run that made those bytes) instead of this run's. Returns
    whether it was kept. So another machine that reproduces the set leaves it untouched."""
    import filecmp

    old_env = dest / ENVIRONMENT
    if not old_env.is_file():
        return False
    skip = {ENVIRONMENT, io.MANIFEST}
    staged = {p.relative_to(new).as_posix() for p in new.rglob("*") if p.is_file()} - skip
    try:
        listed = set(json.loads((dest / io.MANIFEST).read_text(encoding="utf-8"))["files"]) - skip
    except (OSError, ValueError, KeyError):
        return False
    if staged != listed or not all(filecmp.cmp(new / n, dest / n, shallow=False) for n in sorted(staged)):
        return False
    io.atomic_write_bytes(new / ENVIRONMENT, old_env.read_bytes())
    return True


def recording_name(name: str, law: str) -> str:
    """``serve_<x>.rrd`` for the paper's law, ``serve_<x>_<law>.rrd`` for another law."""
    return name if law == DEFAULT_LAW else name.replace(".rrd", f"_{law}.rrd")


def write_law_recordings(data: dict, recordings, law: str, *, mode: str, table1_md: str, params: dict,
                         provenance: dict) -> list:
    """:func:`servelib.recording.write_recordings` for swings of ``law``: the law goes into the
    recordings' parameters (``trajectory_law``) and provenance (``law``) and, unless it is the
    paper's cubic, into the file names (:func:`recording_name`; written in a scratch folder inside
    ``recordings`` and renamed)."""
    recordings = Path(recordings)
    if law == DEFAULT_LAW:
        return recording.write_recordings(data, recordings, mode=mode, table1_md=table1_md, params=params,
                                          provenance=provenance)
    scratch = recordings / f".law-{law}"
    files = recording.write_recordings(data, scratch, mode=mode, table1_md=table1_md,
                                       params={**params, "trajectory_law": law}, provenance={**provenance, "law": law})
    out = []
    for f in files:
        dest = recordings / recording_name(Path(f).name, law)
        os.replace(f, dest)
        out.append(dest)
    scratch.rmdir()
    return out


def anatomical_series(r) -> dict:
    """The anatomical moments of one :class:`servelib.pipeline.ServeResult` over its swing
    (:func:`servelib.anatomy.anatomical_moments`, the hip's prescribed acceleration included):
    ``{name: (N,)}`` N m, the one-axis moments only (``shoulder_internal_rotation``, ...,
    ``elbow_varus`` on a chain with an elbow)."""
    from servelib import anatomy

    a_root = None if getattr(r, "hip", None) is None else r.hip.a_root(r.t, float(r.t[-1]))
    m = anatomy.anatomical_moments(r.model, r.body, r.q, r.qd, r.qdd, a_root)
    out = {}
    for f in dataclasses.fields(m):
        v = getattr(m, f.name)
        if v is not None and np.ndim(v) == 1:
            out[f.name] = np.asarray(v)
    return out


def recording_data(r, swing=None, *, kind: str | None = None) -> "recording.ServeRecordingData":
    """What the recordings show of one :class:`servelib.pipeline.ServeResult`: its samples, torques,
    anatomical moments (:func:`anatomical_series`), ball flight (with its radius and bounce) and,
    when the pipeline ran it, the multiple-shooting replay with its forward kinematics
    (``ServeResult.replay``), on the result's chain. ``swing``: another law's samples instead (a
    :class:`servelib.laws.compare.LawComparison`: ``t, q, torques, chain, v_head``), then without the
    replay and the moments. ``kind``: the serve type, when the recording names the serve otherwise
    (a design)."""
    f, g = r.launch.flight, (r.replay if swing is None else None)
    s = r if swing is None else swing
    ghost = {} if g is None else {"ghost_t": g.t, "ghost_q": g.q, "ghost_chain": forward_kinematics(r.model, g.q),
                                  "ghost_restarts": g.restarts, "ghost_q_error": g.q_error}
    return recording.ServeRecordingData(
        t=s.t, q=s.q, tau=s.torques.tau, tau_in=s.torques.tau_in, tau_g=s.torques.tau_g, chain=s.chain,
        racket_velocity=s.v_head, ball_t=f.t, ball_r=f.r, server_position=r.model.server_position_C,
        ball_v=f.v, ball_radius=f.ball_radius, bounce_time=f.bounce_time, bounce_point=f.bounce_point,
        model=None if r.model.presentation.paper else r.model, kind=kind,
        moments=anatomical_series(r) if swing is None else None, **ghost)


def recording_of(res: PipelineResult, provenance: dict | None = None) -> bytes:
    """The recording of ``res`` as ``.rrd`` bytes, in memory (``serve_all.rrd`` for several serves,
    ``serve_<name>.rrd`` for one), with the same Table 1 (written to a temporary folder), parameters
    and provenance as :func:`write_artifacts`: for showing in a notebook (``rerun_notebook``)."""
    import tempfile

    prov = make_provenance() if provenance is None else provenance
    rows = {s: r.posture for s, r in res.serves.items()}
    with tempfile.TemporaryDirectory(prefix="servelib-table1-") as tmp:
        tables.write_table1(rows, tmp, provenance=prov)
        table1_md = (Path(tmp) / "table1.md").read_text(encoding="utf-8")
    params = {f"{stem}.{e.key}": e for stem, e in ledger.assumption_entries()}
    return recording.serve_recording({s: recording_data(r) for s, r in res.serves.items()}, mode=res.mode,
                                     table1_md=table1_md, params=params, provenance=prov)


def _write_json(path: Path, obj) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


#: The files a set written before manifests owned (replaced or removed by the first new set).
LEGACY_OUT = ("figures/*.pdf", "figures/*.png", "tables/table1.*", "claims.md", "results.json")
LEGACY_RECORDINGS = ("serve_*.rrd",)


def repo_root() -> Path | None:
    """The servelib checkout this package runs from (the folder holding ``pyproject.toml``,
    ``data/`` and ``paper/README.md``), or None for an installed copy."""
    root = Path(__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file() and (root / "data").is_dir() and (root / "paper" / "README.md").is_file():
        return root
    return None


#: ``servelib reproduce --law`` choices: a law of :data:`servelib.laws.LAWS`, or ``all``.
LAW_CHOICES = tuple(LAWS) + ("all",)


def default_folders(mode: str, law: str = DEFAULT_LAW) -> tuple[Path, Path]:
    """Where ``servelib reproduce`` writes by default, in the checkout's root (whatever the current
    folder): ``paper/`` and ``recordings/`` for the paper mode, ``paper/physics/`` and
    ``recordings/physics/`` for the physics mode (so both sets coexist). :class:`InputError` when
    servelib does not run from a checkout (then ``--out`` and ``--recordings`` are required)."""
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    root = repo_root()
    if root is None:
        raise InputError("--out and --recordings are required: servelib does not run from a checkout "
                         "(no default paper/ folder)")
    sub = (Path("paper"), Path("recordings")) if mode == "paper" else (Path("paper/physics"), Path("recordings/physics"))
    if law != DEFAULT_LAW:     # another main law: its own set beside the committed one
        sub = (sub[0] / "laws" / law, sub[1] / "laws" / law)
    return root / sub[0], root / sub[1]


def resolve_folders(mode: str, out=None, recordings=None, law: str = DEFAULT_LAW) -> tuple[Path, Path]:
    """The folders of one run: the given ones, else :func:`default_folders`.

    With ``SERVELIB_DATA`` set (data from another folder) both must be given, so that a what-if
    run never overwrites the committed ``paper/``. Empty names, equal folders, a folder inside a
    staging folder or an existing file raise :class:`InputError` naming the option."""
    for name, v in (("--out", out), ("--recordings", recordings)):
        if v is not None and not str(v).strip():
            raise InputError(f"{name} must be a folder name, got an empty string")
    if os.environ.get("SERVELIB_DATA") and (out is None or recordings is None):
        missing = " and ".join(n for n, v in (("--out", out), ("--recordings", recordings)) if v is None)
        raise InputError(f"SERVELIB_DATA is set (data other than the committed data/): give {missing} "
                         "so that the committed artifacts are not overwritten")
    if out is None or recordings is None:
        d_out, d_rec = default_folders(mode, law)
        out = d_out if out is None else out
        recordings = d_rec if recordings is None else recordings
    out, recordings = Path(out), Path(recordings)
    if out.resolve() == recordings.resolve():
        raise InputError(f"--out and --recordings must be different folders, both are {out}")
    for name, p in (("--out", out), ("--recordings", recordings)):
        if p.exists() and not p.is_dir():
            raise InputError(f"{name} {p} is not a folder")
        if any(part.startswith(io.STAGE_PREFIX) for part in p.resolve().parts):
            raise InputError(f"{name} {p} is inside a staging folder of servelib reproduce")
        _writable_ancestor(name, p)
    return out, recordings


def command_line(mode: str, serves, law: str = DEFAULT_LAW) -> str:
    """The canonical command recorded in the artifacts (the output folders change no content)."""
    serves = tuple(serves)
    which = "all" if serves == SERVES else ",".join(serves)
    return f"servelib reproduce --mode {mode} --serve {which}" + ("" if law == DEFAULT_LAW else f" --law {law}")


def check_law(law: str) -> str:
    """``law`` if it is one of :data:`LAW_CHOICES`, else :class:`InputError` listing them."""
    if law not in LAW_CHOICES:
        raise InputError(f"--law must be one of {', '.join(LAW_CHOICES)}; got {law!r}")
    return law


def reproduce(out=None, serves=SERVES, mode="paper", recordings=None, *, progress=None,
              law: str = DEFAULT_LAW, ghost: bool = True, workers: int | None = None) -> list[Path]:
    """Run the pipeline and publish every artifact: ``out`` and ``recordings`` each receive the
    complete new set, or keep their complete previous set (:class:`servelib.io.Publisher`: staged
    on the destination's filesystem, locked, journaled, swapped by rename, with a manifest).

    ``out``/``recordings`` default to :func:`default_folders` (required with ``SERVELIB_DATA``).
    Returns the final paths of the written files (manifests included).

    Every run compares all laws of :data:`servelib.laws.LAWS` (figures ``lawComparison``,
    ``kinematicSequence``, ``tables/laws.*``, the claims' law columns, ``serves.<s>.laws``).
    ``law``: the main law, whose swing feeds torque7-10, ``serves.<s>.{q, tau, ...}``, the claims'
    status column and the recordings (default ``paper``, the cubic of Sec. 4); a law other than
    ``paper`` writes by default into ``<out>/laws/<law>`` and ``<recordings>/laws/<law>``, with the law
    in the recordings' names. ``all``: the main law ``paper`` plus recordings of every law.
    ``ghost``: run the forward-dynamics replay (``pipeline.run(replay=True)``, about 1 s per serve)
    and draw it in the recordings.
    ``workers``: processes for the law comparisons, the replays and the figures' drawing
    (:func:`servelib.parallel.pool`; default one per core, 1 = everything in this process; the
    artifacts are the same). As for any program that starts processes, a script calling this with
    more than one worker must do so under ``if __name__ == "__main__":``.
    """
    progress = progress if progress is not None else (lambda line: print(line, file=sys.stderr, flush=True))
    if mode not in MODES:
        raise InputError(f"mode must be one of {MODES}, got {mode!r}")
    serves = tuple(serves)
    if not serves or any(s not in SERVES for s in serves):
        raise InputError(f"serves must be a non-empty subset of {SERVES}, got {serves!r}")
    serves = tuple(s for s in SERVES if s in serves)
    check_law(law)
    main = DEFAULT_LAW if law == "all" else law
    out, recordings = resolve_folders(mode, out, recordings, law)
    t0 = time.perf_counter()
    pubs = []
    try:
        for name, dest, legacy in (("--out", out, LEGACY_OUT), ("--recordings", recordings, LEGACY_RECORDINGS)):
            pubs.append(io.Publisher(dest, name, legacy).open(progress))
        pub_out, pub_rec = pubs
        # one BLAS thread: the committed artifacts must not depend on the machine's thread count,
        # whose split of a matrix product moves the last bits of the results
        with threadpool_limits(limits=1, user_api="blas"), parallel.pool(workers, WORKER_MODULES) as jobs:
            pending = pipeline.start(mode, serves, progress=progress, law=main, compare=tuple(LAWS), replay=ghost,
                                     pool=jobs)
            prov = make_provenance(command_line(mode, serves, law))
            with _stage("artifacts (figures, Table 1, claims, results.json, recordings)", pending.early.timings,
                        progress), provenance_of_run(prov):
                write_artifacts(pending, pub_out.new, pub_rec.new, provenance=prov,
                                recording_laws=tuple(LAWS) if law == "all" else (), pool=jobs)
            if keep_environment_if_unchanged(pub_out.new, pub_out.dest):
                progress(f"[servelib] {out}: every content file is unchanged; its {ENVIRONMENT} "
                         "(the environment that made it) is kept")
        description = {"made_by": command_line(mode, serves, law), "mode": mode, "serves": list(serves),
                       "inputs_sha256": prov["inputs_sha256"], "data": prov["data"]["source"]}
        final = []
        with io.deferred_signals():  # once the first set is committed, the second one follows
            for i, (pub, kind) in enumerate(((pub_rec, "recordings"), (pub_out, "artifacts"))):
                m = pub.commit({**description, "kind": kind}, interruptible=i == 0)
                final += [pub.dest / n for n in sorted(m["files"])] + [pub.dest / io.MANIFEST]
        late = io.take_deferred_signal()
        if late is not None:
            progress(f"[servelib] signal {late} arrived after the commit point: both sets were published")
    finally:
        for pub in reversed(pubs):
            pub.close()
    progress(f"[servelib] {mode} mode: {len(final)} files in {out} and {recordings} "
             f"({time.perf_counter() - t0:.1f} s)")
    return final


def _writable_ancestor(name: str, path: Path) -> Path:
    """The nearest existing folder at or above ``path``; :class:`InputError` naming the option
    when it is not a writable folder (checked before any stage runs)."""
    p = path.absolute()
    while not p.exists():
        p = p.parent
    if not p.is_dir() or not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{name} {path} is not writable (nearest existing folder: {p})")
    return p
