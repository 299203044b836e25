"""Shared fixtures."""

import copy
import os
import shutil
import time
from pathlib import Path

import pytest

from servelib import dynamics, kinematics
from servelib.params import data_dir


@pytest.fixture
def data_copy(tmp_path, monkeypatch):
    """A copy of every ``data/**/*.toml`` in a temporary folder that servelib reads instead
    (``SERVELIB_DATA``), so a test can corrupt one file; returns the folder."""
    folder = tmp_path / "data"
    folder.mkdir()
    for p in data_dir().rglob("*.toml"):
        dest = folder / p.relative_to(data_dir())
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(p, dest)
    monkeypatch.setenv("SERVELIB_DATA", str(folder))
    return folder


@pytest.fixture(scope="module")
def model():
    """The paper's chain with the data's conventions and standing hip height."""
    return kinematics.ChainModel.from_data()


@pytest.fixture(scope="module")
def body(model):
    """The body parameters of ``data/body.toml`` on that chain."""
    return dynamics.BodyParams.from_data(model)



@pytest.fixture(scope="session")
def pipeline_run():
    """``pipeline_run(mode, serves=pipeline.SERVES)``: :func:`servelib.pipeline.run` with the committed
    data and its default law, computed once per worker process for each ``(mode, serves)`` and
    handed out as a deep copy (a test may not change what the next one receives). With
    ``SERVELIB_DATA`` set it runs afresh."""
    from servelib import pipeline

    runs = {}

    def run(mode, serves=pipeline.SERVES):
        if os.environ.get("SERVELIB_DATA"):
            return pipeline.run(mode, serves)
        key = (mode, tuple(serves))
        if key not in runs:
            runs[key] = pipeline.run(mode, key[1])
        return copy.deepcopy(runs[key])

    return run

# --------------------------------------------------------------------------------------------
# Notebooks executed once: nbmake runs every notebook of notebooks/ (one test item each); each
# successful run is kept, stamped with the inputs digest, in a folder every xdist worker of the
# session shares, and the site test (tests/test_site.py) builds its pages from these outputs
# instead of executing the notebooks a second time.
# --------------------------------------------------------------------------------------------
def _session_folder(config) -> Path:
    """A folder of this test session that every xdist worker sees (the workers' common basetemp)."""
    base = config._tmp_path_factory.getbasetemp()
    return (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "executed-notebooks"


def _inputs_digest() -> str:
    from servelib import provenance

    return provenance.provenance("pytest")["inputs_sha256"]


def pytest_configure(config):
    if not config.getoption("nbmake", default=False):
        return
    try:
        from nbmake.nb_run import NotebookRun
    except ImportError:
        return
    run = NotebookRun.execute

    def execute(self):
        folder = _session_folder(config)
        name = Path(self.filename).name
        try:
            res = run(self)
        except BaseException as exc:
            folder.mkdir(parents=True, exist_ok=True)
            (folder / f"{name}.failed").write_text(repr(exc), encoding="utf-8")
            raise
        folder.mkdir(parents=True, exist_ok=True)
        # kept only from runs that see the committed code and data, as the site's kernels do
        if os.environ.get("SERVELIB_DATA") or os.environ.get("SERVELIB_WRITE_ARTIFACTS"):
            (folder / f"{name}.failed").write_text("run with other data or artifact settings", encoding="utf-8")
        else:
            import nbformat
            from servelib.site import stamp_executed

            if res.error is None:
                tmp = folder / f".{name}.{os.getpid()}"
                nbformat.write(stamp_executed(copy.deepcopy(res.nb), _inputs_digest()), str(tmp))
                os.replace(tmp, folder / name)
            else:
                (folder / f"{name}.failed").write_text(res.error.summary, encoding="utf-8")
        return res

    NotebookRun.execute = execute
    config.add_cleanup(lambda: setattr(NotebookRun, "execute", run))


@pytest.fixture(scope="session")
def executed_notebooks(request):
    """A callable returning the folder of the notebooks nbmake executed in this session, once every
    notebook item of the session has run (succeeded or failed, on any worker), or ``None`` when the
    session runs none; after ``NOTEBOOK_WAIT`` seconds it returns what is there (the site build
    executes the rest itself)."""
    names = sorted({Path(str(i.fspath)).name for i in request.session.items if getattr(i, "nbmake", False)})
    folder = _session_folder(request.config)

    def wait():
        if not names:
            return None
        end = time.monotonic() + NOTEBOOK_WAIT
        while time.monotonic() < end:
            if all((folder / n).is_file() or (folder / f"{n}.failed").is_file() for n in names):
                break
            time.sleep(1.0)
        return folder

    return wait


#: s; the longest a test waits for the notebooks another worker is executing
NOTEBOOK_WAIT = 600.0


#: The test files that take longest (each several ``servelib reproduce`` runs), handed out right
#: after the notebooks so that the short files fill the other worker meanwhile instead of one of
#: these starting last.
LONG_FILES = ("test_site.py", "test_reproduce.py", "test_check.py")


def pytest_collection_modifyitems(session, config, items):
    """The notebooks first, so that xdist hands them out before the site test that reads them (no
    worker then waits for a notebook queued behind itself); then :data:`LONG_FILES`; then the other
    files, those with more tests first (xdist's own order for ``--dist loadfile``, which
    ``--no-loadscope-reorder`` in pyproject.toml turns off so that this order holds)."""
    count = {}
    for item in items:
        count[str(item.fspath)] = count.get(str(item.fspath), 0) + 1
    first = {f: i for i, f in enumerate(count)}

    def rank(item):
        path = str(item.fspath)
        if getattr(item, "nbmake", False):
            return 0, 0, first[path]
        name = Path(path).name
        if name in LONG_FILES:
            return 1, LONG_FILES.index(name), 0
        return 2, -count[path], first[path]

    items.sort(key=rank)
