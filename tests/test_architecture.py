"""No stage branches on a chain's name: what a chain can do and how it is shown is in its file
(data/chains/*.toml), so no string constant of the package's code equals a chain's name.
Docstrings and comments may name chains; messages may mention them inside longer text."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHAIN_FILES = sorted((ROOT / "data" / "chains").glob("*.toml")) + sorted(
    (ROOT / "tests" / "data" / "chains").glob("*.toml"))


def _docstrings(tree) -> set:
    """ids of the string constants that are docstrings (module, class, function) or bare string
    statements (attribute docstrings)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
            out.add(id(node.value))
    return out


def chain_name_constants(source: str, names) -> list:
    """``(line, value)`` of each string constant of ``source`` equal to one of ``names``, outside
    docstrings (comments are not in the syntax tree)."""
    tree = ast.parse(source)
    docs = _docstrings(tree)
    return [(node.lineno, node.value) for node in ast.walk(tree)
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs
            and node.value in names]


def test_the_scan_finds_a_name_and_skips_docstrings_and_comments():
    src = ('"""Module on paper12."""\n'
           'def f(model):\n'
           '    """paper12 here is prose."""\n'
           '    # arm14 in a comment\n'
           '    msg = "the chain arm14 has an elbow"\n'
           '    return model.name == "paper12" or model.name in ("arm7",)\n')
    assert chain_name_constants(src, {"paper12", "arm14", "arm7"}) == [(6, "paper12"), (6, "arm7")]


def test_chain_files_exist():
    names = {p.stem for p in CHAIN_FILES}
    assert {"paper12", "arm14", "arm7"} <= names


def test_no_chain_name_in_code():
    names = {p.stem for p in CHAIN_FILES}
    found = {str(path.relative_to(ROOT)): hits for path in sorted((ROOT / "servelib").rglob("*.py"))
             if (hits := chain_name_constants(path.read_text(encoding="utf-8"), names))}
    assert not found, (f"chain names in code (line, value): {found}; state the fact in the chain's file "
                       "(e.g. [presentation], chain.inputs) and read it from the ChainModel")
