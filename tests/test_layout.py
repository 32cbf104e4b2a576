"""The layout's import rule holds on the tree, and the check catches each kind of violation."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import layout_rules
import pytest
from conftest import ROOT


def test_the_tree_keeps_the_import_rule() -> None:
    assert layout_rules.check(ROOT) == []


def test_every_package_says_its_job_and_its_import_rule() -> None:
    """Each package's docstring states its rule, and the rule's first clause (up to ``;`` or ``.``)
    names exactly the layers ``layout_rules.ALLOWED`` lets it import."""
    for pkg in ("config", "wire", "host", "laws", "loop", "logs", "study"):
        doc = (ROOT / "tdc_hil" / pkg / "__init__.py").read_text()
        assert doc.startswith('"""') and "Import rule:" in doc, pkg
        rule = re.split(r"[;.]", doc.split("Import rule:", 1)[1], maxsplit=1)[0]
        assert set(re.findall(r"``(\w+)``", rule)) - {pkg} == layout_rules.ALLOWED[pkg], (pkg, rule)


def test_the_drive_package_says_its_job_and_its_import_rule() -> None:
    """firmware_sim's docstring states its rule as the others do, and the sentence names exactly the layers
    ``layout_rules.ALLOWED["firmware_sim"]`` allows (as ``name``, up to the sentence's first period)."""
    doc = (ROOT / "firmware_sim" / "__init__.py").read_text()
    assert doc.startswith('"""') and "Import rule:" in doc, "firmware_sim/__init__.py states no import rule"
    rule = doc.split("Import rule:", 1)[1].split(".", 1)[0]
    assert set(re.findall(r"``(\w+)``", rule)) - {"firmware_sim"} == layout_rules.ALLOWED["firmware_sim"], rule


# ------------------------------------------------------------------ the README's Layout section
_TOKEN = re.compile(r"(?<![\w./-])(?P<dir>(?:[\w-]+/)+)(?![\w-])(?P<open>\s*\()?"
                    r"|(?<![\w./-])(?P<mod>(?:[\w-]+/)*[\w-]+\.py)(?![\w-])"
                    r"|(?P<paren>[()])")


def _layout_section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text.split("\n## Layout\n", 1)[1].split("\n## ", 1)[0]


def _layout_listing() -> list[str]:
    block = _layout_section().split("```\n", 2)
    assert len(block) == 3, "the Layout section has no listing (a ``` block)"
    return block[1].splitlines()


def listed_paths(lines: list[str], root: Path) -> set[Path]:
    """Every path the listing names. A line at column 0 starts a top-level entry (its first word a path
    from the root), one at column 2 an entry inside it (a ``NAME.py`` or ``NAME/``), a deeper one
    continues the entry; in an entry, a ``NAME.py`` or ``NAME/`` is in the entry's folder, and a name
    inside the parentheses that follow ``DIR/`` is in ``DIR``."""
    entries: list[tuple[Path, str]] = []   # (the folder the entry's names are in, its text)
    found: set[Path] = set()
    top = root
    for line in lines:
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip(" "))
        head, _, rest = line.strip().partition(" ")
        if indent == 0:
            top = root / head
            found.add(top)
            entries.append((top, rest))
        elif indent == 2:
            path = top / head
            found.add(path)
            entries.append((path if head.endswith("/") else top, rest))
        else:
            assert entries, line
            base, text = entries[-1]
            entries[-1] = (base, f"{text} {line.strip()}")
    for base, text in entries:
        scopes = [(base, 0)]
        depth = 0
        for m in _TOKEN.finditer(text):
            if m["paren"] == "(":
                depth += 1
            elif m["paren"] == ")":
                if len(scopes) > 1 and scopes[-1][1] == depth:
                    scopes.pop()
                depth -= 1
            elif m["dir"]:
                path = scopes[-1][0] / m["dir"]
                found.add(path)
                if m["open"]:
                    depth += 1
                    scopes.append((path, depth))
            else:
                found.add(scopes[-1][0] / m["mod"])
    return {Path(str(p).rstrip("/")) for p in found}


def test_the_layout_listing_names_every_module_and_only_what_exists() -> None:
    listed = listed_paths(_layout_listing(), ROOT)
    missing = sorted(str(p.relative_to(ROOT)) for p in listed if not p.exists())
    assert not missing, f"the README's Layout section names what does not exist: {missing}"
    wanted = set()
    for pkg in ("tdc_hil", "firmware_sim"):
        for path in (ROOT / pkg).rglob("*.py"):
            if "__pycache__" in path.parts:
                continue
            wanted.add(path.parent if path.name == "__init__.py" else path)
    unnamed = sorted(str(p.relative_to(ROOT)) for p in wanted - listed)
    assert not unnamed, f"the README's Layout section does not name: {unnamed}"


def test_the_parser_of_the_listing_resolves_names_in_their_folders(tmp_path: Path) -> None:
    lines = ["pkg/", "  a.py            one (imports b.py)", "  sub/            x.py, deep/ (y.py (z), w.py), v.py",
             "                    u.py, and/or the rest", "other/            top.py; docs/more/"]
    assert listed_paths(lines, tmp_path) == {tmp_path / p for p in (
        "pkg", "pkg/a.py", "pkg/b.py", "pkg/sub", "pkg/sub/x.py", "pkg/sub/deep", "pkg/sub/deep/y.py",
        "pkg/sub/deep/w.py", "pkg/sub/v.py", "pkg/sub/u.py", "other", "other/top.py", "other/docs/more")}


def test_the_layer_table_is_the_import_rule() -> None:
    """Each row of the Layout section's table allows exactly what ``layout_rules.ALLOWED`` allows, every
    layer has its row, and every layer imports only layers of the rows above it. "everything but ``x``"
    is every layer of tdc_hil and firmware_sim (not ``__main__`` or ``benchmarks``) but ``x`` and the
    row's own; parenthesised text is commentary."""
    allowed = layout_rules.ALLOWED
    ours = set(allowed) - {"main", "benchmarks"}
    rows: dict[str, set[str]] = {}
    order: list[str] = []
    for line in _layout_section().splitlines():
        if not line.startswith("| `"):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        layers = [("main" if n == "__main__" else n) for n in re.findall(r"`(\w+)`", cells[0])]
        rule = re.sub(r"\([^)]*\)", "", cells[1])
        named = {("main" if n == "__main__" else n) for n in re.findall(r"`(\w+)`", rule)}
        if rule.strip().startswith("nothing of ours"):
            may: set[str] = set()
        elif rule.strip().startswith("everything"):
            may = ours - named - set(layers)
        else:
            may = named
        for layer in layers:
            assert layer not in rows, f"two rows for {layer}"
            rows[layer] = may
            order.append(layer)
    assert set(rows) == set(allowed), set(rows) ^ set(allowed)
    for layer, may in rows.items():
        assert may == allowed[layer], (layer, sorted(may ^ allowed[layer]))
        above = set(order[: order.index(layer)])
        assert may <= above, f"{layer} imports {sorted(may - above)}, which are not above it in the table"


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    """A minimal copy of the layout with the given modules."""
    base = {"tdc_hil/__init__.py": "", "tdc_hil/errors.py": "", "tdc_hil/cli.py": "",
            "tdc_hil/laws/__init__.py": "", "tdc_hil/loop/__init__.py": "", "tdc_hil/logs/__init__.py": "",
            "tdc_hil/wire/__init__.py": "", "tdc_hil/study/__init__.py": "", "tdc_hil/loop/controller.py": "",
            "tdc_hil/logs/reader.py": "", "firmware_sim/__init__.py": ""}
    for rel, text in {**base, **files}.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    return tmp_path


@pytest.mark.parametrize("files, expected", [
    # a relative import from a law into the loop (the hole the old test had)
    ({"tdc_hil/laws/bad.py": "from ..loop.controller import X\n"}, "tdc_hil.laws.bad (laws) imports tdc_hil.loop"),
    # the same, absolute and inside a function
    ({"tdc_hil/wire/bad.py": "def f():\n    import tdc_hil.logs.reader\n"}, "(wire) imports tdc_hil.logs.reader"),
    # `from package import module`
    ({"tdc_hil/logs/bad.py": "from tdc_hil.loop import controller\n"}, "imports tdc_hil.loop.controller (loop)"),
    # the drive importing the controller's loop
    ({"firmware_sim/bad.py": "from tdc_hil.loop.controller import X\n"}, "(firmware_sim) imports tdc_hil.loop"),
    # nothing imports the command line
    ({"tdc_hil/study/bad.py": "from tdc_hil import cli\n"}, "imports the command line"),
    # the laws touch no clock or file
    ({"tdc_hil/laws/bad.py": "import time\n"}, "the pure laws import time"),
    ({"tdc_hil/laws/bad.py": "def f():\n    return open('x')\n"}, "the pure laws open a file"),
    # a cycle inside one layer
    ({"tdc_hil/study/a.py": "from tdc_hil.study import b\n", "tdc_hil/study/b.py": "from . import a\n"},
     "import cycle between modules: tdc_hil.study.a -> tdc_hil.study.b"),
])
def test_the_check_catches_a_planted_violation(tmp_path: Path, files: dict[str, str], expected: str) -> None:
    problems = layout_rules.check(_tree(tmp_path, files))
    assert any(expected in p for p in problems), problems


def test_the_check_passes_a_clean_planted_tree(tmp_path: Path) -> None:
    files = {"tdc_hil/loop/ok.py": "from tdc_hil.laws import x\nfrom ..logs.reader import y\n",
             "tdc_hil/study/ok.py": "from tdc_hil.loop.controller import z\n"}
    assert layout_rules.check(_tree(tmp_path, files)) == []
