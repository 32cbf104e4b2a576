"""The layout's import rule holds on the tree, and the check catches each kind of violation."""

from __future__ import annotations

import textwrap
from pathlib import Path

import layout_rules
import pytest
from conftest import ROOT


def test_the_tree_keeps_the_import_rule() -> None:
    assert layout_rules.check(ROOT) == []


def test_every_package_says_its_job_and_its_import_rule() -> None:
    for pkg in ("config", "wire", "host", "laws", "loop", "logs", "study"):
        doc = (ROOT / "tdc_hil" / pkg / "__init__.py").read_text()
        assert doc.startswith('"""') and "Import rule" in doc, pkg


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
