"""requirements.lock (the versions the committed set was made with, installed by the README's
first command) satisfies every range of pyproject.toml, and pins every package it names once."""

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

REPO = Path(__file__).resolve().parent.parent


def _lock() -> dict:
    pins = {}
    for line in (REPO / "requirements.lock").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        m = re.fullmatch(r"([A-Za-z0-9_.\-\[\],]+)==([^\s;]+)", line)
        assert m, f"requirements.lock: not an exact pin: {line!r}"
        name = canonicalize_name(m.group(1).split("[")[0])
        assert name not in pins, f"requirements.lock pins {name} twice"
        pins[name] = Version(m.group(2))
    return pins


def test_the_lock_satisfies_every_range_of_pyproject():
    pins = _lock()
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"]) + [r for extra in project["optional-dependencies"].values() for r in extra]
    assert len(reqs) >= 20
    for spec in reqs:
        req = Requirement(spec)
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} (pyproject.toml) is not pinned in requirements.lock"
        assert pins[name] in req.specifier, f"requirements.lock pins {name}=={pins[name]}, outside {spec!r}"
        for extra in req.extras:   # e.g. dask[distributed]: its extra's packages are pinned too
            assert extra != "distributed" or "distributed" in pins


def test_the_readme_and_ci_install_the_lock():
    readme = (REPO / "README.md").read_text()
    first = re.search(r"```bash\n(.*?)\n", readme).group(1)
    assert "-c requirements.lock" in first and "servelib reproduce" in first
    ci = (REPO / ".ci" / "run").read_text()
    assert "-c requirements.lock" in ci
