"""Shared fixtures."""

import shutil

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
