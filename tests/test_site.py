"""The static site (``servelib site``), tested the way a reader meets it: in a browser.

One session fixture builds the site twice into two folders with one build cache: the first build
fills its cold cache with every notebook (run alone, it executes them: about 2 min on the 2-core
machine, most of it the notebooks and the two ``servelib reproduce`` runs; in the full suite it
takes the outputs of the notebooks nbmake executed in the same session, see tests/conftest.py, so
that each notebook runs once); the second, with nothing changed, must execute none. The second
build is then served on 127.0.0.1 and every page is loaded in headless Chromium (Debian's
``chromium``, driven over the DevTools protocol; networking limited to loopback by a host-resolver
rule): no console error, every image loaded, every local link answering, and the Rerun web
viewer showing a non-blank frame of each recording. Skips, saying why, where the docs extra
(Sphinx, myst-nb) or Chromium is missing.
"""

from __future__ import annotations

import base64
import functools
import html.parser
import http.server
import io
import json
import os
import re
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("sphinx", reason="the site needs the docs extra: pip install -e '.[docs]'")
pytest.importorskip("myst_nb", reason="the site needs the docs extra: pip install -e '.[docs]'")

from servelib import ledger  # noqa: E402
from servelib.site import build_site, format_value  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "chromium-headless-shell")
                 if shutil.which(n)), None)
#: A recording counts as shown when the viewer's canvas has this many distinct colours.
MIN_COLOURS = 64
VIEWER_TIMEOUT = 60.0  # s; the goal is 20 s per recording (reported, not asserted: no timed assertions)
#: The whole file decoded (the time cursor is placed then); a loaded 2-core machine takes about 2 min.
LOAD_TIMEOUT = 240.0  # s


@pytest.fixture(scope="session")
def site(tmp_path_factory, executed_notebooks):
    """Two builds, one cache: returns (first, second) :class:`servelib.site.SiteBuild`. The first
    takes the outputs of the notebooks nbmake executed in this session (tests/conftest.py), where it
    ran them, and executes the others."""
    base = tmp_path_factory.mktemp("site")
    lines = []
    first = build_site(base / "out1", cache=base / "cache", progress=lines.append, executed=executed_notebooks)
    second = build_site(base / "out2", cache=base / "cache", progress=lines.append)
    print(f"\n[site] cold build {first.timings['total']:.1f} s ({first.executed} notebooks into its cache, "
          f"{first.supplied} of them from this session's nbmake run), "
          f"cached build {second.timings['total']:.1f} s ({second.executed} executed)")
    return first, second


def test_every_notebook_and_recording_has_a_page(site):
    first, second = site
    notebooks = sorted(p.name for p in (ROOT / "notebooks").glob("*.ipynb"))
    assert first.notebooks == notebooks
    for nb in notebooks:
        assert (second.out / "notebooks" / (nb[:-6] + ".html")).is_file(), nb
    assert first.executed == len(notebooks), "a cold cache executes every notebook once"
    assert sorted(p.name for p in first.out.parent.iterdir()) == ["cache", "out1", "out2"], \
        "the build writes nothing beside its output and cache folders"
    rrd = sorted(p.relative_to(second.out / "recordings").as_posix()
                 for p in (second.out / "recordings").rglob("*.rrd"))
    assert rrd == second.recordings and len(rrd) >= 2
    for rel in rrd:
        assert (second.out / "recordings-pages" / (rel[:-4].replace("/", "-") + ".html")).is_file(), rel
    for page in ("replication", "claims-paper", "claims-physics", "table1", "figures-paper", "figures-physics"):
        assert (second.out / f"{page}.html").is_file()


def test_second_build_executes_no_notebook(site):
    _, second = site
    assert second.executed == 0
    assert second.timings["artifacts"] < second.timings["total"]  # the artifacts came from the cache
    assert all("cross-reference" not in w for w in second.warnings), second.warnings


# --------------------------------------------------------------------------------------------
# The report's numbers against results.json and the ledger
# --------------------------------------------------------------------------------------------
class _Spans(html.parser.HTMLParser):
    """The report's body text and its number spans (``<span class="num" data-key=...>``)."""

    def __init__(self):
        super().__init__()
        self.spans, self.text, self._stack, self._in_body, self._skip = [], [], [], False, 0
        self._span = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        cls = a.get("class", "") or ""
        if tag == "div" and "body" in cls.split():
            self._in_body = True
        if tag == "div" and ("artifact" in cls.split() or "highlight" in cls.split()):
            self._skip += 1
            self._stack.append("skip")
            return
        if tag == "span" and "num" in cls.split():
            self._span = {"key": a["data-key"], "value": json.loads(a["data-value"]),
                          "scale": float(a.get("data-scale", 1.0)), "text": ""}
            self._stack.append("num")
            return
        if tag in ("img", "br", "meta", "link", "input", "hr"):
            return
        self._stack.append(tag)

    def handle_endtag(self, tag):
        if tag in ("img", "br", "meta", "link", "input", "hr") or not self._stack:
            return
        top = self._stack.pop()
        if top == "skip":
            self._skip -= 1
        elif top == "num":
            self.spans.append(self._span)
            self._span = None

    def handle_data(self, data):
        if self._span is not None:
            self._span["text"] += data
        elif self._in_body and not self._skip:
            self.text.append(data)


def _resolve(key: str, results: dict, rows: dict):
    kind, _, rest = key.partition(":")
    if kind in ("paper", "physics"):
        cur = results[kind]
        for part in rest.split("."):
            cur = cur[int(part)] if isinstance(cur, list) else cur[part]
        return cur
    if kind == "ledger":
        mode, _, cid = rest.partition(":")
        return {r.id: r.value for r in rows[mode]}[cid]
    if kind == "count":
        mode, _, status = rest.partition(":")
        return len(rows[mode]) if status == "*" else sum(r.status == status for r in rows[mode])
    raise AssertionError(f"unknown number source {key!r}")


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)]


def _agrees(shown: str, value, scale: float) -> bool:
    """The printed text is ``value`` (times ``scale``) rounded to the printed digits."""
    if isinstance(value, bool) or isinstance(value, str):
        return shown == format_value(value)
    want = _numbers(json.dumps(value)) if isinstance(value, list) else [float(value)]
    got = _numbers(shown)
    if len(got) != len(want):
        return False
    for g, w, tok in zip(got, want, re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", shown)):
        mant, _, exp = tok.lower().partition("e")
        decimals = len(mant.partition(".")[2])
        half = 0.5 * 10 ** (-decimals) * (10 ** int(exp) if exp else 1)
        if not abs(g - w * scale) <= half * (1 + 1e-9) + 1e-300:
            return False
    return True


def test_report_numbers_equal_results_and_ledger(site):
    _, second = site
    from servelib import resultset

    # the published data: results.json with its series.parquet, as a reader of the site gets them
    results = {m: resultset.load_results(second.out / "data" / m) for m in ("paper", "physics")}
    rows = {m: ledger.evaluate_claims(resultset.bounds_as_values(results[m])) for m in results}
    parser = _Spans()
    parser.feed((second.out / "replication.html").read_text(encoding="utf-8"))
    assert len(parser.spans) >= 40, "the report draws its numbers from the results"
    bad = [(s["key"], s["text"], _resolve(s["key"], results, rows)) for s in parser.spans
           if not _agrees(s["text"], _resolve(s["key"], results, rows), s["scale"])]
    assert not bad, bad
    # no decimal number typed by hand: outside the spans only section numbers ("Sec. 4.3") remain
    prose = re.sub(r"(Secs?\.|Section|Eqs?\.)\s*[\d.\-, ]+", " ", " ".join(parser.text))
    typed = re.findall(r"\d+\.\d+", prose)
    assert not typed, f"decimal numbers outside placeholders: {typed}"


def test_executed_notebooks_enter_the_cache_with_their_outputs(tmp_path):
    """A notebook executed elsewhere (stamped with the current inputs, the same code cells, no error)
    is taken into the jupyter-cache with its outputs and then matches the source notebook; a stale
    stamp, changed code or an error output is left for the build to execute."""
    import nbformat
    from jupyter_cache import get_cache

    from servelib.site import _supply_executed, stamp_executed

    src, ran = tmp_path / "src", tmp_path / "ran"
    src.mkdir(), ran.mkdir()

    def notebook(code):
        nb = nbformat.v4.new_notebook()
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
        nb.cells = [nbformat.v4.new_markdown_cell("# t"), nbformat.v4.new_code_cell(code)]
        return nb

    for name in ("good", "stale", "changed", "error", "missing"):
        nbformat.write(notebook(f"print({name!r})"), src / f"{name}.ipynb")
    for name, code, stamp, output in (
            ("good", "print('good')", "abc", nbformat.v4.new_output("stream", name="stdout", text="good\n")),
            ("stale", "print('stale')", "old", nbformat.v4.new_output("stream", name="stdout", text="stale\n")),
            ("changed", "print('other')", "abc", nbformat.v4.new_output("stream", name="stdout", text="other\n")),
            ("error", "print('error')", "abc", nbformat.v4.new_output("error", ename="E", evalue="x", traceback=[]))):
        nb = notebook(code)
        nb.cells[1].outputs, nb.cells[1].execution_count = [output], 1
        nb.cells[1].metadata["execution"] = {"iopub.status.idle": "2026-01-01T00:00:00Z"}  # as nbclient records
        nbformat.write(stamp_executed(nb, "abc"), ran / f"{name}.ipynb")
        if stamp != "abc":
            nb.metadata["servelib"]["inputs_sha256"] = stamp
            nbformat.write(nb, ran / f"{name}.ipynb")
    jcache = tmp_path / "jupyter_cache"
    assert _supply_executed(jcache, src, ran, "abc") == ["good.ipynb"]
    cache = get_cache(str(jcache))
    _, merged = cache.merge_match_into_notebook(nbformat.read(src / "good.ipynb", as_version=4))
    assert merged.cells[1].outputs[0]["text"] == "good\n" and merged.cells[1].execution_count == 1
    for name in ("stale", "changed", "error", "missing"):
        with pytest.raises(KeyError):
            cache.match_cache_notebook(nbformat.read(src / f"{name}.ipynb", as_version=4))
    assert _supply_executed(jcache, src, ran, "abc") == [], "a notebook already in the cache is not taken again"


def test_report_placeholders_fail_loudly():
    from servelib.errors import InputError
    from servelib.site import render_report

    results = {"paper": {"serves": {"flat": {"T": 0.35}}, "provenance": {"packages": {}, "inputs_sha256": "x"}},
               "physics": {"serves": {}}}
    text = render_report("{{ r('serves.flat.T', '.2f') }}", results, {"paper": [], "physics": []})
    assert ">0.35<" in text and 'data-key="paper:serves.flat.T"' in text
    with pytest.raises(InputError, match="serves.kick.T"):
        render_report("{{ r('serves.kick.T') }}", results, {"paper": [], "physics": []})
    with pytest.raises(InputError, match="undefined"):
        render_report("{{ nothing }}", results, {"paper": [], "physics": []})


# --------------------------------------------------------------------------------------------
# Pieces of the site, without a build
# --------------------------------------------------------------------------------------------
def test_ledger_page_folds_every_claim_and_input_into_one_row():
    """paper/claims.md as the ledger page: one folded row per claim and per assumed input, each
    claim's status as a coloured pill of its own name, the reason inside the fold; the text kept."""
    from servelib.site import ledger_page, status_class

    md = (ROOT / "paper" / "claims.md").read_text(encoding="utf-8")
    rows, body = [], False
    for ln in md.splitlines():   # the body rows of every table: the lines after a |---| line
        body = ln.startswith("|") and (body or ln.startswith("|---"))
        if body and not ln.startswith("|---"):
            rows.append(ln)
    claims = [ln for ln in md.splitlines() if ln.startswith("| `")]
    page = ledger_page(md, "paper")
    assert page.startswith("# Claims ledger, paper mode")
    assert page.count('<details class="claim">') == len(rows) > len(claims) >= 100
    assert "| id |" not in page and "|---|" not in page
    for ln in claims[:20]:
        cid = ln.split("`")[1]
        status = [c.strip() for c in ln.strip("|").split("|")][5].split(" (")[0]
        row = page[page.index(f"<summary><code>{cid}</code>"):]
        row = row[:row.index("</details>")]
        assert f'<span class="{status_class(status)}">{status}</span>' in row.split("</summary>")[0], cid
        assert "<dt>reason</dt>" in row.split("</summary>")[1]
    assert status_class("holds by construction (x)") == "status status-holds-by-construction"
    assert status_class("something else") == "status status-other status-something-else"


def test_mathjax_bundle_has_what_the_pages_load(tmp_path):
    """The MathJax copied from the PyPI package holds the script and configuration the pages load
    (:data:`servelib.site.MATHJAX_PATH`), the TeX input and HTML-CSS output, and the STIX web fonts."""
    from servelib.site import MATHJAX_PATH, bundle_mathjax

    dest = bundle_mathjax(tmp_path / "mathjax")
    script, _, query = MATHJAX_PATH.partition("?")
    assert (dest.parent / script).is_file()
    assert (dest / "config" / (query.split("=")[1] + ".js")).is_file()
    assert (dest / "jax" / "input" / "TeX" / "config.js").is_file()
    assert list((dest / "fonts" / "HTML-CSS" / "STIX-Web").rglob("*.woff"))
    assert not (dest / "localization" / "de").exists() and (dest / "localization" / "en").is_dir()


def _processes_with(arg: str) -> list:
    out = []
    for proc in Path("/proc").iterdir():
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if arg.encode() in cmd:
            out.append((proc.name, b" ".join(cmd)[:120]))
    return out


def test_fetching_the_viewer_leaves_no_process(tmp_path, monkeypatch):
    """The viewer is read from ``rerun --serve-web``: the Python wrapper and the rerun binary it
    starts are both gone afterwards (no process listens on the ports it was given)."""
    from servelib import site

    if not Path("/proc").is_dir():
        pytest.skip("no /proc to look for processes")
    ports = iter([site._free_port(), site._free_port()])
    chosen = []
    monkeypatch.setattr(site, "_free_port", lambda: chosen.append(next(ports)) or chosen[-1])
    dest = site.fetch_web_viewer(tmp_path / "viewer")
    assert all((dest / f).is_file() for f in site.VIEWER_FILES)
    index = (dest / "index.html").read_text(encoding="utf-8")
    assert "apple-touch-icon" not in index and "fonts.googleapis" not in index and "realFetch" in index
    time.sleep(0.5)
    assert len(chosen) == 2 and not [p for port in chosen for p in _processes_with(str(port))]


# --------------------------------------------------------------------------------------------
# The browser
# --------------------------------------------------------------------------------------------
class _Quiet(http.server.SimpleHTTPRequestHandler):
    extensions_map = {**http.server.SimpleHTTPRequestHandler.extensions_map, ".wasm": "application/wasm",
                      ".js": "text/javascript", ".rrd": "application/octet-stream"}

    def log_message(self, *args):
        pass


@pytest.fixture(scope="session")
def served(site):
    _, second = site
    handler = functools.partial(_Quiet, directory=str(second.out))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/", second
    server.shutdown()
    server.server_close()


#: Runs first in every frame: keeps console errors, uncaught exceptions and rejections in window.__errors.
_ERROR_TRAP = """
window.__errors = [];
(function () {
  const keep = (kind, args) => window.__errors.push(kind + ": " + args.map(String).join(" ").slice(0, 300));
  const error = console.error, assert = console.assert;
  console.error = function (...a) { keep("console.error", a); return error.apply(this, a); };
  console.assert = function (c, ...a) { if (!c) keep("console.assert", a); return assert.call(this, c, ...a); };
  window.addEventListener("error", (e) => keep("uncaught", [e.message, e.filename || ""]));
  window.addEventListener("unhandledrejection", (e) => keep("unhandled rejection", [e.reason]));
})();
"""


class Chromium:
    """Headless Chromium over the DevTools protocol (websocket-client), loopback only."""

    def __init__(self, exe: str):
        import websocket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.profile = tempfile.mkdtemp(prefix="servelib-chromium-")
        args = [exe, "--headless=new", f"--remote-debugging-port={port}", "--remote-debugging-address=127.0.0.1",
                f"--user-data-dir={self.profile}", "--no-first-run", "--no-default-browser-check", "--no-sandbox",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--disable-default-apps", "--disable-extensions",
                "--no-pings", "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
                "--window-size=1280,1000", "about:blank"]
        self.proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    pages = [t for t in json.load(r) if t["type"] == "page"]
                if pages:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError("Chromium did not open its DevTools port")
            time.sleep(0.2)
        self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=60, suppress_origin=True)
        self.next_id, self.events = 0, []
        # Console errors are collected in the page (every frame), not through the Runtime domain:
        # the viewer logs megabytes of debug messages that would flood the protocol.
        for domain in ("Page", "Log", "Network"):
            self.send(f"{domain}.enable")
        self.send("Page.addScriptToEvaluateOnNewDocument", source=_ERROR_TRAP)

    def send(self, method, **params):
        self.next_id += 1
        mid = self.next_id
        self.ws.send(json.dumps({"id": mid, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == mid:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def drain(self, seconds=0.0):
        end = time.monotonic() + seconds
        self.ws.settimeout(0.05)
        try:
            while True:
                try:
                    self.events.append(json.loads(self.ws.recv()))
                except Exception:  # noqa: BLE001 - websocket timeout: nothing more queued
                    if time.monotonic() >= end:
                        break
        finally:
            self.ws.settimeout(60)

    def eval(self, expr):
        res = self.send("Runtime.evaluate", expression=expr, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expr}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def goto(self, url, timeout=30.0):
        self.t_nav = time.monotonic()
        self.events.clear()
        self.send("Page.navigate", url=url)
        self.drain(0.2)
        deadline = time.monotonic() + timeout
        while self.eval("document.readyState") != "complete":
            if time.monotonic() > deadline:
                raise AssertionError(f"{url} did not finish loading in {timeout} s")
            self.drain(0.1)
        self.drain(0.3)

    def errors(self):
        out = self.eval("[...(window.__errors || []), ...[...document.querySelectorAll('iframe')].flatMap("
                        "f => { try { return f.contentWindow.__errors || []; } catch (e) { return []; } })]")
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(f"log: {p['entry'].get('text', '')[:200]} {p['entry'].get('url', '')}")
        return out

    def failed_requests(self):
        """Requests of the page that failed (no answer) or were answered with an HTTP error."""
        urls = {e["params"]["requestId"]: e["params"]["request"]["url"] for e in self.events
                if e.get("method") == "Network.requestWillBeSent"}
        out = [f"{urls.get(e['params']['requestId'], '?')}: {e['params'].get('errorText')}" for e in self.events
               if e.get("method") == "Network.loadingFailed"]
        out += [f"{e['params']['response']['url']}: HTTP {e['params']['response']['status']}" for e in self.events
                if e.get("method") == "Network.responseReceived" and e["params"]["response"]["status"] >= 400]
        return out

    def window(self, width, height):
        """The window's size in CSS px (a phone's below 600 px: mobile viewport, touch)."""
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                  mobile=width < 600)

    def outside_requests(self):
        return sorted({e["params"]["request"]["url"] for e in self.events
                       if e.get("method") == "Network.requestWillBeSent"
                       and not re.match(r"(https?://127\.0\.0\.1[:/]|data:|blob:|about:)", e["params"]["request"]["url"])})

    def close(self):
        try:
            self.ws.close()
        finally:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
            shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture(scope="session")
def browser():
    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install -y chromium); .ci/run installs it")
    b = Chromium(CHROMIUM)
    yield b
    b.close()


#: The windows every page must fit: a laptop and a phone (CSS px).
WINDOWS = ((1366, 900), (390, 844))
#: Waits for MathJax's first typesetting (a page without formulas has no MathJax): "typeset",
#: "none" or "timeout".
_MATHJAX_DONE = """new Promise(r => {
  if (!(window.MathJax && MathJax.Hub)) return r(document.querySelector('.math') ? 'not loaded' : 'none');
  MathJax.Hub.Register.StartupHook('End', () => r('typeset'));
  setTimeout(() => r('timeout'), 30000);
})"""
#: TeX a reader must never see: the visible text outside code, and MathJax's own error marks.
_RAW_TEX = r"""(() => {
  const clone = document.body.cloneNode(true);
  clone.querySelectorAll('pre, code, script, style, textarea, .highlight, .MathJax_Preview').forEach(e => e.remove());
  const text = clone.textContent;
  const hits = text.match(/\\(frac|sqrt|theta|tau|dot|ddot|mathrm|begin|left|right|lVert|dddot)\b|\$\$|\\\(|\\\[/g) || [];
  return hits.concat([...document.querySelectorAll('.MathJax_Error, merror')].map(e => 'MathJax error: ' + e.textContent));
})()"""
#: Every same-site address a page refers to: links, images, scripts, style sheets, frames.
_REFS = """[...document.querySelectorAll('a[href], link[href], img[src], script[src], iframe[src]')]
  .map(e => e.href || e.src).filter(u => u && !u.startsWith('about:') && !u.startsWith('data:'))"""


def _page_problems(browser, width) -> list:
    """What is wrong with the page loaded in ``browser`` at a window ``width`` px wide."""
    bad = browser.errors()
    mathjax = browser.eval(_MATHJAX_DONE)
    if mathjax in ("timeout", "not loaded"):
        bad.append(f"MathJax: {mathjax}")
    raw = browser.eval(_RAW_TEX)
    if raw:
        bad.append(f"unrendered TeX: {raw[:5]}")
    broken = browser.eval("[...document.images].filter(i => !i.complete || i.naturalWidth === 0).map(i => i.src)")
    if broken:
        bad.append(f"images not loaded: {broken}")
    failed = browser.failed_requests()
    if failed:
        bad.append(f"failed requests: {failed[:5]}")
    outside = browser.outside_requests()
    if outside:
        bad.append(f"requests to other hosts: {outside}")
    wide = browser.eval("document.documentElement.scrollWidth")
    if wide > width:
        culprits = browser.eval(f"[...document.querySelectorAll('body *')].filter(e => e.getBoundingClientRect().right > {width} + 1)"
                                ".slice(-3).map(e => e.tagName + '.' + e.className + ': ' + (e.textContent || '').slice(0, 40))")
        bad.append(f"{wide} px wide in a {width} px window: {culprits}")
    return bad


def _pages(out: Path) -> list[str]:
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*.html")
                  if p.parts[len(out.parts)] not in ("_static", "_sources", "recordings"))


def test_every_page_loads_without_errors_images_and_links_resolve(served, browser):
    """Every page at a laptop's and a phone's width: no console error, no failed request, every
    image loaded, formulas typeset (no TeX source in the visible text), no wider than the window;
    then every same-site address the pages refer to answers."""
    base, build = served
    pages = _pages(build.out)
    assert len(pages) >= len(build.pages)
    problems, links = {}, set()
    browser.goto(base + "index.html")  # the error trap itself must see an error
    browser.eval("console.error('probe'); 0")
    assert any("probe" in e for e in browser.errors()), browser.errors()
    typeset = 0
    for width, height in WINDOWS:
        browser.window(width, height)
        for page in pages:
            if page.startswith("recordings-pages/"):
                continue  # with the viewer: test_viewer_shows_the_stored_layout
            browser.goto(base + page)
            bad = _page_problems(browser, width)
            typeset += browser.eval("document.querySelectorAll('.MathJax, .MathJax_Display').length")
            if bad:
                problems[f"{page} at {width} px"] = bad
            for href in browser.eval(_REFS):
                if href.startswith(base):
                    links.add(href.split("#")[0])
    browser.window(1280, 1000)
    assert not problems, problems
    assert typeset > 100, "the notebooks' formulas are typeset"
    dead = []
    for link in sorted(links):
        try:
            with urllib.request.urlopen(urllib.request.Request(link, method="HEAD"), timeout=10) as r:
                if r.status != 200:
                    dead.append((link, r.status))
        except OSError as exc:
            dead.append((link, str(exc)))
    assert not dead, dead
    assert len(links) > len(pages)


def test_the_probes_see_what_they_look_for(served, browser):
    """The page checks fail on what they look for: raw TeX, a page wider than the window, a
    failed request (a page of the site's own, altered in the browser)."""
    base, _ = served
    browser.goto(base + "index.html")
    browser.eval("document.body.insertAdjacentHTML('beforeend', '<p>raw $$x$$ and \\\\frac{a}{b}</p>"
                 "<div style=\"width: 3000px\">wide</div>'); fetch('missing-page.html'); 0")
    browser.drain(1.0)
    bad = " ".join(_page_problems(browser, 1366))
    assert "unrendered TeX" in bad and "px wide in a 1366 px window" in bad and "missing-page.html" in bad, bad


def _png_colours(png: bytes) -> tuple[int, float]:
    """Distinct colours and RMS pixel spread of the viewer's viewport: the area right of the
    left panels and between the top bar and the time panel, blank until a recording's views draw."""
    from PIL import Image

    img = Image.open(io.BytesIO(png)).convert("RGB")
    w, h = img.size
    img = img.crop((int(0.3 * w), int(0.1 * h), int(0.97 * w), int(0.7 * h)))
    import numpy as np

    px = np.asarray(img, dtype=float).reshape(-1, 3)
    colours = len(np.unique(px, axis=0))
    return colours, float(np.sqrt(((px - px.mean(axis=0)) ** 2).sum(axis=1).mean()))


def _blueprint_views(path) -> set:
    """The names of the views of the layout stored in the ``.rrd`` at ``path``."""
    from rerun.chunk import RrdReader

    rd = RrdReader(path)
    (bp,) = rd.blueprints()
    names = set()
    for ch in rd.stream(store=bp).to_chunks():
        if ch.entity_path.startswith("/view/"):
            for row in ch.to_record_batch().to_pylist():
                v = row.get("ViewBlueprint:display_name")
                if v:
                    names.add(v[0] if isinstance(v, list) else v)
    return names


def _views_shown(browser) -> set:
    """The view names the web viewer reports (its state, a protocol buffer, searched for the names)."""
    raw = browser.eval("Array.from(document.querySelector('iframe.rerun-viewer').contentWindow._handle.viewer_state())")
    return bytes(raw).decode("utf-8", errors="replace")


def _pb_fields(buf: bytes) -> dict[int, list]:
    """The fields of one protocol-buffer message: field number -> its values (int for a varint,
    bytes otherwise), read by the wire format's rules."""
    out, i = {}, 0

    def varint():
        nonlocal i
        v = shift = 0
        while True:
            c = buf[i]
            i += 1
            v |= (c & 0x7F) << shift
            shift += 7
            if c < 0x80:
                return v

    while i < len(buf):
        key = varint()
        kind = key & 7
        if kind == 0:
            v = varint()
        elif kind in (1, 2, 5):
            n = varint() if kind == 2 else 8 if kind == 1 else 4
            v, i = buf[i:i + n], i + n
        else:
            raise ValueError(f"protocol-buffer wire type {kind}")
        out.setdefault(key >> 3, []).append(v)
    return out


def _viewer_cursor(browser):
    """The open recording's time cursor as the web viewer reports it: (timeline, time, play state)
    from its state (``GetViewerStateResponse`` of ``rerun.viewer_control.v1alpha1``: 2 the active
    recording, 3 the recordings; a recording's 3 is its time cursor {1 timeline {1 name}, 3 time
    {1 int64}}, 5 its play state), or None while there is none."""
    state = _pb_fields(bytes(browser.eval(
        "Array.from(document.querySelector('iframe.rerun-viewer').contentWindow._handle.viewer_state())")))
    active = state.get(2, [b""])[0]
    rec = next((r for r in map(_pb_fields, state.get(3, [])) if r.get(1, [b""])[0] == active), None)
    if rec is None or 3 not in rec:
        return None
    cursor = _pb_fields(rec[3][0])
    if 3 not in cursor:
        return None
    name = _pb_fields(cursor.get(1, [b""])[0]).get(1, [b""])[0].decode()
    t = _pb_fields(cursor[3][0]).get(1, [0])[0]
    return name, t - (1 << 64) if t >= 1 << 63 else t, rec.get(5, [0])[0]


def _impact_in_file(path) -> tuple[int, int, int]:
    """From the ``.rrd`` at ``path``: the impact markers' time on ``time_to_impact`` (ns; one value
    when the serves line up there), the spacing to the last sample before it (ns), and the play
    state the stored layout's time panel asks for."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rd = RrdReader(path)
    (bp,) = rd.blueprints()
    play = [v for ch in rd.stream(store=bp).to_chunks() if ch.entity_path == "/time_panel"
            for row in ch.to_record_batch().to_pylist() for v in row.get("TimePanelBlueprint:play_state") or []]
    impacts, times = set(), set()
    for store in rd.recordings():
        for ch in rd.stream(store=store).to_chunks():
            batch = ch.to_record_batch()
            if "time_to_impact" in batch.schema.names:
                values = batch.column("time_to_impact").cast(pa.int64()).to_pylist()
                times.update(values)
                if ch.entity_path.endswith("/events/impact"):
                    impacts.update(values)
    (impact,) = impacts
    return impact, impact - max(t for t in times if t < impact), play[-1]


#: The recordings the viewer is watched on until it shows them: one file of several serves and one of
#: a single serve, one of each mode. Every file of one kind carries the same stored layout
#: (servelib.recording.build_blueprint depends only on the serves and the chain); the other
#: recordings' pages are checked without waiting for the viewer (test_every_recording_page_refers_to_its_file).
VIEWER_RECORDINGS = ("paper/serve_all.rrd", "physics/serve_flat.rrd")


def test_every_recording_page_refers_to_its_file(served):
    """Each recording's page frames the site's web viewer (served) on that file (served) and every
    same-site address on the page answers."""
    base, build = served
    assert set(VIEWER_RECORDINGS) <= set(build.recordings), build.recordings
    for rel in build.recordings:
        page = "recordings-pages/" + rel[:-4].replace("/", "-") + ".html"
        text = (build.out / page).read_text(encoding="utf-8")
        rrds = re.findall(r'<iframe class="rerun-viewer" data-rrd="([^"]+)"', text)
        assert len(rrds) == 1 and urllib.parse.urljoin(base + page, rrds[0]) == base + "recordings/" + rel, (page, rrds)
        viewer = re.findall(r'const src = "([^"?]+)\?', text)
        assert len(viewer) == 1, page
        hrefs = {urllib.parse.urljoin(base + page, html.unescape(h)).split("#")[0]
                 for h in re.findall(r'(?:href|src)="([^"]+)"', text) if not h.startswith(("about:", "data:"))}
        hrefs |= {base + "recordings/" + rel, urllib.parse.urljoin(base + page, viewer[0])}
        for href in sorted(h for h in hrefs if h.startswith(base)):
            with urllib.request.urlopen(urllib.request.Request(href, method="HEAD"), timeout=10) as r:
                assert r.status == 200, (page, href)


def test_viewer_shows_the_stored_layout(served, browser):
    base, build = served
    report = {}
    for rel in VIEWER_RECORDINGS:
        page = "recordings-pages/" + rel[:-4].replace("/", "-") + ".html"
        t0 = time.monotonic()
        browser.goto(base + page)
        rrd_url = browser.eval("document.querySelector('iframe.rerun-viewer').src")
        assert "renderer=webgl" in rrd_url and rel in urllib.parse.unquote(rrd_url), rrd_url
        shown, colours, spread = None, 0, 0.0
        while time.monotonic() - t0 < VIEWER_TIMEOUT:
            browser.drain(1.0)
            started = browser.eval("!!(document.querySelector('iframe.rerun-viewer').contentWindow._handle)")
            loaded = any(e.get("method") == "Network.loadingFinished" and e["params"]["requestId"] in {
                x["params"]["requestId"] for x in browser.events if x.get("method") == "Network.requestWillBeSent"
                and x["params"]["request"]["url"].endswith(rel)} for e in browser.events)
            if not (started and loaded):
                continue
            box = browser.eval("(() => { const r = document.querySelector('iframe.rerun-viewer')"
                               ".getBoundingClientRect(); return [r.x + window.scrollX, r.y + window.scrollY, r.width, r.height]; })()")
            shot = browser.send("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                                clip={"x": box[0], "y": box[1], "width": box[2], "height": box[3], "scale": 1})
            png = base64.b64decode(shot["data"])
            colours, spread = _png_colours(png)
            if colours >= MIN_COLOURS and spread > 10:
                shown = time.monotonic() - t0
                (build.out.parent / f"viewer-{rel.replace('/', '-')}.png").write_bytes(png)
                break
        stored = _blueprint_views(build.out / "recordings" / rel)
        while True:   # the first frame can precede the decoded file (a loaded machine): wait for the layout
            state = _views_shown(browser)
            missing = sorted(v for v in stored if v not in state)
            if not missing or time.monotonic() - t0 > VIEWER_TIMEOUT:
                break
            browser.drain(1.0)
        impact, step, paused = _impact_in_file(build.out / "recordings" / rel)
        cursor = _viewer_cursor(browser)
        while not (cursor and cursor[0] == "time_to_impact" and abs(cursor[1] - impact) <= step):
            if time.monotonic() - t0 > LOAD_TIMEOUT:
                break
            browser.drain(0.5)
            cursor = _viewer_cursor(browser)
        at = time.monotonic() - t0
        browser.drain(0.5)
        later = _viewer_cursor(browser)
        report[rel] = (shown, colours, round(spread, 1), f"{len(stored) - len(missing)} of {len(stored)} views",
                       f"cursor {cursor} at {at:.0f} s")
        assert shown is not None, f"{rel}: no recording frame within {VIEWER_TIMEOUT} s ({colours} colours)"
        assert len(stored) >= 20 and not missing, f"{rel}: the viewer does not show the stored layout: {missing[:5]}"
        assert cursor and cursor[0] == "time_to_impact" and abs(cursor[1] - impact) <= step, \
            f"{rel}: the time cursor is at {cursor}, not at impact ({impact} ns within one sample, {step} ns)"
        assert later == cursor and cursor[2] == paused, f"{rel}: the cursor moves on ({cursor} -> {later}): not paused"
        assert not browser.failed_requests(), (rel, browser.failed_requests())
        errors = browser.errors()
        assert not errors, (rel, errors)
        for href in browser.eval("[...document.querySelectorAll('a[href]')].map(a => a.href)"):
            if href.startswith(base):
                with urllib.request.urlopen(urllib.request.Request(href.split("#")[0], method="HEAD"), timeout=10) as r:
                    assert r.status == 200, href
        assert not browser.outside_requests(), (rel, browser.outside_requests())
    print("\n[site] first frame per recording (s, colours, pixel spread), time cursor:", report)


#: Stand-ins for the viewer's index.html in a recording page's frame: one whose viewer never starts
#: (no handle), one whose handle answers a state that is no protocol buffer and refuses every request.
_NO_VIEWER = {
    "no handle": "<!doctype html><title>no viewer</title><p>no viewer</p>",
    "a handle answering nonsense": "<!doctype html><title>odd viewer</title><script>window._handle = {"
    "viewer_state: () => new Uint8Array([255, 255, 255]), viewer_control: () => Promise.reject(new Error('refused'))};"
    "</script>",
}


def test_recording_page_stays_quiet_without_a_working_viewer(served, browser):
    """The cursor script of a recording page leaves no console error and no uncaught exception when
    the viewer in its frame never starts, or answers nonsense (the frame's index.html answered by
    the browser with a stand-in while the page's script polls it)."""
    base, _ = served
    page = base + "recordings-pages/" + VIEWER_RECORDINGS[1][:-4].replace("/", "-") + ".html"
    browser.send("Fetch.enable", patterns=[{"urlPattern": "*/rerun-viewer/index.html*"}])
    seen = {}
    try:
        for kind, body in _NO_VIEWER.items():
            browser.events.clear()
            browser.send("Page.navigate", url=page)
            answered, deadline = False, time.monotonic() + 30
            while not answered and time.monotonic() < deadline:
                browser.drain(0.2)
                for e in [e for e in browser.events if e.get("method") == "Fetch.requestPaused"]:
                    browser.send("Fetch.fulfillRequest", requestId=e["params"]["requestId"], responseCode=200,
                                 responseHeaders=[{"name": "Content-Type", "value": "text/html"}],
                                 body=base64.b64encode(body.encode()).decode())
                    browser.events.remove(e)
                    answered = True
            title = ("(() => { const d = document.querySelector('iframe.rerun-viewer').contentDocument; "
                     "return d ? d.title : ''; })()")
            while answered and not browser.eval(title) and time.monotonic() < deadline:
                browser.drain(0.2)
            browser.drain(3.0)  # the script polls four times a second
            shown = browser.eval(title)
            seen[kind] = (answered, shown, browser.errors())
    finally:
        browser.send("Fetch.disable")
    for kind, (answered, shown, errors) in seen.items():
        assert answered and shown in ("no viewer", "odd viewer"), (kind, answered, shown)
        assert not errors, (kind, errors)
