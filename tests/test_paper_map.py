"""docs/paper_map.md covers every label of the paper and names only code and tests that exist.

The paper's labels are stored in ``tests/data/paper_labels.txt`` (with the sha256 of the
``paper.tex`` they were extracted from), because the paper itself is not part of the repository
and carries no licence that would allow copying it.  Regenerate the list after a change of the
paper with ``python tests/test_paper_map.py --write [PATH/TO/paper.tex]``.

What fails:

* a label of the paper without a row (or, for a section, a heading) in the map;
* a backticked ``package.module.name`` in the map that does not import or has no such
  attribute (packages ``passivity_cert``, ``sim``, ``experiments``, ``paper_figs``);
* a backticked ``tests/test_x.py::test_name`` whose file has no such function;
* a backticked certificate check id that ``passivity_cert.certify.CHECK_IDS`` does not have;
* a row that is neither "not implemented: <why>" nor names at least one code object and one
  test;
* a link to a note of docs/paper_notes.md that does not exist.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import re
import sys
from functools import cache
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
MAP = ROOT / "docs" / "paper_map.md"
NOTES = ROOT / "docs" / "paper_notes.md"
LABELS = TESTS / "data" / "paper_labels.txt"
PAPER = ROOT.parent / "shared" / "paper" / "paper.tex"   # only where the shared folder exists

PACKAGES = ("passivity_cert", "sim", "experiments", "paper_figs")
CODE = re.compile(r"`((?:" + "|".join(PACKAGES) + r")(?:\.[A-Za-z_]\w*)+)`")
TEST_REF = re.compile(r"`(tests/[\w/]+\.py)((?:::\w+)+)`")
NOTE_REF = re.compile(r"\]\(paper_notes\.md#[\w-]+\)")
NOTE_NUMBER = re.compile(r"\[#(\d+)\]\(paper_notes\.md")
NOT_IMPLEMENTED = "not implemented:"

_LATEX_COMMENT = re.compile(r"(?<!\\)%.*")
_LATEX_TOKEN = re.compile(r"\\(begin|end)\{([^}]*)\}|\\label\{([^}]*)\}")


# --------------------------------------------------------------------------- the paper's labels
def extract_labels(tex: str) -> list[tuple[str, str, int]]:
    """(label, innermost environment, line) of every ``\\label`` outside comments, in order.

    A label after ``\\section`` or ``\\subsection`` sits in ``document``; the environment is
    the innermost ``\\begin`` open at the label (``equation``, ``align``, ``thm``, ``assum``,
    ``defn``, ``figure``, ...).
    """
    stack: list[str] = []
    found = []
    for number, line in enumerate(tex.splitlines(), 1):
        for m in _LATEX_TOKEN.finditer(_LATEX_COMMENT.sub("", line)):
            if m.group(1) == "begin":
                stack.append(m.group(2))
            elif m.group(1) == "end":
                if stack:
                    stack.pop()
            else:
                found.append((m.group(3), stack[-1] if stack else "-", number))
    return found


def label_file_text(tex_bytes: bytes, source: str) -> str:
    """The content of ``tests/data/paper_labels.txt`` for the given paper."""
    digest = hashlib.sha256(tex_bytes).hexdigest()
    rows = extract_labels(tex_bytes.decode("utf-8"))
    head = [
        "# Labels of the paper's LaTeX source, one per line: label, environment, line.",
        f"# source: {source}",
        f"# sha256: {digest}",
        "# extracted by tests/test_paper_map.py (extract_labels: every \\label{...} outside",
        "# comments, with the innermost \\begin{...} environment open at it); regenerate with",
        "#   python tests/test_paper_map.py --write PATH/TO/paper.tex",
    ]
    return "\n".join(head + [f"{label}\t{env}\t{line}" for label, env, line in rows]) + "\n"


def stored_labels() -> list[str]:
    rows = [ln.split("\t") for ln in LABELS.read_text(encoding="utf-8").splitlines()
            if ln.strip() and not ln.startswith("#")]
    assert all(len(r) == 3 for r in rows), f"{LABELS}: expected label<TAB>env<TAB>line rows"
    return [r[0] for r in rows]


# ------------------------------------------------------------------------------ the map's rows
def table_rows(text: str) -> list[list[str]]:
    """Body rows only: a table's first line (its header) and its rule are not rows."""
    rows, in_table, header_seen = [], False, False
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped.startswith("|"):
            in_table, header_seen = False, False
            continue
        if not in_table:
            in_table, header_seen = True, False         # this line is the header
            continue
        if not header_seen and re.fullmatch(r"\|[\s:|-]+\|", stripped):
            header_seen = True
            continue
        rows.append([c.strip() for c in re.split(r"(?<!\\)\|", stripped)[1:-1]])
    return rows


def mapped_keys(text: str) -> set[str]:
    """Labels the map covers: the backticked first cell of a row, or a backticked label in a
    heading (the sections)."""
    keys = set()
    for cells in table_rows(text):
        keys.update(re.findall(r"`([^`]+)`", cells[0]))
    for line in text.splitlines():
        if line.startswith("#"):
            keys.update(re.findall(r"`([^`]+)`", line))
    return keys


@cache
def _functions_of(path: str) -> frozenset[str]:
    """``name`` and ``Class::name`` of every function of a test file."""
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    names = set()
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            names.add(node.name)
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    names.add(f"{node.name}::{item.name}")
    return frozenset(names)


def resolve(dotted: str) -> object:
    """Import the longest importable module prefix of ``dotted`` and getattr the rest."""
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError as exc:
            if exc.name is not None and not ".".join(parts[:i]).startswith(exc.name):
                raise                                   # a missing dependency, not our name
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr)                    # AttributeError: the name is gone
        return obj
    raise ModuleNotFoundError(dotted)


@pytest.fixture(scope="module")
def text() -> str:
    return MAP.read_text(encoding="utf-8")


# ------------------------------------------------------------------------------------- tests
def test_label_file_is_well_formed():
    labels = stored_labels()
    assert len(labels) == len(set(labels)), "duplicate labels in the stored list"
    assert re.search(r"^# sha256: [0-9a-f]{64}$", LABELS.read_text(encoding="utf-8"), re.M)
    assert {"eq:pinfnom", "A5", "th3", "eq:observer"} <= set(labels)


def test_every_label_of_the_paper_is_in_the_map(text):
    missing = [label for label in stored_labels() if label not in mapped_keys(text)]
    assert not missing, f"labels of the paper missing from {MAP.name}: {missing}"


def test_every_row_is_a_label_of_the_paper_or_says_it_has_none(text):
    labels = set(stored_labels())
    for cells in table_rows(text):
        keys = re.findall(r"`([^`]+)`", cells[0])
        assert keys or "no label" in cells[0], f"row without a label: {cells[0]!r}"
        unknown = [k for k in keys if k not in labels]
        assert not unknown, f"{unknown} are not labels of the paper (row {cells[0]!r})"


def test_every_named_code_object_exists(text):
    names = sorted(set(CODE.findall(text)))
    assert len(names) > 30
    gone = []
    for name in names:
        try:
            resolve(name)
        except (ImportError, AttributeError) as exc:
            gone.append(f"{name} ({type(exc).__name__}: {exc})")
    assert not gone, f"{MAP.name} names code that does not exist: {gone}"


def test_every_named_test_exists(text):
    refs = sorted(set(TEST_REF.findall(text)))
    assert len(refs) > 30
    gone = []
    for path, name in refs:
        if not (ROOT / path).is_file():
            gone.append(f"{path} (no such file)")
        elif name[2:] not in _functions_of(path):
            gone.append(f"{path}{name}")
    assert not gone, f"{MAP.name} names tests that do not exist: {gone}"


def test_every_named_check_id_exists(text):
    from passivity_cert.certify import CHECK_IDS

    header = next(line for line in text.splitlines() if line.startswith("| label"))
    column = [c.strip() for c in header.strip().split("|")[1:-1]].index("certificate check")
    named = {c for cells in table_rows(text) for c in re.findall(r"`([^`]+)`", cells[column])}
    assert named, "no certificate check named"
    unknown = sorted(named - set(CHECK_IDS))
    assert not unknown, f"{MAP.name} names check ids that passivity_cert.certify lacks: {unknown}"


def test_every_row_is_mapped_or_says_why_not(text):
    for cells in table_rows(text):
        row = " | ".join(cells)
        if NOT_IMPLEMENTED in row:
            reason = row.split(NOT_IMPLEMENTED, 1)[1].strip(" |")
            assert len(reason) > 10, f"'not implemented' without a reason: {cells[0]}"
        else:
            assert CODE.search(row), f"row names no code and is not 'not implemented': {cells[0]}"
            assert TEST_REF.search(row), f"row names no test: {cells[0]}"


def test_linked_notes_exist(text):
    headings = set(re.findall(r"^## (\d+)\.", NOTES.read_text(encoding="utf-8"), re.M))
    linked = set(NOTE_NUMBER.findall(text))
    assert linked, "no note of docs/paper_notes.md linked"
    assert len(NOTE_NUMBER.findall(text)) == len(NOTE_REF.findall(text)), \
        "a link to paper_notes.md without a note number ([#N](paper_notes.md#...))"
    missing = sorted(linked - headings, key=int)
    assert not missing, f"notes linked from {MAP.name} but absent from {NOTES.name}: {missing}"


def test_stored_labels_match_the_paper_where_it_is_available():
    """The stored list is the paper's (only where ../shared/paper/paper.tex exists)."""
    if not PAPER.is_file():
        pytest.skip(f"the paper's source is not at {PAPER} (outside the repository)")
    stored = LABELS.read_text(encoding="utf-8")
    digest = hashlib.sha256(PAPER.read_bytes()).hexdigest()
    assert f"# sha256: {digest}" in stored, "paper.tex changed: regenerate the label list"
    assert [row[0] for row in extract_labels(PAPER.read_text(encoding="utf-8"))] \
        == stored_labels()


def _main(argv: list[str]) -> int:
    if argv[:1] != ["--write"] or len(argv) > 2:
        print("usage: python tests/test_paper_map.py --write [PATH/TO/paper.tex]")
        return 2
    paper = Path(argv[1]) if len(argv) == 2 else PAPER
    LABELS.write_text(label_file_text(paper.read_bytes(), "../shared/paper/paper.tex"),
                      encoding="utf-8")
    print(f"wrote {LABELS} ({len(stored_labels())} labels)")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
