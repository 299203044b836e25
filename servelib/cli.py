"""The ``servelib`` command (floor 6): ``servelib reproduce``, ``servelib model --urdf FILE`` /
``--mjcf FILE`` (``--serve S --mode M`` places the hip of that serve; ``--chain NAME`` exports another
chain of ``data/chains/``), ``servelib export opensim DIR
--serve S --mode M``, ``servelib serve [REQUEST.toml] --out DIR [flags]`` (design one serve,
:mod:`servelib.serve`; several request files or ``--squad players.csv``: a squad,
:mod:`servelib.squad`), ``servelib sensitivity --out DIR`` (:mod:`servelib.sensitivity`), ``servelib
site --out DIR`` (the static site, :mod:`servelib.site`).

Exit status: 0 success; 2 bad arguments or input (one line on stderr naming the input), a file or
folder that cannot be written or read (one line naming the path and the cause: disk full,
permission denied, I/O error), another run writing the same folder; 130 interrupted by Ctrl-C
(SIGINT), 143 by SIGTERM (nothing published); 1 an internal error (one line). No traceback
reaches the user unless ``SERVELIB_DEBUG=1``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import traceback

from servelib.errors import ServelibError

SERVES = ("flat", "slice", "kick")
MODES = ("paper", "physics")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line on stderr, exit 2
        sys.stderr.write(f"servelib: error: {message}\n")
        raise SystemExit(2)


def _folder(value: str) -> str:
    if not value.strip():
        raise argparse.ArgumentTypeError("must be a folder name, got an empty string")
    if "\0" in value:
        raise argparse.ArgumentTypeError("must not contain a NUL character")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="servelib", description="Reproduce Youn's tennis-serve pipeline: ball -> racket -> body.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("reproduce", help="run the pipeline and write every artifact")
    r.add_argument("--out", default=None, type=_folder,
                   help="output folder (default: <checkout>/paper for --mode paper, <checkout>/paper/physics "
                        "for --mode physics; required when SERVELIB_DATA is set)")
    r.add_argument("--serve", choices=SERVES + ("all",), default="all",
                   help="which serve (default: all); a single serve publishes a set holding only that serve")
    r.add_argument("--mode", choices=MODES, default="paper",
                   help="paper: the paper's launch vectors and implied impact point; physics: the stated aerodynamics (default: paper)")
    r.add_argument("--recordings", default=None, type=_folder,
                   help="folder for the Rerun .rrd files (default: <checkout>/recordings, recordings/physics for "
                        "--mode physics; required when SERVELIB_DATA is set)")
    r.add_argument("--law", default="paper", metavar="LAW",
                   help="trajectory law of the main swing: paper (the cubic of Sec. 4, default), min_jerk, effort, "
                        "torque, or all (paper plus recordings of every law); every run compares all laws. A law "
                        "other than paper writes by default into <out>/laws/<law>")
    r.add_argument("--no-ghost", action="store_true",
                   help="skip the forward-dynamics replay drawn as a ghost in the recordings (about 1 s per serve)")
    r.add_argument("--workers", type=_positive_int, default=None,
                   help="processes for the law comparisons, replays and figures (default: one per core; "
                        "1 = all in this process; the artifacts are the same)")
    c = sub.add_parser("check", help="regenerate the set and compare it with the committed one within stated tolerances")
    c.add_argument("--mode", choices=MODES + ("all",), default="all", help="which set (default: all = both)")
    c.add_argument("--against", default=None, type=_folder,
                   help="the set to compare with (default: the checkout's paper/ and paper/physics/)")
    c.add_argument("--report", default=None, type=_folder,
                   help="folder for check.md and check.json (default: <checkout>/build/check, or none outside a checkout)")
    c.add_argument("--every", action="store_true", help="print every quantity, not only the largest per family")
    m = sub.add_parser("model", help="export a chain (default: the paper's 12-DOF chain)")
    fmt = m.add_mutually_exclusive_group(required=True)
    fmt.add_argument("--urdf", metavar="FILE", type=_folder, help="write the chain as URDF to FILE")
    fmt.add_argument("--mjcf", metavar="FILE", type=_folder, help="write the chain as MuJoCo MJCF to FILE")
    m.add_argument("--serve", choices=SERVES, default=None,
                   help="put the hip where this serve's impact-posture IK puts it (default: the standing hip height)")
    m.add_argument("--mode", choices=MODES, default=None, help="the serve's mode (with --serve; default: paper)")
    m.add_argument("--chain", default=None, help="chain of data/chains/ to export (default: data/kinematics.toml default.chain)")
    e = sub.add_parser("export", help="export one serve for another tool")
    e.add_argument("tool", choices=("opensim",), help="opensim: .osim model, .mot motion, .sto generalized forces")
    e.add_argument("dir", metavar="DIR", type=_folder, help="output folder")
    e.add_argument("--serve", choices=SERVES, required=True, help="which serve")
    e.add_argument("--mode", choices=MODES, default="paper", help="the serve's mode (default: paper)")
    _serve_parser(sub)
    _add_sensitivity(sub)
    w = sub.add_parser("site", help="build the replication as a static web site (Sphinx + myst-nb)")
    w.add_argument("--out", required=True, type=_folder, help="output folder of the site")
    w.add_argument("--cache", default=None, type=_folder,
                   help="build cache: artifacts, executed notebooks, viewer (default: <checkout>/build/site-cache)")
    return p


def _serve_parser(sub) -> None:
    """``servelib serve [REQUEST.toml ...] [--squad players.csv] --out DIR [flags]`` (README.md
    "Design a serve")."""
    v = sub.add_parser("serve", help="design a serve for a player (speed, spin, aim, contact), or a squad's")
    v.add_argument("request", nargs="*", default=[],
                   help="request file(s) (TOML); flags override their keys; several: one design each, OUT/<name>/")
    v.add_argument("--out", required=True, type=_folder,
                   help="output folder (results.json, figures/, serve.rrd; a squad: OUT/<name>/ and squad.csv/.md/.png)")
    v.add_argument("--squad", type=_folder, default=None,
                   help="players CSV (name,height,mass,sex,hand[,speed,target,court,kind]): each player x each "
                        "request file's serve, or the default flat, slice and kick (README.md 'Design a serve')")
    v.add_argument("--workers", type=_positive_int, default=None,
                   help="processes designing a squad at once (default: the cores)")
    v.add_argument("--speed", help="ball speed: m/s, or '<number> km/h'")
    v.add_argument("--spin-rpm", dest="spin_rpm", type=float, help="spin (rpm) about --spin-axis")
    v.add_argument("--spin-axis", dest="spin_axis", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="spin axis in the paper frame (x toward the dominant side)")
    v.add_argument("--topspin", type=float, help="topspin component (rpm, about -x)")
    v.add_argument("--sidespin", type=float, help="sidespin component (rpm, about +z: curves away from the dominant side)")
    v.add_argument("--target", help="named target: wide, body or T")
    v.add_argument("--court", help="deuce or ad (where the server stands)")
    v.add_argument("--aim", type=float, nargs=2, metavar=("X", "Y"), help="aim point (m, fixed court frame)")
    v.add_argument("--contact", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="contact point (m, fixed court frame; default: from stature)")
    v.add_argument("--contact-offset", dest="contact_offset", type=float, nargs=3, metavar=("DX", "DY", "Z"),
                   help="contact point from where the server stands (m: toward the dominant side, toward the net, up)")
    v.add_argument("--stance", type=float,
                   help="where the server stands: m from the centre mark along the baseline (default 3.0)")
    v.add_argument("--height", type=float, help="player stature (m)")
    v.add_argument("--mass", type=float, help="player body mass (kg)")
    v.add_argument("--sex", help="male or female (de Leva 1996 table)")
    v.add_argument("--hand", help="right or left")
    v.add_argument("--chain", help="chain model of data/chains/ (default: data/kinematics.toml default.chain)")
    v.add_argument("--law", help="trajectory law (paper)")
    v.add_argument("--T", dest="T", type=float, help="swing duration (s; default: the law's choice)")
    v.add_argument("--posture", action="append", metavar="NAME=DEG",
                   help="a stated impact angle in place of the chain's (NAME of data/chains/<chain>.toml "
                        "[ik.inputs], e.g. wrist_flexion; deg, inside the joint's range of motion); repeat for several")
    v.add_argument("--name", help="label of the design (file-name characters)")
    v.add_argument("--kind", help="figure style: flat, slice or kick (default: from the spin)")
    v.add_argument("--no-figures", dest="figures", action="store_false", help="skip the figures")
    v.add_argument("--no-recording", dest="recording", action="store_false", help="skip serve.rrd")
    v.add_argument("--pdf", action="store_true", help="write each figure as PDF too (slower: about twice the time of a figure)")
    v.add_argument("--cross-check", dest="cross_check", action="store_true",
                   help="also solve the swing's QP with cvxpy/OSQP and require agreement with the closed form "
                        "(results.json solver_agreement; about 0.5 s)")


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {n}")
    return n


def _add_sensitivity(sub) -> None:
    s = sub.add_parser("sensitivity", help="global sensitivity of torques and claims to the assumed inputs")
    s.add_argument("--n", type=_positive_int, default=None,
                   help="base sample size (Sobol: a power of two, n (D + 2) samples; Morris: n trajectories; "
                        "default data/uncertainty.toml study.default_n)")
    s.add_argument("--method", choices=("sobol", "morris"), default="sobol", help="default: sobol")
    s.add_argument("--mode", choices=MODES, default="physics", help="default: physics")
    s.add_argument("--law", choices=("paper", "min_jerk", "all"), default="all",
                   help="closed-form trajectory law (default: all = both)")
    s.add_argument("--out", required=True, type=_folder, help="output folder (one set, with its manifest)")
    s.add_argument("--inputs", default=None, type=_folder,
                   help="distributions file (default data/uncertainty.toml)")
    s.add_argument("--cache", default=None, type=_folder,
                   help="chunk cache folder (default $SERVELIB_CACHE or <checkout>/.cache/sensitivity)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    g.add_argument("--workers", type=_positive_int, default=None,
                   help="run the chunks on a local Dask cluster of K processes (127.0.0.1, no dashboard)")


def _sensitivity(args) -> None:
    from servelib import sensitivity as sa

    laws = ("paper", "min_jerk") if args.law == "all" else (args.law,)
    n = sa.study_settings()["default_n"] if args.n is None else args.n
    sa.check_n(args.method, n)
    dists = sa.load_distributions(args.mode, args.inputs)
    sa.check_memory(args.method, n, args.mode, laws, len(dists))
    client, cluster = sa.connect(args.scheduler, args.workers)
    try:
        res = sa.study(args.method, n, args.mode, laws, cache=args.cache or sa.default_cache(), client=client,
                       progress=sys.stderr.isatty(), uncertainty=args.inputs)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    sa.write_study(res, args.out)


def _one_line(text: str) -> str:
    lines = str(text).strip().splitlines()
    return lines[0] if lines else ""


def _os_error_line(exc: OSError) -> str:
    """``<path>: <cause>`` for an OSError (disk full, permission denied, I/O error, ...)."""
    cause = exc.strerror or _one_line(exc) or type(exc).__name__
    paths = [p for p in (exc.filename, getattr(exc, "filename2", None)) if p]
    return f"{' -> '.join(map(str, paths))}: {cause}" if paths else cause


def _check(args) -> int:
    from servelib import artifacts, check

    modes = MODES if args.mode == "all" else (args.mode,)
    report = check.check(modes, args.against)
    print("\n".join(check.table_lines(report, every=args.every)))
    print("\n".join(check.environment_lines(report)))
    folder = args.report
    if folder is None and artifacts.repo_root() is not None:
        folder = artifacts.repo_root() / "build" / "check"
    if folder is not None:
        md, _ = check.write_report(report, folder)
        print(f"(report: {md} and check.json)")
    print(report.summary())
    return 0 if report.ok else 1


def _squad(args, files: list) -> int:
    """``servelib serve a.toml b.toml ...`` / ``--squad players.csv``: 0 when every request designed,
    1 when some were refused (each a row with its reason in squad.csv)."""
    from servelib import squad

    jobs = squad.squad_jobs(files, args.squad, args)
    cmd = " ".join(["servelib serve", *files] + ([f"--squad {args.squad}"] if args.squad else []) + [f"--out {args.out}"])
    res = squad.design_squad(jobs, args.out, workers=args.workers, figures=args.figures, recording=args.recording,
                             pdf=args.pdf, cross_check=args.cross_check, command=cmd, progress=squad.main_progress)
    for r in res.rows:
        for w in r.get("warnings", []):
            sys.stderr.write(f"servelib: warning: {r['design']}: {w}\n")
        print(f"{r['design']}: " + (f"refused: {r['reason']}" if r["status"] == "refused" else r["summary"]))
    print(f"squad: {len(res.rows) - res.refused} of {len(res.rows)} designed, {res.refused} refused, in "
          f"{res.seconds:.1f} s -> {res.out}/squad.csv, squad.md, squad.png")
    return 1 if res.refused else 0


def _run(args) -> int | None:
    if args.command == "check":
        return _check(args)
    if args.command == "reproduce":
        from servelib import artifacts

        serves = SERVES if args.serve == "all" else (args.serve,)
        artifacts.reproduce(out=args.out, serves=serves, mode=args.mode, recordings=args.recordings, law=args.law,
                            ghost=not args.no_ghost, workers=args.workers)
    elif args.command == "model":
        from servelib import mjcf, urdf

        if args.mjcf is not None:
            mjcf.write_mjcf(args.mjcf, serve=args.serve, mode=args.mode, chain=args.chain)
        else:
            urdf.write_urdf(args.urdf, serve=args.serve, mode=args.mode, chain=args.chain)
    elif args.command == "serve":
        from servelib import serve

        files = list(args.request)
        if len(files) > 1 or args.squad is not None:
            return _squad(args, files)
        args.request = files[0] if files else None
        req = serve.ServeRequest.from_args(args)
        d = serve.design(req, args.out, figures=args.figures, recording=args.recording, pdf=args.pdf,
                         cross_check=args.cross_check)
        for w in d.warnings:
            sys.stderr.write(f"servelib: warning: {w}\n")
        print(serve.summary_line(d))
    elif args.command == "export":
        from servelib import opensim_export

        opensim_export.export_serve(args.dir, args.serve, args.mode)
    elif args.command == "sensitivity":
        _sensitivity(args)
    elif args.command == "site":
        from servelib import site

        site.build_site(args.out, cache=args.cache)


def main(argv: list[str] | None = None) -> int:
    from servelib import io  # standard library only: the handlers are in place before any heavy import

    debug = os.environ.get("SERVELIB_DEBUG", "") not in ("", "0")
    old_handlers = io.install_signal_handlers()
    err: BaseException | None = None
    try:
        args = build_parser().parse_args(argv)
        status = _run(args)
    except ServelibError as exc:
        err, msg, status = exc, _one_line(exc), 2
    except io.LockedError as exc:  # another run writes the same folder: its message names it
        err, msg, status = exc, exc.strerror, 2
    except OSError as exc:  # a folder that cannot be written, a full disk, an I/O error
        err, msg, status = exc, _os_error_line(exc), 2
    except KeyboardInterrupt as exc:
        err, msg, status = exc, "interrupted (SIGINT); nothing was published", 130
    except io.Interrupted as exc:
        name = signal.Signals(exc.signum).name
        err, msg, status = exc, f"interrupted ({name}); nothing was published", 128 + int(exc.signum)
    except SystemExit:
        raise
    except BaseException as exc:  # noqa: BLE001 - the last line of defence: no traceback for the user
        err, msg, status = exc, (f"internal error: {type(exc).__name__}: {_one_line(exc)} "
                                 "(SERVELIB_DEBUG=1 shows the traceback)"), 1
    else:
        return status or 0
    finally:
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
        io.forget_signals()
    if debug and err is not None:
        traceback.print_exception(err)
    sys.stderr.write(f"servelib: error: {msg}\n")
    return status


if __name__ == "__main__":
    raise SystemExit(main())
