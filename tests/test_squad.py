"""Squads of requests (servelib.squad, ``servelib serve a.toml b.toml`` / ``--squad players.csv``):
each request designed into OUT/<name>/, the squad's table read back against each design's own
results.json, refused requests as rows with their reason, exit statuses, bad input."""

from __future__ import annotations

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from servelib import cli

DATA = Path(__file__).resolve().parents[1] / "data"


def _rows(path: Path) -> list:
    with path.open(encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def test_squad_csv_designs_each_player_and_refuses_one(tmp_path, capsys):
    """Two players, one serve each (the kind column): the woman's default flat serve designs (its
    speed the women's of data/serve.toml), the man's 300 km/h kick is refused with its reason; exit 1;
    squad.csv agrees with the design's results.json; the set is published with one manifest."""
    players = tmp_path / "players.csv"
    players.write_text("name,height,mass,sex,hand,speed,kind\nana,1.72,62,female,left,,flat\n"
                       "bob,1.90,85,male,right,300 km/h,kick\n", encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["serve", "--squad", str(players), "--out", str(out), "--no-figures", "--no-recording",
                     "--workers", "2"]) == 1
    printed = capsys.readouterr().out
    assert "ana_flat: flat at" in printed and "bob_kick: refused:" in printed
    rows = {r["design"]: r for r in _rows(out / "squad.csv")}
    assert set(rows) == {"ana_flat", "bob_kick"}
    a, b = rows["ana_flat"], rows["bob_kick"]
    squad = tomllib.loads((DATA / "serve.toml").read_text(encoding="utf-8"))["squad"]
    assert float(a["speed_m_s"]) == squad["flat_speed"]["value"][1]    # the women's default
    res = json.loads((out / "ana_flat" / "results.json").read_text(encoding="utf-8"))
    entry = res["serves"]["ana_flat"]
    assert res["player"]["sex"] == "female" and res["player"]["hand"] == "left"
    assert float(a["racket_head_speed_m_s"]) == pytest.approx(np.linalg.norm(entry["racket_velocity"]), rel=1e-5)
    np.testing.assert_allclose([float(a["bounce_x_m"]), float(a["bounce_y_m"])], res["bounce_point_court"], rtol=1e-5)
    assert a["plausible"] == ("yes" if res["plausibility"]["plausible"] else "no")
    assert a["reasons"] == "; ".join(res["plausibility"]["reasons"])
    lit = {row["quantity"]: row for row in res["literature_comparison"] if row["ratio"] is not None}
    assert lit and all(row["group"] in ("women", "pooled") for row in lit.values())
    for q, row in lit.items():
        assert float(a[f"ratio: {q}"]) == pytest.approx(row["model"] / row["literature"], rel=1e-3)
    assert b["status"] == "refused" and "ball speed 83.33 m/s" in b["reasons"] and "80 m/s" in b["reasons"]
    assert not (out / "bob_kick").exists() and b["plausible"] == "" and b["speed_m_s"] == ""
    md = (out / "squad.md").read_text(encoding="utf-8")
    assert "| ana_flat |" in md and "| bob_kick |" in md and "refused: " in md
    assert (out / "squad.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    manifest = json.loads((out / "MANIFEST.json").read_text(encoding="utf-8"))
    assert {"squad.csv", "squad.md", "squad.png", "ana_flat/results.json"} <= set(manifest["files"])
    assert manifest["set"]["kind"] == "squad"


def test_several_request_files_design_one_folder_each(tmp_path, capsys):
    """``servelib serve a.toml b.toml``: one design per file, named by its file (or label.name), the
    km/h speed echoed; all designed: exit 0. Two files of one name: exit 2, nothing written."""
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('[ball]\nspeed = "160 km/h"\n[aim]\ntarget = "wide"\n', encoding="utf-8")
    b.write_text('[ball]\nspeed = 45\n[label]\nname = "second"\n', encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["serve", str(a), str(b), "--out", str(out), "--no-figures", "--no-recording",
                     "--workers", "1"]) == 0
    rows = {r["design"]: r for r in _rows(out / "squad.csv")}
    assert set(rows) == {"a", "second"} and rows["a"]["speed_requested"] == "160 km/h (44.44 m/s)"
    for name in ("a", "second"):
        res = json.loads((out / name / "results.json").read_text(encoding="utf-8"))
        assert list(res["serves"]) == [name] and rows[name]["status"] == "designed"
    c = tmp_path / "sub" / "a.toml"
    c.parent.mkdir()
    c.write_text(a.read_text(encoding="utf-8"), encoding="utf-8")
    capsys.readouterr()
    assert cli.main(["serve", str(a), str(c), "--out", str(tmp_path / "dup")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "both named 'a'" in err[0] and not (tmp_path / "dup").exists()


@pytest.mark.parametrize("text, words", [
    ("name,height,mass,sex,hand,weight\nana,1.72,62,female,right,3\n", "unknown column 'weight'"),
    ("name,height,sex,hand\nana,1.72,female,right\n", "missing column 'mass'"),
    ("name,height,mass,sex,hand\nana,1.72,62,female,right\nana,1.80,70,female,left\n", "'ana' is given twice"),
    ("name,height,mass,sex,hand\nan a,1.72,62,female,right\n", "player name must be"),
    (None, "cannot read the file"),
])
def test_bad_squad_file_exits_2_with_one_line(tmp_path, capsys, text, words):
    players = tmp_path / "players.csv"
    if text is not None:
        players.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["serve", "--squad", str(players), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and str(players) in err[0]
    assert not out.exists()


def test_default_serves_for_every_player_and_a_refused_value(tmp_path):
    """Without request files and kind column each player serves the three defaults; a value the
    request refuses (a stature out of range) is a row per serve with its reason, the others design."""
    from servelib import squad

    players = tmp_path / "players.csv"
    players.write_text("name,height,mass,sex,hand\nana,1.72,62,female,right\ntall,3.5,90,male,right\n",
                       encoding="utf-8")
    jobs = squad.player_jobs(squad.read_players(players), None)
    assert [j.name for j in jobs] == ["ana_flat", "ana_slice", "ana_kick", "tall_flat", "tall_slice", "tall_kick"]
    serve_toml = tomllib.loads((DATA / "serve.toml").read_text(encoding="utf-8"))["squad"]
    for j in jobs[:3]:
        k = j.serve
        assert j.tables["ball"]["speed"] == serve_toml[f"{k}_speed"]["value"][1]
        assert [j.tables["ball"]["topspin_rpm"], j.tables["ball"]["sidespin_rpm"]] == serve_toml[f"{k}_spin"]["value"]
        assert j.tables["aim"]["target"] == serve_toml[f"{k}_target"]["value"]
    res = squad.design_squad(jobs[2:4], tmp_path / "out", workers=1, figures=False, recording=False)
    assert [r["status"] for r in res.rows] == ["designed", "refused"] and res.refused == 1
    assert "player height" in res.rows[1]["reason"] and "3.5" in res.rows[1]["reason"]


def test_squad_figure_colours_each_design_by_its_verdict():
    """squad.png's data: each ratio of a plausible design drawn filled green at its value, of an
    implausible one open red, one below zero (the other sign) grey at its magnitude, a refused
    request one grey cross and no ratio."""
    from matplotlib.colors import to_rgba

    from servelib import squad

    rows = [{"design": "a", "player": "a", "serve": "flat", "status": "designed", "plausible": True,
             "ratios": {"q1": 0.8, "q2": 1.3}, "reasons": []},
            {"design": "b", "player": "b", "serve": "kick", "status": "designed", "plausible": False,
             "ratios": {"q1": 2.5}, "reasons": ["too fast"]},
            {"design": "c", "player": "c", "serve": "slice", "status": "refused", "reason": "net"},
            {"design": "d", "player": "d", "serve": "kick", "status": "designed", "plausible": False,
             "ratios": {"q1": -0.13}, "reasons": ["moment of the other sign"]}]
    ax = squad.squad_figure(rows).axes[0]
    pts = [(float(ln.get_xdata()[0]), float(ln.get_ydata()[0]), ln) for ln in ax.lines if len(ln.get_xdata()) == 1]
    green, red = to_rgba(squad.PLAUSIBLE_COLOR), to_rgba(squad.IMPLAUSIBLE_COLOR)
    at = {(x, round(y, 12)): ln for x, y, ln in pts}
    for (x, y), filled in (((0.0, 0.8), True), ((0.0, 1.3), True), ((1.0, 2.5), False)):
        ln = at[(x, y)]
        assert to_rgba(ln.get_color()) == (green if filled else red)
        assert (ln.get_markerfacecolor() != "none") == filled
    crosses = [ln for x, _, ln in pts if x == 2.0]
    assert len(crosses) == 1 and crosses[0].get_marker() == "x"
    # a ratio below zero (the other sign) is drawn, grey, at its magnitude, not dropped by the log axis
    ln = at[(3.0, 0.13)]
    assert to_rgba(ln.get_color()) == to_rgba(squad.OPPOSITE_SIGN_COLOR) and ax.get_ylim()[0] < 0.13
    assert len(pts) == 5


def test_a_design_name_of_dots_is_bad_input(tmp_path, capsys):
    """A request named ``..`` would name a folder outside OUT: exit 2, one line, nothing written."""
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text('[ball]\nspeed = 45\n[label]\nname = ".."\n', encoding="utf-8")
    b.write_text('[ball]\nspeed = 45\n', encoding="utf-8")
    out = tmp_path / "deep" / "out"
    assert cli.main(["serve", str(a), str(b), "--out", str(out), "--workers", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not only dots" in err[0] and "'..'" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.toml", "b.toml"]
