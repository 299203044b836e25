"""The servelib command's failure paths: exit 2, one line on stderr, nothing written."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest


def _run(cwd, *args):
    return subprocess.run([sys.executable, "-m", "servelib.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_unwritable_output_fails_before_any_stage(tmp_path):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a folder\n")
    p = _run(tmp_path, "reproduce", "--out", str(blocker / "paper"), "--recordings", str(tmp_path / "rec"))
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--out" in lines[0] and "not writable" in lines[0]
    assert sorted(x.name for x in tmp_path.iterdir()) == ["file.txt"]


def test_model_urdf_into_a_missing_folder(tmp_path):
    p = _run(tmp_path, "model", "--urdf", str(tmp_path / "missing" / "chain.urdf"))
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "does not exist" in p.stderr
    assert not (tmp_path / "missing").exists()


def test_help_lists_the_subcommands(tmp_path):
    p = _run(tmp_path, "--help")
    assert p.returncode == 0 and "reproduce" in p.stdout and "model" in p.stdout


REPO = Path(__file__).resolve().parent.parent


def _one_error_line(p):
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("servelib: error: "), p.stderr
    assert "Traceback" not in p.stderr
    return lines[0]


@pytest.mark.parametrize("args, words", [
    (["reproduce", "--out", ""], ["--out", "empty string"]),
    (["reproduce", "--recordings", "  "], ["--recordings", "empty string"]),
    (["reproduce", "--out", "same", "--recordings", "same"], ["must be different folders"]),
    (["model", "--urdf", ""], ["--urdf", "empty string"]),
])
def test_argument_errors(tmp_path, args, words):
    p = _run(tmp_path, *args)
    assert p.returncode == 2
    line = _one_error_line(p)
    assert all(w in line for w in words), line
    assert list(tmp_path.iterdir()) == []


def test_an_output_folder_that_is_a_file(tmp_path):
    (tmp_path / "paper").write_text("a file\n")
    p = _run(tmp_path, "reproduce", "--out", "paper", "--recordings", "rec")
    assert p.returncode == 2 and "--out paper is not a folder" in _one_error_line(p)


def test_what_if_data_need_explicit_folders(tmp_path):
    """With SERVELIB_DATA set, the committed paper/ is never the default destination."""
    env = {**os.environ, "SERVELIB_DATA": str(REPO / "data")}
    for args, missing in (([], "--out and --recordings"), (["--out", "x"], "--recordings")):
        p = subprocess.run([sys.executable, "-m", "servelib.cli", "reproduce", *args], capture_output=True,
                           text=True, cwd=tmp_path, env=env)
        assert p.returncode == 2
        line = _one_error_line(p)
        assert "SERVELIB_DATA is set" in line and f"give {missing}" in line, line
    assert list(tmp_path.iterdir()) == []


def test_defaults_are_the_checkouts_folders_not_the_current_ones(monkeypatch, tmp_path):
    from servelib import artifacts

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SERVELIB_DATA", raising=False)
    assert artifacts.resolve_folders("paper") == (REPO / "paper", REPO / "recordings")
    assert artifacts.resolve_folders("physics") == (REPO / "paper" / "physics", REPO / "recordings" / "physics")


def test_ctrl_c_exits_130_with_one_line_and_publishes_nothing(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "servelib.cli", "reproduce", "--out", "paper", "--recordings",
                          "rec"], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    line = p.stderr.readline()  # the first stage has started: the lock is held, the staging folder made
    assert line.startswith("[servelib]"), line
    p.send_signal(signal.SIGINT)
    err = p.stderr.read()
    p.wait(timeout=60)
    assert p.returncode == 130, err
    errors = [ln for ln in err.splitlines() if ln.startswith("servelib: error")]
    assert errors == ["servelib: error: interrupted (SIGINT); nothing was published"] and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # no set, no staging folder, no lock file


def test_an_internal_error_is_one_line_and_debug_shows_the_traceback(tmp_path):
    """A bug (here: a module that fails to import) is one line, exit 1; SERVELIB_DEBUG=1 adds the
    traceback."""
    (tmp_path / "sitecustomize.py").write_text(
        "import servelib.artifacts as a\ndef boom(*a, **k):\n    raise ZeroDivisionError('boom')\na.reproduce = boom\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "reproduce", "--out", "o", "--recordings", "r"],
                       capture_output=True, text=True, cwd=tmp_path, env=env)
    assert p.returncode == 1
    assert "internal error: ZeroDivisionError: boom" in _one_error_line(p)
    p = subprocess.run([sys.executable, "-m", "servelib.cli", "reproduce", "--out", "o", "--recordings", "r"],
                       capture_output=True, text=True, cwd=tmp_path, env={**env, "SERVELIB_DEBUG": "1"})
    assert p.returncode == 1 and "Traceback (most recent call last)" in p.stderr and "ZeroDivisionError" in p.stderr


def test_disk_errors_are_one_line_naming_path_and_cause(monkeypatch, capsys, tmp_path):
    """ENOSPC, EACCES and EIO from the disk: exit 2, one line with the path and the cause."""
    import errno

    from servelib import artifacts, cli

    for err in (errno.ENOSPC, errno.EACCES, errno.EIO):
        def fail(*a, _e=err, **k):
            raise OSError(_e, os.strerror(_e), str(tmp_path / "o" / "results.json"))
        monkeypatch.setattr(artifacts, "reproduce", fail)
        assert cli.main(["reproduce", "--out", "o", "--recordings", "r"]) == 2
        line = _one_error_line(type("P", (), {"stderr": capsys.readouterr().err})())
        assert line == f"servelib: error: {tmp_path / 'o' / 'results.json'}: {os.strerror(err)}"


def test_the_signal_handlers_are_installed_before_servelib_imports_numpy():
    # A signal while an extension module loads must find servelib's handler, not Python's default:
    # the handler is in place before the command parses its arguments or imports anything heavy.
    import json
    import subprocess
    import sys

    code = ("import json, signal, sys\n"
            "import servelib.cli as cli\n"
            "seen = {}\n"
            "real = cli.build_parser\n"
            "def spy():\n"
            "    seen['numpy'] = 'numpy' in sys.modules\n"
            "    seen['handler'] = signal.getsignal(signal.SIGTERM).__name__\n"
            "    return real()\n"
            "cli.build_parser = spy\n"
            "try:\n"
            "    cli.main(['check', '--help'])\n"
            "except SystemExit:\n"
            "    pass\n"
            "print(json.dumps(seen))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"numpy": False, "handler": "on_signal"}
