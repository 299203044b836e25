"""The data loader rejects malformed files with errors that name the file and the key."""

from pathlib import Path

import pytest

from servelib.errors import DataFileError
from servelib.params import load, read_data_file


def _write(tmp_path, text):
    p = tmp_path / "x.toml"
    p.write_text(text)
    return p


def test_paper_file_values_match_the_tex_source():
    d = load("paper")
    # A cell checked by hand against Table 1 of serve-mechanics.tex.
    assert d.array("serve.kick.q_final", "deg", (12,))[6] == pytest.approx(173.33)
    assert d.number("serve.slice.speed", "m/s", 0, 100) == pytest.approx(46.4)


@pytest.mark.parametrize("text, match", [
    ("[a]\nm = { value = 1.0, unit = 'g', origin = 'paper', source = 's' }\n", "unit 'g', expected 'kg'"),
    ("[a]\nm = { value = -1.0, unit = 'kg', origin = 'paper', source = 's' }\n", "outside the allowed range"),
    ("[a]\nm = { value = 1.0, unit = 'kg', origin = 'guess', source = 's' }\n", "origin 'guess'"),
    ("[a]\nm = { value = 1.0, unit = 'kg', origin = 'paper' }\n", "lacks"),
    ("[a]\nm = { value = 1.0, unit = 'kg', origin = 'paper', source = 's'\n", "malformed TOML"),
    ("[a]\nn = { value = 1.0, unit = 'kg', origin = 'paper', source = 's' }\n", "missing key 'a.m'"),
    ("[a]\nm = { value = nan, unit = 'kg', origin = 'paper', source = 's' }\n", "outside the allowed range"),
])
def test_malformed_data_file_names_file_and_key(tmp_path, text, match):
    with pytest.raises(DataFileError, match=match) as info:
        read_data_file(_write(tmp_path, text)).number("a.m", "kg", lo=0.0)
    assert "x.toml" in str(info.value)


E = "{ value = %s, unit = '%s', origin = 'paper', source = 's' }"


@pytest.mark.parametrize("value, shape, lo, hi, match", [
    ("[1.0, 2.0]", (3,), None, None, r"must have shape \(3,\), got \(2,\)"),
    ("[[1.0, 2.0], [3.0, 4.0]]", (4,), None, None, r"must have shape \(4,\), got \(2, 2\)"),
    ("[1.0, -2.0, 3.0]", (3,), 0.0, None, r"outside the allowed range \[0.0, inf\] m: \[-2.\]"),
    ("[1.0, 2.0, 30.0]", (3,), None, 10.0, r"outside the allowed range \[-inf, 10.0\] m: \[30.\]"),
    ("[1.0, nan, 3.0]", (3,), None, None, "outside the allowed range"),
    ("['a', 'b', 'c']", (3,), None, None, "must be numeric"),
])
def test_array_getter_checks_shape_range_and_type(tmp_path, value, shape, lo, hi, match):
    d = read_data_file(_write(tmp_path, "[a]\nm = " + E % (value, "m") + "\n"))
    with pytest.raises(DataFileError, match=match) as info:
        d.array("a.m", "m", shape, lo, hi)
    assert "x.toml" in str(info.value) and "'a.m'" in str(info.value)


def test_array_at_the_bounds_is_accepted_and_read_only(tmp_path):
    d = read_data_file(_write(tmp_path, "[a]\nm = " + E % ("[0.0, 0.5, 1.0]", "m") + "\n"))
    a = d.array("a.m", "m", (3,), 0.0, 1.0)  # closed interval [lo, hi]
    assert a.tolist() == [0.0, 0.5, 1.0] and not a.flags.writeable


@pytest.mark.parametrize("value, match", [("true", "must be a number, got True"), ("'3'", "must be a number"),
                                          ("[1.0]", "must be a number")])
def test_number_getter_rejects_booleans_strings_and_arrays(tmp_path, value, match):
    d = read_data_file(_write(tmp_path, "[a]\nm = " + E % (value, "kg") + "\n"))
    with pytest.raises(DataFileError, match=match):
        d.number("a.m", "kg")


def test_number_bounds_are_inclusive_and_hi_is_checked(tmp_path):
    d = read_data_file(_write(tmp_path, "[a]\nm = " + E % ("2", "kg") + "\n"))
    assert d.number("a.m", "kg", 2.0, 2.0) == 2.0 and isinstance(d.number("a.m", "kg"), float)
    with pytest.raises(DataFileError, match=r"'a.m' = 2 kg is outside the allowed range \[-inf, 1.5\] kg"):
        d.number("a.m", "kg", hi=1.5)


def test_string_getter(tmp_path):
    d = read_data_file(_write(tmp_path, "[a]\ns = " + E % ("'candidate'", "-") + "\nn = " + E % ("1.0", "-") + "\n"))
    assert d.string("a.s", ("candidate", "palm_up")) == "candidate"
    with pytest.raises(DataFileError, match=r"'a.s' = 'candidate' is not one of \('palm_up',\)"):
        d.string("a.s", ("palm_up",))
    with pytest.raises(DataFileError, match="'a.n' must be a string, got 1.0"):
        d.string("a.n")


@pytest.mark.parametrize("text, match", [
    ("[a]\nm = { value = 1.0, unit = 'kg', origin = 'paper', source = 's', note = 'x' }\n",
     r"'a.m' has unknown fields \['note'\]"),
    ("[a]\nm = { value = 1.0, unit = 'kg', origin = 'paper', source = '  ' }\n", "'a.m' has an empty source"),
    ("m = 1.0\n", "'m' must be a table with value, unit, origin, source"),
    ("[a]\nm = { value = 1.0, origin = 'paper', source = 's' }\n", r"'a.m' lacks \['unit'\]"),
])
def test_entry_structure_is_checked_on_reading(tmp_path, text, match):
    with pytest.raises(DataFileError, match=match) as info:
        read_data_file(_write(tmp_path, text))
    assert "x.toml" in str(info.value)


def test_nested_tables_flatten_to_dotted_keys_in_file_order(tmp_path):
    d = read_data_file(_write(tmp_path, "[a.b]\nz = " + E % ("1", "1") + "\n[a]\ny = " + E % ("2", "1") + "\n"))
    assert d.keys() == ["a.b.z", "a.y"] and d.keys("a.b.") == ["a.b.z"]
    assert "a.b.z" in d and "a.b" not in d
    assert (d.entries["a.y"].origin, d.entries["a.y"].source) == ("paper", "s")


def test_missing_files_are_data_file_errors(tmp_path, monkeypatch):
    with pytest.raises(DataFileError, match="data file not found"):
        read_data_file(tmp_path / "absent.toml")
    monkeypatch.setenv("SERVELIB_DATA", str(tmp_path))
    with pytest.raises(DataFileError, match="absent.toml: data file not found"):
        load("absent")


def test_load_rereads_a_file_that_changed(tmp_path, monkeypatch):
    import os

    monkeypatch.setenv("SERVELIB_DATA", str(tmp_path))
    p = tmp_path / "y.toml"
    p.write_text("[a]\nm = " + E % ("1.0", "kg") + "\n")
    assert load("y").number("a.m", "kg") == 1.0
    p.write_text("[a]\nm = " + E % ("2.0", "kg") + "\n")
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a later mtime, whatever the clock's step
    assert load("y").number("a.m", "kg") == 2.0


@pytest.mark.parametrize("name, table, match", [
    ("aero", "ball2", r"aero.toml: unknown table \[ball2\]; the tables of aero.toml are model, "),
    ("ball", "limts", r"ball.toml: unknown table \[limts\] \(did you mean \[limits\]\?\)"),
    ("literature", "reid2070", r"literature.toml: unknown table \[reid2070\] \(did you mean \[reid2007\]\?\)"),
])
def test_a_misspelled_table_is_refused_naming_file_and_table(data_copy, name, table, match):
    from servelib.aero.coefficients import AeroParams, BallParams

    path = data_copy / f"{name}.toml"
    good = path.read_text()
    path.write_text(good + f'\n[{table}]\nmass = {{ value = 0.058, unit = "kg", origin = "assumption", source = "s" }}\n')
    with pytest.raises(DataFileError, match=match):
        load(name)
    if name in ("aero", "ball"):  # what a stage sees
        with pytest.raises(DataFileError, match=match):
            (AeroParams if name == "aero" else BallParams).from_data()
    path.write_text(good)
    assert load(name).path == path  # the fix: the file loads again


def test_every_parameter_file_declares_exactly_its_tables():
    """Each data/*.toml that holds inputs has its tables declared (so a new file or table cannot
    go unchecked), and no declaration names a file that is not there."""
    import tomllib
    from pathlib import Path

    from servelib.params import NON_PARAMETER_FILES, TABLES

    files = sorted(p for p in (Path(__file__).resolve().parent.parent / "data").glob("*.toml")
                   if p.name not in NON_PARAMETER_FILES)
    root = Path(__file__).resolve().parent.parent
    assert sorted([p.stem for p in files] + ["chains"]) == sorted(TABLES)
    for p in files:
        assert set(tomllib.loads(p.read_text())) <= set(TABLES[p.stem]), p.name
        load(p.stem)
    for p in sorted((root / "data" / "chains").glob("*.toml")):   # every chain file: the tables of "chains"
        assert set(tomllib.loads(p.read_text())) <= set(TABLES["chains"]), p.name
        load(f"chains/{p.stem}")
    for p in sorted((root / "tests" / "data" / "chains").glob("*.toml")):
        assert set(tomllib.loads(p.read_text())) <= set(TABLES["chains"]), p.name


def test_a_data_folder_with_a_key_no_code_reads_is_refused_naming_it(tmp_path, monkeypatch):
    # A misspelled optional key would be silently never read; a key added below a table the code
    # enumerates (a new uncertain input's neighbour table, a convention) is allowed.
    import shutil

    from servelib.errors import DataFileError
    from servelib.params import load

    root = Path(__file__).resolve().parent.parent
    data = tmp_path / "data"
    shutil.copytree(root / "data", data)
    monkeypatch.setenv("SERVELIB_DATA", str(data))
    f = data / "ball.toml"
    text = f.read_text()
    assert load("ball").number("ball.mass", "kg") > 0  # the copy itself is accepted
    f.write_text(text.replace("[ball]\n", '[ball]\nmas = { value = 0.058, unit = "kg", origin = "assumption", '
                                          'source = "a typo" }\n', 1))
    with pytest.raises(DataFileError) as exc:
        load("ball")
    assert "ball.toml" in str(exc.value) and "'ball.mas'" in str(exc.value) and "did you mean 'ball.mass'" in str(exc.value)
    f.write_text(text)
    k = data / "kinematics.toml"
    src = k.read_text()
    i = src.index("[convention.")
    j = src.index("\n[", i + 1)
    block = src[i:j].replace("[convention.", "[convention.my_copy_of_", 1)
    k.write_text(src + "\n" + block + "\n")
    assert any(key.startswith("convention.my_copy_of_") for key in load("kinematics").entries)


def test_a_misspelled_table_of_a_chain_file_is_refused(data_copy):
    path = data_copy / "chains" / "arm14.toml"
    path.write_text(path.read_text().replace("[presentation]", "[presentaton]"))
    with pytest.raises(DataFileError, match="presentaton"):
        load("chains/arm14")
