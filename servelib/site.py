"""The replication as a static web site: ``servelib site --out DIR``.

One command builds it; a reader opens it with ``python -m http.server -d DIR 8000 --bind 127.0.0.1``
and needs nothing else (no Jupyter, no outside host). What the build does, in order:

1. **Artifacts.** ``servelib reproduce`` in both modes (:func:`servelib.artifacts.reproduce`) into the
   build cache, unless the cache already holds a set stamped with the current ``inputs_sha256``
   (:mod:`servelib.provenance`): the figures, Table 1, the claims ledgers, ``results.json`` and the
   Rerun recordings the site shows are the ones the current code and data make.
2. **Pages** (MyST Markdown, written into a staging source folder of the cache): the replication
   report (``paper/replication.md``, a Jinja2 template rendered by :func:`render_report` with the
   numbers of ``results.json`` and the ledger), each notebook of ``notebooks/`` (all ``*.ipynb``,
   picked up by name), both claims ledgers, Table 1, every figure of both modes with its
   provenance (mode and inputs digest read from the PNG itself, package versions from
   ``results.json``, size and SHA-256 from ``MANIFEST.json``), and one page per ``.rrd`` recording
   the build wrote, embedded in the Rerun web viewer.
3. **Sphinx + myst-nb** (``python -m sphinx -b html``) with ``nb_execution_mode = "cache"``: a
   notebook is executed only when jupyter-cache has no record of its code cells; the cache lives in
   ``<cache>/<inputs digest>/jupyter_cache``, so a change to code or data (which changes what the
   notebooks print) starts a fresh one. :attr:`SiteBuild.executed` counts the notebooks whose
   outputs the build added to that cache (new cache records). A notebook already executed
   elsewhere for the same code and data (``executed=``: a folder of executed notebooks stamped with
   the inputs digest, as the test suite's notebook run leaves them) enters the cache as it is, with
   its outputs, instead of being run a second time (:attr:`SiteBuild.supplied` counts these).
4. **Viewer and recordings.** The web viewer's files (``index.html``, ``re_viewer.js``,
   ``re_viewer_bg.wasm``) are taken from the installed rerun-sdk: its ``rerun`` binary serves
   them (``rerun --serve-web``, bound to 127.0.0.1, for the few seconds it takes to read them);
   they go to ``DIR/_static/rerun-viewer/`` with the outside fonts removed and a guard that answers
   requests to other hosts (the viewer's version check and usage analytics) locally, so the page
   never leaves the machine. The ``.rrd`` files go beside the pages, in ``DIR/recordings/``.

The default cache is ``<checkout>/build/site-cache`` (``build/`` is ignored by git).
"""

from __future__ import annotations

import dataclasses
import html
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import sys
import time
import urllib.parse
import urllib.request
import zlib
from importlib import metadata
from pathlib import Path

from servelib import ledger, resultset
from servelib.errors import InputError

ROOT = Path(__file__).resolve().parent.parent
MODES = ("paper", "physics")
#: The web viewer's files, as the ``rerun`` binary serves them.
VIEWER_FILES = ("index.html", "re_viewer.js", "re_viewer_bg.wasm", "favicon.ico")
VIEWER_DIR = "_static/rerun-viewer"
#: Answers the viewer's requests to other hosts locally (inserted before re_viewer.js).
_OFFLINE_GUARD = """<script>
      // This copy of the viewer is served with a static site and stays on its host: requests to
      // any other origin (the viewer's version check and usage analytics) are answered here with
      // an empty "204 No Content" and never leave the browser.
      (function () {
        const sameOrigin = (u) => new URL(u, location.href).origin === location.origin;
        const realFetch = window.fetch.bind(window);
        window.fetch = function (input, init) {
          const url = input instanceof Request ? input.url : String(input);
          if (!sameOrigin(url)) return Promise.resolve(new Response(null, { status: 204 }));
          return realFetch(input, init);
        };
        if (navigator.sendBeacon) {
          const realBeacon = navigator.sendBeacon.bind(navigator);
          navigator.sendBeacon = (url, data) => (sameOrigin(url) ? realBeacon(url, data) : true);
        }
      })();
    </script>
    """


@dataclasses.dataclass
class SiteBuild:
    """What :func:`build_site` did (times in s)."""

    out: Path
    executed: int
    notebooks: list[str]
    recordings: list[str]
    pages: list[str]
    timings: dict
    warnings: list[str]
    pdf: str
    supplied: int = 0


# --------------------------------------------------------------------------------------------
# The replication report: a Jinja2 template with numbers taken from results.json and the ledger
# --------------------------------------------------------------------------------------------
def lookup(data, key: str):
    """``data`` at the dotted ``key`` (``"serves.flat.T"``; list items by index: ``"q_final_deg.9"``)."""
    cur = data
    for part in key.split("."):
        if isinstance(cur, list):
            cur = cur[int(part)]
        elif isinstance(cur, dict) and part in cur:
            cur = cur[part]
        else:
            raise InputError(f"report placeholder {key!r}: no {part!r} in the results")
    return cur


def format_value(value, spec: str = ".3f", scale: float = 1.0) -> str:
    """``value`` (number, bool, str or list of numbers) as the report prints it."""
    if isinstance(value, bool) or isinstance(value, str) or value is None:
        return {True: "yes", False: "no", None: "n/a"}.get(value, value) if not isinstance(value, str) else value
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(format_value(v, spec, scale) for v in value) + ")"
    if isinstance(value, int) and scale == 1.0:
        return format(value, spec)
    return format(float(value) * scale, spec)


def _span(key: str, value, spec: str, scale: float) -> str:
    """A number of the report, marked with where it comes from (checked by tests/test_site.py)."""
    text = format_value(value, spec, scale)
    attrs = f'class="num" data-key="{html.escape(key)}" data-value="{html.escape(json.dumps(value))}"'
    if scale != 1.0:
        attrs += f' data-scale="{scale!r}"'
    return f"<span {attrs}>{html.escape(text)}</span>"


def report_context(results: dict[str, dict], rows: dict[str, list]) -> dict:
    """The functions a report template calls.

    ``r(key, spec=".3f", scale=1)`` a number of paper-mode ``results.json``; ``p(...)`` the same
    in physics mode; ``claim(mode, id, spec, scale)`` the value a ledger row compared;
    ``status(mode, id)`` its status; ``count(mode, status)`` how many rows have it; ``total(mode)``
    the number of claims; ``package(name)`` a package version of the run. Every number comes out
    as ``<span class="num" data-key=... data-value=...>``.
    """
    by_id = {m: {row.id: row for row in rows[m]} for m in rows}

    def res(mode):
        return lambda key, spec=".3f", scale=1.0: _span(f"{mode}:{key}", lookup(results[mode], key), spec, scale)

    def claim(mode, cid, spec=".3f", scale=1.0):
        if cid not in by_id[mode]:
            raise InputError(f"report placeholder: no claim {cid!r} in the {mode}-mode ledger")
        return _span(f"ledger:{mode}:{cid}", by_id[mode][cid].value, spec, scale)

    def status(mode, cid):
        return by_id[mode][cid].status

    def count(mode, st):
        n = sum(1 for row in rows[mode] if row.status == st)
        return _span(f"count:{mode}:{st}", n, "d", 1.0)

    def total(mode):
        return _span(f"count:{mode}:*", len(rows[mode]), "d", 1.0)

    def package(name):
        return _span(f"paper:provenance.packages.{name}", lookup(results["paper"], f"provenance.packages.{name}"), "", 1.0)

    return {"r": res("paper"), "p": res("physics"), "claim": claim, "status": status, "count": count,
            "total": total, "package": package, "inputs": results["paper"]["provenance"]["inputs_sha256"]}


def render_report(template: str, results: dict[str, dict], rows: dict[str, list], extra: dict | None = None) -> str:
    """Render the report template (Jinja2, undefined names are errors) with :func:`report_context`."""
    import jinja2

    env = jinja2.Environment(undefined=jinja2.StrictUndefined, autoescape=False, keep_trailing_newline=True)
    try:
        return env.from_string(template).render(**report_context(results, rows), **(extra or {}))
    except jinja2.TemplateError as exc:
        raise InputError(f"paper/replication.md: {exc}") from exc


# --------------------------------------------------------------------------------------------
# Rerun web viewer
# --------------------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _end_group(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """End ``proc`` and every process of its group (it was started with ``start_new_session``)."""
    import signal

    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, grace)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(wait)
        except subprocess.TimeoutExpired:
            continue
        deadline = time.monotonic() + wait  # the leader is gone: wait for the rest of its group
        while time.monotonic() < deadline and _group_alive(proc.pid):
            time.sleep(0.05)
        if not _group_alive(proc.pid):
            break


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def fetch_web_viewer(dest: Path, timeout: float = 60.0) -> Path:
    """Copy the web viewer of the installed rerun-sdk into ``dest`` (kept there per version).

    The ``rerun`` binary embeds the viewer and serves it with ``--serve-web``; it is started on
    127.0.0.1 with free ports, its files are read, and it is stopped. ``index.html`` is patched:
    the outside font links go and :data:`_OFFLINE_GUARD` comes in.
    """
    dest = Path(dest)
    if all((dest / f).is_file() for f in VIEWER_FILES):
        return dest
    web, grpc = _free_port(), _free_port()
    env = {**os.environ, "BROWSER": "true"}
    cmd = [sys.executable, "-m", "rerun", "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
           "--port", str(grpc)]
    # `python -m rerun` runs the rerun binary as its child: the whole process group is ended below
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    tmp = dest.with_name(dest.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        deadline = time.monotonic() + timeout
        for name in VIEWER_FILES:
            while True:
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{web}/{name}", timeout=30) as resp:
                        (tmp / name).write_bytes(resp.read())
                    break
                except OSError:
                    if proc.poll() is not None or time.monotonic() > deadline:
                        raise InputError(f"the rerun web viewer could not be read from `{' '.join(cmd[1:4])}` "
                                         f"on 127.0.0.1:{web} within {timeout:.0f} s") from None
                    time.sleep(0.2)
    finally:
        _end_group(proc)
    index = (tmp / "index.html").read_text(encoding="utf-8")
    index = re.sub(r'\s*<link rel="preconnect"[^>]*>', "", index)
    index = re.sub(r'\s*<link[^>]*rel="apple-touch-icon"[^>]*>', "", index)  # no such file is served
    index = re.sub(r'\s*<link\s+href="https://fonts\.googleapis\.com[^>]*>', "", index, flags=re.S)
    index = re.sub(r'if \(window\.location\.hostname == "app\.rerun\.io"\) \{.*?\n\s*\}\n', "", index, flags=re.S)
    index = index.replace('<script src="re_viewer.js"></script>', _OFFLINE_GUARD + '<script src="re_viewer.js"></script>')
    if "realFetch" not in index:
        raise InputError("the rerun web viewer's index.html has an unexpected layout (no re_viewer.js script tag)")
    (tmp / "index.html").write_text(index, encoding="utf-8")
    shutil.rmtree(dest, ignore_errors=True)
    tmp.rename(dest)
    return dest


# --------------------------------------------------------------------------------------------
# Pages
# --------------------------------------------------------------------------------------------
def png_text(path: Path) -> dict:
    """The tEXt/iTXt chunks of a PNG (the provenance :func:`servelib.figures.style.save_figure` writes)."""
    raw = Path(path).read_bytes()
    out, pos = {}, 8
    while pos < len(raw):
        (n,), kind = struct.unpack(">I", raw[pos:pos + 4]), raw[pos + 4:pos + 8]
        body = raw[pos + 8:pos + 8 + n]
        if kind == b"tEXt":
            k, _, v = body.partition(b"\0")
            out[k.decode("latin-1")] = v.decode("latin-1")
        elif kind == b"iTXt":
            k, _, rest = body.partition(b"\0")
            comp, rest = rest[0], rest[2:]
            _, _, rest = rest.partition(b"\0")
            _, _, text = rest.partition(b"\0")
            out[k.decode("utf-8")] = (zlib.decompress(text) if comp else text).decode("utf-8")
        elif kind == b"zTXt":
            k, _, v = body.partition(b"\0")
            out[k.decode("latin-1")] = zlib.decompress(v[1:]).decode("latin-1")
        pos += 12 + n
    return out


def _title(nb: Path) -> str:
    try:
        cells = json.loads(nb.read_text(encoding="utf-8"))["cells"]
        for c in cells:
            if c["cell_type"] == "markdown":
                for line in "".join(c["source"]).splitlines():
                    if line.startswith("# "):
                        return line[2:].strip()
    except (OSError, ValueError, KeyError):
        pass
    return nb.stem


def _provenance_table(prov: dict) -> str:
    pk = prov.get("packages", {})  # the run's environment (ENVIRONMENT.json, joined by load_results)
    rows = [("mode", None), ("inputs_sha256", prov.get("inputs_sha256")), ("code_sha256", prov.get("code_sha256")),
            ("data", f"{prov.get('data', {}).get('source')} (sha256 {prov.get('data', {}).get('sha256')})"),
            ("python", prov.get("python")), ("command", prov.get("command"))]
    lines = ["| what | value |", "|---|---|"]
    lines += [f"| {k} | `{v}` |" for k, v in rows if v is not None]
    lines += [f"| {name} | `{ver}` |" for name, ver in pk.items()]
    return "\n".join(lines)


#: One caption per figure label (the figures page); a label not listed is captioned by its name.
FIGURE_CAPTIONS = {
    "BodyFigure1": "The paper's Figure 1: the 12-joint chain of Sec. 2 (torso, clavicle, arm, hand, racket) "
                   "with its joint axes θ1–θ12.",
    "flatServe3D": "Kinogram of the flat serve: the chain at evenly spaced moments of the swing up to impact, "
                   "with the racket-head path (body frame of Sec. 2, m).",
    "sliceServe3D": "Kinogram of the slice serve: the chain at evenly spaced moments of the swing up to impact, "
                    "with the racket-head path (body frame of Sec. 2, m).",
    "kickServe3D": "Kinogram of the kick serve: the chain at evenly spaced moments of the swing up to impact, "
                   "with the racket-head path (body frame of Sec. 2, m).",
    "Angle7To10": "Joint angles θ7–θ10 (distal-arm flexion and twist, wrist flexion and radial/ulnar deviation, "
                  "deg) against the normalised time s = t/T of the three serves (Sec. 4).",
    "torque7": "Generalised torque at θ7 (distal-arm flexion, N m) against s = t/T: total, inertial and "
               "gravitational parts (Sec. 5.2–5.3).",
    "torque8": "Generalised torque at θ8 (distal-arm twist, N m) against s = t/T: total, inertial and "
               "gravitational parts (Sec. 5.2–5.3).",
    "torque9": "Generalised torque at θ9 (wrist flexion, N m) against s = t/T: total, inertial and "
               "gravitational parts (Sec. 5.2–5.3).",
    "torque10": "Generalised torque at θ10 (wrist radial/ulnar deviation, N m) against s = t/T: total, "
                "inertial and gravitational parts (Sec. 5.2–5.3).",
    "TSweep": "The KKT solve of Sec. 4.3 against the swing duration T: residual, objective and effort (ours, "
              "not in the paper).",
    "ballFlight": "The serves' ball flights from impact to the bounce, paper and physics modes, with the court "
                  "and the net (ours).",
    "impactPostures": "The impact postures of the three serves, the chain at t = T (Table 1; ours).",
    "lawComparison": "The four trajectory laws side by side (ours): shoulder internal-rotation moment at maximal "
                     "external rotation against Elliott et al. 2003, peak trunk torque, and the largest joint "
                     "speed against Fleisig et al. 2003; each law named with its plausibility verdict.",
    "kinematicSequence": "The kinematic sequence (ours): each segment's angular speed against the time to "
                         "impact, one panel per law and serve, the peaks marked.",
}


def _inline(md: str) -> str:
    """One table cell of Markdown as HTML: escaped text, ``code`` and *emphasis*."""
    out = []
    for k, part in enumerate(re.split(r"(`[^`]*`)", md)):
        if k % 2:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
        else:
            out.append(re.sub(r"(?<![\w*])\*([^*]+)\*(?![\w*])", r"<em>\1</em>", html.escape(part)))
    return "".join(out)


def _cells(line: str) -> list[str]:
    r"""The cells of one Markdown table row (``\|`` is a literal bar)."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


def _tables(md: str):
    """``md`` as blocks: ``("text", lines)`` and ``("table", header, rows)``."""
    blocks, lines = [], md.splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and re.fullmatch(r"\|?(\s*:?-+:?\s*\|)+\s*:?-*:?\s*", lines[i + 1]):
            header, rows = _cells(lines[i]), []
            i += 2
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            blocks.append(("table", header, rows))
        else:
            if blocks and blocks[-1][0] == "text":
                blocks[-1][1].append(lines[i])
            else:
                blocks.append(("text", [lines[i]]))
            i += 1
    return blocks


def status_class(status: str) -> str:
    """CSS class of a claim status (``"holds by construction"`` -> ``status-holds-by-construction``)."""
    slug = re.sub(r"[^0-9a-z]+", "-", status.split(" (")[0].lower()).strip("-")
    known = {"-".join(re.sub(r"[^0-9a-z]+", " ", st.lower()).split()) for st in ledger.STATUSES}
    return f"status status-{slug}" if slug in known else f"status status-other status-{slug}"


def _pill(status: str) -> str:
    return f'<span class="{status_class(status)}">{html.escape(status.split(" (")[0])}</span>'


def _claim_row(head: list[str], cells: list[str]) -> str:
    row = dict(zip(head, cells))
    laws = [(h, row[h]) for h in head if h.startswith("under law")]
    summary = (f"<summary><code>{html.escape(row['id'].strip('`'))}</code> {_pill(row['status'])} "
               f"<span class=\"where\">{_inline(row.get('where', ''))}</span></summary>")
    items = [("published", row.get("published", "")), ("regenerated", row.get("regenerated", "")),
             ("threshold", row.get("threshold", "")), ("status", row["status"])]
    dl = "".join(f"<dt>{k}</dt><dd>{_inline(v)}</dd>" for k, v in items)
    if laws:
        pills = "".join(f"<span>{html.escape(h[len('under law '):].split(' (')[0])}: {_pill(v)}</span>"
                        for h, v in laws)
        dl += f'<dt>under each law</dt><dd class="law-statuses">{pills}</dd>'
    dl += f"<dt>reason</dt><dd>{_inline(row.get('reason', ''))}</dd>"
    return f'<details class="claim">{summary}<dl>{dl}</dl></details>'


def _input_row(head: list[str], cells: list[str]) -> str:
    row = dict(zip(head, cells))
    origin = row.get("origin", "")
    unit = "" if row.get("unit", "-") in ("-", "", "1") else " " + row["unit"]  # "1": dimensionless
    summary = (f"<summary>{_inline(row.get('key', ''))} = {_inline(row.get('value', ''))}{html.escape(unit)} "
               f'<span class="status status-other origin-{html.escape(origin)}">{html.escape(origin)}</span> '
               f"<span class=\"where\">data/{html.escape(row.get('file', ''))}.toml</span></summary>")
    return f'<details class="claim">{summary}<dl><dt>source</dt><dd>{_inline(row.get("source", ""))}</dd></dl></details>'


def _legend(rows: list[list[str]], head: list[str]) -> str:
    k = head.index("status")
    counts = {}
    for r in rows:
        st = r[k].split(" (")[0]
        counts[st] = counts.get(st, 0) + 1
    items = "".join(f"<li>{_pill(st)} {n}</li>" for st, n in sorted(counts.items(), key=lambda x: -x[1]))
    return f'<ul class="ledger-legend">{items}</ul>'


def ledger_page(claims_md: str, mode: str) -> str:
    """The claims ledger (``claims.md`` of a set) as a page a person reads: the text as written,
    each table row folded into one line (the claim's id, its status in colour and words, where the
    paper states it; opened: published, regenerated, threshold, the status under each trajectory
    law and the reason), each assumed or literature input the same way."""
    out = []
    for block in _tables(claims_md):
        if block[0] == "text":
            text = "\n".join(block[1])
            out.append(re.sub(r"(?m)\A# (.*)$", rf"# \1, {mode} mode", text, count=1) if not out else text)
            continue
        _, head, rows = block
        if head and head[0] == "id" and "status" in head:
            out.append(_legend(rows, head))
            out.append('<div class="ledger">' + "".join(_claim_row(head, r) for r in rows if len(r) == len(head))
                       + "</div>")
        elif head and head[:2] == ["file", "key"]:
            out.append('<div class="ledger">' + "".join(_input_row(head, r) for r in rows if len(r) == len(head))
                       + "</div>")
        else:
            out.append("\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                                 + ["| " + " | ".join(r) + " |" for r in rows]))
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def _provenance_details(meta: dict, entry: dict) -> str:
    """A figure's provenance, folded: mode, inputs digest, PNG digest and size, and the JSON the PNG
    carries (``Description``)."""
    rows = [("mode", meta.get("servelib:mode", "not stamped")),
            ("inputs_sha256", meta.get("servelib:inputs", "not stamped")),
            ("PNG sha256", entry.get("sha256", "not in the manifest")),
            ("PNG size", f"{entry['size']} bytes" if "size" in entry else "n/a")]
    table = "".join(f"<tr><th>{html.escape(k)}</th><td><code>{html.escape(str(v))}</code></td></tr>" for k, v in rows)
    desc = meta.get("Description")
    pre = ""
    if desc:
        try:
            desc = json.dumps(json.loads(desc), indent=1)
        except ValueError:
            pass
        pre = f"<p>Stamped in the PNG (<code>Description</code>):</p><pre>{html.escape(desc.strip())}</pre>"
    return (f'<details class="provenance"><summary>provenance</summary><table class="docutils">{table}</table>'
            f"{pre}</details>")


def _figures_page(mode: str, art: Path, src: Path) -> str:
    results = resultset.load_results(art)
    manifest = json.loads((art / "MANIFEST.json").read_text(encoding="utf-8"))
    fig_dst = src / "figures" / mode
    fig_dst.mkdir(parents=True, exist_ok=True)
    head = "paper mode" if mode == "paper" else "physics mode"
    out = [f"# Figures, {head}", "",
           f"Every figure `servelib reproduce --mode {mode}` wrote, as PNG with its vector PDF, each with a "
           "caption and, folded under it, its provenance: the mode and the inputs digest read from the PNG's own "
           "metadata, size and SHA-256 from the set's `MANIFEST.json`. The package versions are those of the "
           "run (the set's `ENVIRONMENT.json`), below.", "",
           "<details><summary>The run that made these figures</summary>", "", _provenance_table(results["provenance"]),
           "", "</details>", ""]
    for png in sorted((art / "figures").glob("*.png")):
        pdf = png.with_suffix(".pdf")
        _copy_if_changed(png, fig_dst / png.name)
        meta = png_text(png)
        entry = manifest.get("files", {}).get(f"figures/{png.name}", {})
        caption = FIGURE_CAPTIONS.get(png.stem, f"Figure {png.stem}.")
        out += [f"## {png.stem}", "", f"```{{figure}} figures/{mode}/{png.name}", f":alt: {png.stem} ({mode} mode)",
                f":name: fig-{mode}-{png.stem}", "", caption, "```", ""]
        if pdf.is_file():
            _copy_if_changed(pdf, fig_dst / pdf.name)
            out += [f"[{pdf.name} (vector)](figures/{mode}/{pdf.name})", ""]
        out += [_provenance_details(meta, entry), ""]
    return "\n".join(out)


#: The web viewer's options: WebGL (headless browsers and machines without WebGPU draw it too), no
#: welcome screen, nothing stored in the browser.
VIEWER_QUERY = "renderer=webgl&hide_welcome_screen&notebook=0&persist=0"


def viewer_url(rrd_url: str, depth: str = "../") -> str:
    """The web viewer's address (relative to a page ``depth`` below the site root) for ``rrd_url``
    (absolute, or relative to the viewer's ``index.html``), with :data:`VIEWER_QUERY`; the viewer
    opens the file in the layout stored in it."""
    return f"{depth}{VIEWER_DIR}/index.html?{VIEWER_QUERY}&url=" + urllib.parse.quote(rrd_url, safe="")


def impact_cursor(rrd: Path) -> tuple[str, int] | None:
    """Where the viewer's time cursor goes on opening the recording at ``rrd``: the timeline of the
    time panel of the layout stored in the file and the time on it of the impact markers (the
    entities ``.../events/impact``; the earliest when the serves differ), as an integer in the
    timeline's own unit (ns for durations and timestamps, the index for sequences). None when the
    file holds no layout with a timeline or no impact marker on it."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    timeline = None
    for bp in reader.blueprints():
        for chunk in reader.stream(store=bp).to_chunks():
            if chunk.entity_path == "/time_panel":
                batch = chunk.to_record_batch()
                if "TimePanelBlueprint:timeline" in batch.schema.names:
                    for v in batch.column("TimePanelBlueprint:timeline").to_pylist():
                        v = v[0] if isinstance(v, list) and v else v
                        timeline = v if isinstance(v, str) and v else timeline
    if timeline is None:
        return None
    times = []
    for store in reader.recordings():
        for chunk in reader.stream(store=store).to_chunks():
            if chunk.entity_path.endswith("/events/impact"):
                batch = chunk.to_record_batch()
                if timeline in batch.schema.names:
                    col = batch.column(timeline)
                    times += [v for v in col.cast(pa.int64()).to_pylist() if v is not None]
    return (timeline, min(times)) if times else None


#: Runs on each recording page: once the viewer in the frame before it holds the frame's
#: ``data-cursor-time`` on ``data-cursor-timeline`` and shows that timeline (the stored layout is in
#: force), puts the time cursor of the open recording there, the play state left as the stored
#: layout has it (paused), and checks a second later that it stayed (three tries). The viewer's
#: handle takes and answers encoded protocol buffers of Rerun's viewer-control interface
#: (``rerun.viewer_control.v1alpha1``); the few fields used are named where they are built or read.
#: Silent when the viewer never starts or answers something else.
_CURSOR_JS = """
  (function (frame) {
    const timeline = frame.dataset.cursorTimeline, at = frame.dataset.cursorTime;
    if (!timeline || at === undefined || typeof BigInt !== "function") return;
    const target = BigInt.asIntN(64, BigInt(at));
    const utf8 = new TextEncoder(), text = new TextDecoder();
    const varint = (n) => {
      n = BigInt.asUintN(64, BigInt(n));
      const out = [];
      while (n > 127n) { out.push(Number(n & 127n) | 128); n >>= 7n; }
      out.push(Number(n));
      return out;
    };
    const field = (num, bytes) => [...varint(num * 8 + 2), ...varint(bytes.length), ...bytes];
    const fields = (bytes) => {  // field number -> its values: BigInt (varint) or bytes
      const out = {};
      let i = 0;
      const next = () => {
        let v = 0n, shift = 0n, c;
        do {
          if (i >= bytes.length) throw new RangeError("truncated message");
          c = bytes[i++]; v |= BigInt(c & 127) << shift; shift += 7n;
        } while (c & 128);
        return v;
      };
      while (i < bytes.length) {
        const key = Number(next()), type = key & 7;
        let v;
        if (type === 0) v = next();
        else if (type === 2) { const n = Number(next()); v = bytes.subarray(i, i + n); i += n; }
        else if (type === 1 || type === 5) { const n = type === 1 ? 8 : 4; v = bytes.subarray(i, i + n); i += n; }
        else throw new RangeError("wire type " + type);
        (out[key >> 3] = out[key >> 3] || []).push(v);
      }
      return out;
    };
    const empty = new Uint8Array(0);
    const one = (m, f) => (m[f] || [])[0];
    const sub = (m, f) => fields(one(m, f) || empty);
    const str = (b) => (b ? text.decode(b) : "");
    // GetViewerStateResponse: 2 active recording, 3 recordings. ViewerRecording: 1 store id,
    // 2 timelines {1 timeline {1 name}, 3 time range {1 min, 2 max}}, 3 time cursor {1 timeline
    // {1 name}, 3 time {1 value}}. Null until the recording holds the target time and its time
    // cursor is on the layout's timeline (the stored layout is in force).
    const where = (handle) => {
      const state = fields(handle.viewer_state());
      const store = str(one(state, 2));
      const rec = (state[3] || []).map(fields).find((r) => str(one(r, 1)) === store);
      const line = rec && (rec[2] || []).map(fields).find((t) => str(one(sub(t, 1), 1)) === timeline);
      if (!line || !line[3]) return null;
      const range = sub(line, 3);
      if (target < BigInt.asIntN(64, one(range, 1) || 0n) || target > BigInt.asIntN(64, one(range, 2) || 0n)) return null;
      const cursor = sub(rec, 3);
      if (str(one(sub(cursor, 1), 1)) !== timeline) return null;
      return {store: store, at: cursor[3] ? BigInt.asIntN(64, one(sub(cursor, 3), 1) || 0n) : null};
    };
    let polls = 0, ready = 0, sent = 0, since = 0;
    const timer = setInterval(() => {
      if (++polls > 2400) return clearInterval(timer);  // ten minutes
      let handle = null;
      try { handle = frame.contentWindow && frame.contentWindow._handle; } catch (e) { return clearInterval(timer); }
      if (!handle || typeof handle.viewer_state !== "function" || typeof handle.viewer_control !== "function") return;
      try {
        if (typeof handle.has_panicked === "function" && handle.has_panicked()) return clearInterval(timer);
        const now = where(handle);
        ready = now ? ready + 1 : 0;
        if (ready < 2 || (sent && polls - since < 4)) return;
        // placed (and still there a second later): done; otherwise (re)place it, three times at most
        if (now.at === target && sent) return clearInterval(timer);
        if (sent >= 3) return clearInterval(timer);
        sent += 1;
        since = polls;
        // ViewerControlRequest 6 set_time_cursor: 1 store id, 3 time {1 value}. No timeline (2): the
        // active one is the layout's already, and naming it again would make the viewer switch to
        // it anew, which drops the layout's time selection while that is still coming in. No play
        // state (4): the layout's (paused) stays.
        const request = field(6, [...field(1, utf8.encode(now.store)), ...field(3, [...varint(8), ...varint(target)])]);
        Promise.resolve(handle.viewer_control(new Uint8Array(request))).catch(() => {});
      } catch (e) {
        clearInterval(timer);
      }
    }, 250);
  })(frame);"""


def _recording_page(rel: str, title: str, cursor: tuple[str, int] | None = None) -> str:
    """A page holding one recording in the web viewer, as wide as the window (the sidebar goes on
    these pages) and as tall as the window less the title; with ``cursor`` (:func:`impact_cursor`),
    the viewer's time cursor goes there once the file has loaded."""
    url = f"../recordings/{rel}"  # pages live in recordings-pages/, the files in recordings/
    if cursor is None:
        where, attrs, script = "drag the time cursor to 0 for impact, or press play", "", ""
    else:
        where = (f"the time cursor goes to impact (<code>{html.escape(cursor[0])}</code> = {cursor[1]}) once the file "
                 "has loaded; press play to run the serve")
        attrs = f' data-cursor-timeline="{html.escape(cursor[0])}" data-cursor-time="{int(cursor[1])}"'
        script = _CURSOR_JS
    return f"""# {title}

<p class="viewer-note">The Rerun recording <code>{html.escape(rel)}</code> of this build in the Rerun web viewer
({html.escape(_viewer_version())}, served with this site), in the layout stored in the file. Drag to orbit, scroll
to zoom; {where} (the time panel opens from the bottom bar).
<a class="viewer-full" href="{html.escape(viewer_url("../../recordings/" + rel))}">Open in a window of its own</a> ·
download <a href="{url}" download>{html.escape(rel)}</a> (open it with <code>rerun {html.escape(Path(rel).name)}</code>,
viewer 0.41 or newer) · <a href="../index.html">back to the contents</a></p>

<iframe class="rerun-viewer" data-rrd="{url}"{attrs} title="Rerun viewer: {html.escape(rel)}" allowfullscreen
  src="about:blank"></iframe>
<script>
  (function () {{
    const frame = document.currentScript.previousElementSibling;
    const rrd = new URL(frame.dataset.rrd, location.href).href;
    const src = "../{VIEWER_DIR}/index.html?{VIEWER_QUERY}&url=" + encodeURIComponent(rrd);
    document.querySelector("a.viewer-full").href = src;
    frame.src = src;{script}
  }})();
</script>
"""


def _viewer_version() -> str:
    try:
        return f"rerun-sdk {metadata.version('rerun-sdk')}"
    except metadata.PackageNotFoundError:
        return "rerun-sdk"


def _copy_if_changed(src: Path, dst: Path) -> None:
    if dst.is_file() and dst.stat().st_size == src.stat().st_size and dst.read_bytes() == src.read_bytes():
        return
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)


def _write_if_changed(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_file() and path.read_text(encoding="utf-8") == text:
        return
    path.write_text(text, encoding="utf-8")


#: MathJax 2 as Sphinx loads it, relative to ``_static/`` (:func:`bundle_mathjax` puts it there).
MATHJAX_PATH = "mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full"
#: The MathJax files a page can ask for (the SVG output, the accessibility extensions and the
#: translations other than English are never loaded by the configuration of :data:`CONF`).
_MATHJAX_SKIP = ("jax/output/SVG", "extensions/a11y", "localization")


def bundle_mathjax(dest: Path) -> Path:
    """Copy MathJax 2 from the installed PyPI package ``jupyter-server-mathjax`` (its ``static/``
    folder: MathJax.js, the TeX input, the HTML-CSS output with the STIX web fonts) into ``dest``.
    Raises :class:`InputError` when the package (the docs extra) is missing."""
    try:
        import jupyter_server_mathjax
    except ImportError as exc:
        raise InputError("the site renders formulas with MathJax from the package jupyter-server-mathjax "
                         "(the docs extra): pip install -e '.[docs]'") from exc
    static = Path(jupyter_server_mathjax.__file__).parent / "static"
    dest = Path(dest)
    for f in sorted(static.rglob("*")):
        rel = f.relative_to(static).as_posix()
        keep = not rel.startswith(_MATHJAX_SKIP) or rel.startswith("localization/en/")
        if f.is_file() and keep:
            _copy_if_changed(f, dest / rel)
    return dest


#: The site's own styles (alabaster's ``custom.css`` hook): pages that follow the window's width
#: down to a phone's, wide tables that scroll inside themselves, the claims ledger's rows and
#: status colours (Okabe-Ito hues, each status also named in words), and the recording pages,
#: whose viewer takes the whole width.
SITE_CSS = """/* servelib site: written by servelib.site */
div.document { width: auto; max-width: 1180px; }
div.footer { width: auto; max-width: 1180px; }
div.body { min-width: 0; max-width: none; }
div.body img, div.cell_output img { max-width: 100%; height: auto; }
div.body table.docutils, div.cell_output table { display: block; max-width: 100%; overflow-x: auto; }
div.body pre, div.cell_output pre { overflow-x: auto; max-width: 100%; }
div.highlight { max-width: 100%; }
div.body code, div.body code span.pre { overflow-wrap: anywhere; white-space: normal; }
div.body p, div.body li, div.body dd { overflow-wrap: break-word; }
mjx-container, .MathJax_Display { overflow-x: auto; overflow-y: hidden; max-width: 100%; }
@media screen and (max-width: 875px) {
  div.document { margin: 0; }
  div.body { padding: 0 12px; }
}
/* claims ledger */
.ledger-legend { display: flex; flex-wrap: wrap; gap: 6px 14px; margin: 0.6em 0 1em; padding: 0; list-style: none; }
details.claim { border-bottom: 1px solid #ddd; padding: 2px 0; }
details.claim > summary { cursor: pointer; display: flex; flex-wrap: wrap; align-items: baseline; gap: 4px 10px; list-style: none; }
details.claim > summary::-webkit-details-marker { display: none; }
details.claim > summary::before { content: "\\25B8"; color: #777; }
details.claim[open] > summary::before { content: "\\25BE"; }
details.claim > summary code { font-size: 0.85em; background: none; }
details.claim .where { color: #555; font-size: 0.85em; }
details.claim dl { display: grid; grid-template-columns: minmax(7em, max-content) 1fr; gap: 2px 12px; margin: 6px 0 8px 1.2em; font-size: 0.9em; }
details.claim dt { font-weight: bold; }
details.claim dd { margin: 0; min-width: 0; }
.status { display: inline-block; border-radius: 3px; padding: 0 6px; font-size: 0.82em; white-space: nowrap; border: 1px solid; }
.status-reproduced { background: #d5efe6; border-color: #009e73; color: #00513b; }
.status-holds-by-construction { background: #d9ebf7; border-color: #0072b2; color: #003a5c; }
.status-within-1 { background: #fdf3c9; border-color: #e69f00; color: #5c4000; }
.status-differs { background: #f9dfcd; border-color: #d55e00; color: #6b2f00; }
.status-not-reproducible, .status-other { background: #eee; border-color: #777; color: #333; }
.origin-literature { background: #d9ebf7; border-color: #56b4e9; color: #003a5c; }
.origin-assumption { background: #fbe3ef; border-color: #cc79a7; color: #5e1f43; }
.law-statuses { display: flex; flex-wrap: wrap; gap: 4px 8px; }
/* figures */
figure.servelib-figure { margin: 1em 0 2em; }
figure.servelib-figure figcaption { font-size: 0.92em; margin-top: 4px; }
details.provenance { font-size: 0.85em; margin-top: 4px; }
details.provenance pre { white-space: pre-wrap; overflow-wrap: anywhere; }
/* recording pages: the viewer as wide as the window, the sidebar gone */
div.document:has(iframe.rerun-viewer) { max-width: none; margin: 8px 10px 0; }
div.document:has(iframe.rerun-viewer) div.sphinxsidebar { display: none; }
div.document:has(iframe.rerun-viewer) div.bodywrapper { margin-left: 0; }
div.document:has(iframe.rerun-viewer) div.body { padding: 0 4px; }
div.document:has(iframe.rerun-viewer) h1 { font-size: 1.6em; margin: 0 0 4px; }
p.viewer-note { font-size: 0.88em; margin: 0 0 6px; }
iframe.rerun-viewer { display: block; width: 100%; height: calc(100vh - 120px); min-height: 420px; border: 1px solid #ccc; box-sizing: border-box; }
"""


CONF = '''# Sphinx configuration of the servelib site (written by servelib.site; do not edit here).
project = "servelib: a replication of Youn, Deterministic Reconstruction of Tennis Serve Mechanics"
author = "servelib developers"
extensions = ["myst_nb"]
myst_enable_extensions = ["dollarmath"]
nb_execution_mode = "cache"
nb_execution_cache_path = {cache!r}
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_excludepatterns = []
nb_merge_streams = True
# no ipywidgets JavaScript from a CDN (the inline Rerun viewer of notebook 00 is a widget; on the
# site the recordings have pages of their own in the web viewer served from this site)
nb_ipywidgets_js = {{}}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "notebooks/README*"]
html_theme = "alabaster"
html_theme_options = {{"nosidebar": False, "show_powered_by": False, "page_width": "1180px",
                      "sidebar_width": "220px"}}
html_sidebars = {{"**": ["globaltoc.html", "searchbox.html"]}}
html_extra_path = ["extra"]
# custom.css: alabaster's own hook (responsive widths, the ledger's and the viewer's styles)
html_static_path = ["static"]
html_favicon = "extra/favicon.ico"
html_last_updated_fmt = None
html_copy_source = False
html_show_sourcelink = False
# MathJax 2 served with the site (the files of the PyPI package jupyter-server-mathjax, copied to
# _static/mathjax/ by the build): no outside host; STIX web fonts, the only ones it ships
mathjax_path = {mathjax!r}
# (MathJax_Blank, its font-load probe, is a local() name: its default url('about:blank') is a request
# a browser refuses, logged as an error)
mathjax2_config = {{"HTML-CSS": {{"availableFonts": [], "preferredFont": None, "webFont": "STIX-Web",
                                  "imageFont": None, "styles": {{"@font-face": {{
                                      "font-family": "MathJax_Blank", "src": "local('MathJax_Blank')"}}}}}},
                    "showMathMenu": False, "messageStyle": "none"}}
myst_update_mathjax = False
suppress_warnings = ["myst.header", "mystnb.unknown_mime_type"]
'''

INDEX = """# servelib: a replication in the browser

A reproduction of S.-H. Youn, *Deterministic Reconstruction of Tennis Serve Mechanics: From
Aerodynamic Constraints to Internal Torques via Rigid-Body Dynamics* (Department of Physics,
Chonnam National University): the serve taken from the ball back to the body. Everything here was
regenerated by this build from the code and data whose digest is `{inputs}`.

```{{toctree}}
:maxdepth: 1
:caption: Report

replication
claims-paper
claims-physics
table1
```

```{{toctree}}
:maxdepth: 1
:caption: Notebooks

{notebooks}
```

```{{toctree}}
:maxdepth: 1
:caption: Figures and recordings

figures-paper
figures-physics
{recordings}
```

Raw results: <a href="data/paper/results.json">paper mode</a>, <a href="data/physics/results.json">physics mode</a>
(`results.json`, with the time series in <a href="data/paper/series.parquet">series.parquet</a> and
<a href="data/physics/series.parquet">physics</a>, and the environment that made each set in
<a href="data/paper/ENVIRONMENT.json">ENVIRONMENT.json</a>; schemas in the repository's `paper/README.md`); the recordings are also listed in
<a href="recordings/index.html">recordings/</a>.
"""


def _pdf(src: Path, work: Path, out: Path, env: dict, progress) -> str:
    """The report as PDF where a LaTeX toolchain is installed; otherwise the reason it is skipped."""
    engine = next((e for e in ("latexmk",) if shutil.which(e)), None)
    tex = next((e for e in ("xelatex", "pdflatex", "lualatex") if shutil.which(e)), None)
    if engine is None or tex is None:
        return "skipped: no LaTeX toolchain (latexmk with xelatex, pdflatex or lualatex) on PATH"
    latex = work / "latex"
    cmd = [sys.executable, "-m", "sphinx", "-M", "latexpdf", str(src), str(latex), "-q",
           "-d", str(work / "doctrees")]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    pdfs = sorted((latex / "latex").glob("*.pdf"))
    if proc.returncode != 0 or not pdfs:
        return f"failed: sphinx latexpdf exited {proc.returncode}: {proc.stderr.strip()[-300:]}"
    shutil.copyfile(pdfs[0], out / "replication.pdf")
    return "replication.pdf"


def _cache_records(path: Path) -> set:
    if not path.exists():
        return set()
    from jupyter_cache import get_cache

    return {(r.pk, r.hashkey) for r in get_cache(str(path)).list_cache_records()}


#: The notebook metadata key under which an executed notebook records the inputs digest it ran with.
EXECUTED_STAMP = "servelib"


def stamp_executed(nb, inputs_sha256: str):
    """``nb`` (an executed notebook, :mod:`nbformat` node) stamped with the inputs digest of the code
    and data it ran with, as :func:`build_site` accepts it in ``executed=``; returns ``nb``."""
    nb.metadata[EXECUTED_STAMP] = {"inputs_sha256": inputs_sha256}
    return nb


def _supply_executed(jcache: Path, src_dir: Path, executed: Path, inputs_sha256: str) -> list[str]:
    """Put the notebooks of ``executed`` (stamped with ``inputs_sha256``, the same code cells as the
    notebook of ``src_dir`` of that name, no error output) into the jupyter-cache ``jcache`` with
    their outputs, unless the cache already has them; returns the names taken."""
    import nbformat
    from jupyter_cache import get_cache
    from jupyter_cache.base import CacheBundleIn

    cache = get_cache(str(jcache))
    taken = []
    for path in sorted(src_dir.glob("*.ipynb")):
        done = Path(executed) / path.name
        if not done.is_file():
            continue
        ran = nbformat.read(done, as_version=4)
        if ran.metadata.get(EXECUTED_STAMP, {}).get("inputs_sha256") != inputs_sha256:
            continue
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        ran_code = [c for c in ran.cells if c.cell_type == "code"]
        if [c.source for c in code] != [c.source for c in ran_code]:
            continue
        if any(o.get("output_type") == "error" for c in ran_code for o in c.get("outputs", [])):
            continue
        try:
            cache.match_cache_notebook(nb)
            continue  # already in the cache
        except KeyError:
            pass
        for cell, result in zip(code, ran_code):  # the source's cells (metadata and all), the run's outputs
            cell.outputs = result.get("outputs", [])
            cell.execution_count = result.get("execution_count")
        cache.cache_notebook_bundle(CacheBundleIn(nb, str(path), data={"supplied": True}),
                                    check_validity=False, overwrite=True)
        taken.append(path.name)
    return taken


def build_site(out, *, cache=None, progress=None, strict: bool = False, executed=None) -> SiteBuild:
    """Build the site into ``out`` (see the module docstring). ``cache`` defaults to
    ``<checkout>/build/site-cache``; ``strict`` turns Sphinx warnings into errors. ``executed``, a
    folder of notebooks already executed for the current code and data (see
    :func:`stamp_executed`) or a callable returning one (called when the notebooks are needed, after
    the artifacts), supplies their outputs; any notebook it lacks is executed as usual."""
    from servelib import artifacts, ledger, provenance

    progress = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    t_all = time.perf_counter()
    timings = {}
    out = Path(out).resolve()
    cache = Path(cache).resolve() if cache else ROOT / "build" / "site-cache"
    if out == ROOT or ROOT in out.parents and out.relative_to(ROOT).parts[0] in ("paper", "notebooks", "data", "servelib"):
        raise InputError(f"--out must be a folder of its own, not {out}")
    prov = provenance.provenance("servelib site")
    key = prov["inputs_sha256"][:16]
    work = cache / key
    work.mkdir(parents=True, exist_ok=True)
    for other in cache.iterdir():  # caches of other code or data are stale
        if other.is_dir() and other.name != key and re.fullmatch(r"[0-9a-f]{16}", other.name):
            shutil.rmtree(other, ignore_errors=True)

    # 1. artifacts of both modes
    t0 = time.perf_counter()
    art = {m: work / "artifacts" / m for m in MODES}
    rec = work / "artifacts" / "recordings"
    for mode in MODES:
        stamp = art[mode] / "results.json"
        current = stamp.is_file() and json.loads(stamp.read_text(encoding="utf-8")).get(
            "provenance", {}).get("inputs_sha256") == prov["inputs_sha256"]
        if current:
            progress(f"[site] {mode}-mode artifacts: cached for inputs {key}")
        else:
            artifacts.reproduce(out=art[mode], mode=mode, recordings=rec / mode, progress=progress)
    timings["artifacts"] = time.perf_counter() - t0

    # 2. pages
    t0 = time.perf_counter()
    viewer = fetch_web_viewer(cache / f"rerun-viewer-{metadata.version('rerun-sdk')}")
    src = work / "src"
    (src / "extra").mkdir(parents=True, exist_ok=True)
    _copy_if_changed(viewer / "favicon.ico", src / "extra" / "favicon.ico")
    link = src / "notebooks"
    if not (link.is_symlink() and link.resolve() == (ROOT / "notebooks").resolve()):
        if link.is_symlink() or link.is_file():
            link.unlink()
        elif link.exists():
            shutil.rmtree(link)
        link.symlink_to(ROOT / "notebooks", target_is_directory=True)  # kernels run in <checkout>/notebooks
    notebooks = sorted(p.name for p in (ROOT / "notebooks").glob("*.ipynb"))
    results = {m: resultset.load_results(art[m]) for m in MODES}
    rows = {m: ledger.evaluate_claims(resultset.bounds_as_values(results[m])) for m in MODES}
    recordings = sorted(p.relative_to(rec).as_posix() for p in rec.rglob("*.rrd"))
    pages = ["index", "replication", "claims-paper", "claims-physics", "table1", "figures-paper", "figures-physics"]
    rec_pages = []
    for rel in recordings:
        name = "recordings-pages/" + rel[:-4].replace("/", "-")
        mode, stem = (rel.split("/")[0], Path(rel).stem) if "/" in rel else ("", Path(rel).stem)
        title = f"Recording {stem} ({mode} mode)" if mode else f"Recording {stem}"
        _write_if_changed(src / f"{name}.md", _recording_page(rel, title, impact_cursor(rec / rel)))
        rec_pages.append(name)
    pages += rec_pages + [f"notebooks/{n[:-6]}" for n in notebooks]
    table1 = (art["paper"] / "tables" / "table1.md").read_text(encoding="utf-8")
    template = (ROOT / "paper" / "replication.md").read_text(encoding="utf-8")
    report = render_report(template, results, rows, {"table1": table1})
    _write_if_changed(src / "replication.md", report)
    for mode in MODES:
        claims = (art[mode] / "claims.md").read_text(encoding="utf-8")
        _write_if_changed(src / f"claims-{mode}.md", ledger_page(claims, mode))
        _write_if_changed(src / f"figures-{mode}.md", _figures_page(mode, art[mode], src))
        for name in ("results.json", "series.parquet", "ENVIRONMENT.json", "MANIFEST.json"):
            _copy_if_changed(art[mode] / name, src / "extra" / "data" / mode / name)
    physics_table = (art["physics"] / "tables" / "table1.md").read_text(encoding="utf-8")
    _write_if_changed(src / "table1.md", "# Table 1: impact postures\n\n## Paper mode\n\n"
                      + re.sub(r"(?m)^# .*\n", "", table1) + "\n\n## Physics mode\n\n"
                      + re.sub(r"(?m)^# .*\n", "", physics_table))
    _write_if_changed(src / "static" / "custom.css", SITE_CSS)
    _write_if_changed(src / "index.md", INDEX.format(
        inputs=prov["inputs_sha256"], notebooks="\n".join(f"notebooks/{n[:-6]}" for n in notebooks),
        recordings="\n".join(rec_pages)))
    _write_if_changed(src / "conf.py", CONF.format(cache=str(work / "jupyter_cache"), mathjax=MATHJAX_PATH))
    timings["pages"] = time.perf_counter() - t0

    # 3. sphinx + myst-nb (notebooks from the execution cache)
    t0 = time.perf_counter()
    before = _cache_records(work / "jupyter_cache")
    supplied = []
    if executed is not None:
        folder = executed() if callable(executed) else executed
        if folder is not None:
            supplied = _supply_executed(work / "jupyter_cache", ROOT / "notebooks", Path(folder), prov["inputs_sha256"])
            progress(f"[site] {len(supplied)} notebook(s) executed elsewhere for these inputs: {', '.join(supplied) or '-'}")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}
    env.pop("SERVELIB_WRITE_ARTIFACTS", None)
    warn_file = work / "warnings.txt"
    html_dir = work / "html" / "site"  # myst-nb writes its jupyter_execute/ beside the output folder
    cmd = [sys.executable, "-m", "sphinx", "-b", "html", "-q", "-j", str(min(2, os.cpu_count() or 1)),
           "-w", str(warn_file), "-d", str(work / "doctrees"), str(src), str(html_dir)] + (
        ["-W", "--keep-going"] if strict else [])
    progress(f"[site] sphinx: {len(notebooks)} notebooks, {len(pages)} pages")
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    warnings = [w for w in warn_file.read_text(encoding="utf-8").splitlines() if w.strip()] if warn_file.exists() else []
    if proc.returncode != 0:
        raise InputError(f"the site build failed (sphinx exit {proc.returncode}): "
                         + (warnings[-1] if warnings else proc.stdout.strip()[-500:]))
    executed = len(_cache_records(work / "jupyter_cache") - before)
    shutil.copytree(html_dir, out, dirs_exist_ok=True)
    timings["sphinx"] = time.perf_counter() - t0

    # 4. viewer and recordings beside the pages
    t0 = time.perf_counter()
    for f in VIEWER_FILES:
        _copy_if_changed(viewer / f, out / VIEWER_DIR / f)
    bundle_mathjax(out / "_static" / "mathjax")
    shutil.rmtree(out / "recordings", ignore_errors=True)
    for rel in recordings:
        _copy_if_changed(rec / rel, out / "recordings" / rel)
    listing = "".join(f'<li><a href="{html.escape(r)}">{html.escape(r)}</a></li>' for r in recordings)
    (out / "recordings" / "index.html").write_text(
        f"<!doctype html><meta charset='utf-8'><title>Recordings</title><h1>Recordings</h1><ul>{listing}</ul>"
        "<p><a href='../index.html'>back to the site</a></p>", encoding="utf-8")
    timings["viewer_and_recordings"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    pdf = _pdf(src, work, out, env, progress)
    timings["pdf"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    build = SiteBuild(out=out, executed=executed, notebooks=notebooks, recordings=recordings, pages=pages,
                      timings=timings, warnings=warnings, pdf=pdf, supplied=len(supplied))
    (out / "_build.json").write_text(json.dumps({**dataclasses.asdict(build), "out": str(out),
                                                  "inputs_sha256": prov["inputs_sha256"]}, indent=1), encoding="utf-8")
    progress(f"[site] {out}: {len(pages)} pages, {len(recordings)} recordings, {executed} notebook(s) executed "
             f"({len(notebooks) - executed} from the cache), PDF {pdf}; {timings['total']:.1f} s "
             f"(artifacts {timings['artifacts']:.1f}, sphinx {timings['sphinx']:.1f})")
    for w in warnings:
        progress(f"[site] warning: {w}")
    return build
