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
   notebooks print) starts a fresh one. :attr:`SiteBuild.executed` counts the executions (new
   cache records).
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
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            stdin=subprocess.DEVNULL)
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
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    index = (tmp / "index.html").read_text(encoding="utf-8")
    index = re.sub(r'\s*<link rel="preconnect"[^>]*>', "", index)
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


def _figures_page(mode: str, art: Path, src: Path) -> str:
    results = resultset.load_results(art)
    manifest = json.loads((art / "MANIFEST.json").read_text(encoding="utf-8"))
    fig_dst = src / "figures" / mode
    fig_dst.mkdir(parents=True, exist_ok=True)
    head = "paper mode" if mode == "paper" else "physics mode"
    out = [f"# Figures, {head}", "",
           f"Every figure `servelib reproduce --mode {mode}` wrote, as PNG with its vector PDF. The mode and the "
           "inputs digest are read from each PNG's own metadata; the package versions are those of the run "
           "(the set's `ENVIRONMENT.json`); size and SHA-256 from the set's `MANIFEST.json`.", "",
           "## The run", "", _provenance_table(results["provenance"]), ""]
    for png in sorted((art / "figures").glob("*.png")):
        pdf = png.with_suffix(".pdf")
        _copy_if_changed(png, fig_dst / png.name)
        meta = png_text(png)
        entry = manifest.get("files", {}).get(f"figures/{png.name}", {})
        out += [f"## {png.stem}", "", f"![{png.stem} ({mode} mode)](figures/{mode}/{png.name})", ""]
        if pdf.is_file():
            _copy_if_changed(pdf, fig_dst / pdf.name)
            out += [f"[{pdf.name} (vector)](figures/{mode}/{pdf.name})", ""]
        out += ["| provenance | value |", "|---|---|",
                f"| mode | `{meta.get('servelib:mode', 'not stamped')}` |",
                f"| inputs_sha256 | `{meta.get('servelib:inputs', 'not stamped')}` |",
                f"| PNG sha256 | `{entry.get('sha256', 'not in the manifest')}` |",
                f"| PNG size | {entry.get('size', 'n/a')} bytes |", ""]
        desc = meta.get("Description")
        if desc:
            try:
                desc = json.dumps(json.loads(desc), indent=1)
            except ValueError:
                pass
            out += ["Provenance stamped in the PNG (`Description`):", "", "```text", desc.strip(), "```", ""]
    return "\n".join(out)


def _recording_page(rel: str, title: str) -> str:
    url = f"../recordings/{rel}"  # pages live in recordings-pages/, the files in recordings/
    depth = "../"
    return f"""# {title}

The Rerun recording `{rel}` of this build, in the Rerun web viewer ({html.escape(_viewer_version())}, served
with this site). Drag to orbit, scroll to zoom, press play in the time panel. Download:
<a href="{url}" download>{html.escape(rel)}</a> (open it with `rerun {html.escape(Path(rel).name)}`, viewer 0.41 or newer).

<iframe class="rerun-viewer" data-rrd="{url}" title="Rerun viewer: {html.escape(rel)}"
  style="width:100%;height:720px;border:1px solid #ccc" src="about:blank"></iframe>
<script>
  (function () {{
    const frame = document.currentScript.previousElementSibling;
    const rrd = new URL(frame.dataset.rrd, location.href).href;
    frame.src = "{depth}{VIEWER_DIR}/index.html?renderer=webgl&hide_welcome_screen&notebook=0&persist=0&url="
      + encodeURIComponent(rrd);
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
html_theme_options = {{"nosidebar": False, "show_powered_by": False, "page_width": "1180px"}}
html_sidebars = {{"**": ["globaltoc.html", "searchbox.html"]}}
html_extra_path = ["extra"]
html_static_path = []
html_favicon = "extra/favicon.ico"
html_last_updated_fmt = None
html_copy_source = False
html_show_sourcelink = False
mathjax_path = {mathjax!r}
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


def build_site(out, *, cache=None, progress=None, strict: bool = False) -> SiteBuild:
    """Build the site into ``out`` (see the module docstring). ``cache`` defaults to
    ``<checkout>/build/site-cache``; ``strict`` turns Sphinx warnings into errors."""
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
        _write_if_changed(src / f"{name}.md", _recording_page(rel, f"Recording {stem} ({mode} mode)" if mode else f"Recording {stem}"))
        rec_pages.append(name)
    pages += rec_pages + [f"notebooks/{n[:-6]}" for n in notebooks]
    table1 = (art["paper"] / "tables" / "table1.md").read_text(encoding="utf-8")
    template = (ROOT / "paper" / "replication.md").read_text(encoding="utf-8")
    report = render_report(template, results, rows, {"table1": table1})
    _write_if_changed(src / "replication.md", report)
    for mode in MODES:
        claims = (art[mode] / "claims.md").read_text(encoding="utf-8")
        _write_if_changed(src / f"claims-{mode}.md", re.sub(r"(?m)\A# (.*)$", rf"# \1, {mode} mode", claims, count=1))
        _write_if_changed(src / f"figures-{mode}.md", _figures_page(mode, art[mode], src))
        for name in ("results.json", "series.parquet", "ENVIRONMENT.json", "MANIFEST.json"):
            _copy_if_changed(art[mode] / name, src / "extra" / "data" / mode / name)
    physics_table = (art["physics"] / "tables" / "table1.md").read_text(encoding="utf-8")
    _write_if_changed(src / "table1.md", "# Table 1: impact postures\n\n## Paper mode\n\n"
                      + re.sub(r"(?m)^# .*\n", "", table1) + "\n\n## Physics mode\n\n"
                      + re.sub(r"(?m)^# .*\n", "", physics_table))
    _write_if_changed(src / "index.md", INDEX.format(
        inputs=prov["inputs_sha256"], notebooks="\n".join(f"notebooks/{n[:-6]}" for n in notebooks),
        recordings="\n".join(rec_pages)))
    _write_if_changed(src / "conf.py", CONF.format(cache=str(work / "jupyter_cache"), mathjax="no-mathjax.js"))
    timings["pages"] = time.perf_counter() - t0

    # 3. sphinx + myst-nb (notebooks from the execution cache)
    t0 = time.perf_counter()
    before = _cache_records(work / "jupyter_cache")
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
    # MathJax is not loaded from an outside host: formulas of the notebooks stay as TeX source
    (out / "_static" / "no-mathjax.js").write_text("/* formulas stay as TeX source */\n", encoding="utf-8")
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
                      timings=timings, warnings=warnings, pdf=pdf)
    (out / "_build.json").write_text(json.dumps({**dataclasses.asdict(build), "out": str(out),
                                                  "inputs_sha256": prov["inputs_sha256"]}, indent=1), encoding="utf-8")
    progress(f"[site] {out}: {len(pages)} pages, {len(recordings)} recordings, {executed} notebook(s) executed "
             f"({len(notebooks) - executed} from the cache), PDF {pdf}; {timings['total']:.1f} s "
             f"(artifacts {timings['artifacts']:.1f}, sphinx {timings['sphinx']:.1f})")
    for w in warnings:
        progress(f"[site] warning: {w}")
    return build
