"""The CasADi-based tests (``casadi_rnea.py``: the Newton-Euler recursion on CasADi symbols;
``casadi_predictive.py``: the predictive law), each run in a fresh interpreter.

OpenSim 4.6's wheel bundles its own CasADi (3.6.5) under the library name of the ``casadi``
package's (``libcasadi.so.3.7``), and a process holds only one of them: once a test worker has
imported OpenSim, ``import casadi`` fails, and the other way round. A fresh process per file keeps
both engines' tests in one suite."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def _env_without_opensim_libraries() -> dict:
    """This process's environment without the folders ``import opensim`` put on ``LD_LIBRARY_PATH``
    (it prepends its own package folder, which holds its CasADi library): a child started from a
    worker that imported OpenSim would otherwise load OpenSim's CasADi for the ``casadi`` package."""
    env = dict(os.environ)
    keep = [p for p in env.get("LD_LIBRARY_PATH", "").split(os.pathsep)
            if p and Path(p, "libcasadi.so").exists() is False]
    if keep:
        env["LD_LIBRARY_PATH"] = os.pathsep.join(keep)
    else:
        env.pop("LD_LIBRARY_PATH", None)
    return env


@pytest.mark.parametrize("cases", ["casadi_rnea.py", "casadi_predictive.py"])
def test_in_a_process_of_its_own(cases):
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-o", "addopts=", "-p", "no:cacheprovider",
                        "-p", "no:xdist", str(HERE / cases)], cwd=HERE.parent, capture_output=True, text=True,
                       timeout=1800, env=_env_without_opensim_libraries())
    assert r.returncode == 0, r.stdout[-6000:] + r.stderr[-2000:]
    assert " passed" in r.stdout and " failed" not in r.stdout and "error" not in r.stdout.splitlines()[-1]


def test_casadi_after_opensim_is_refused_with_a_clear_error():
    # In a process that loaded OpenSim first, the predictive law says why CasADi cannot load.
    code = ("import opensim\n"
            "from servelib import rnea\n"
            "from servelib.errors import SolverError\n"
            "try:\n"
            "    rnea.import_casadi()\n"
            "except SolverError as exc:\n"
            "    print('refused:', exc)\n")
    pytest.importorskip("opensim")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "refused:" in r.stdout and "OpenSim" in r.stdout and "process of its own" in r.stdout
