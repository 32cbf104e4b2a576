"""The import rule of the project's layout, checked by reading every import of every module.

Every ``import`` and ``from ... import`` statement anywhere in a module counts (at the top, inside
functions, under ``TYPE_CHECKING``), absolute and relative alike (a relative import is resolved
against the module's own package), and ``from package import name`` counts as an import of
``package.name`` when that is a module. Each module belongs to a layer (its folder); a layer may
import only the layers listed for it, nothing imports ``tdc_hil.cli`` (but ``tdc_hil.__main__``), the
pure control laws touch no clock, bus, process or file, and there are no cycles, neither between
modules nor between layers.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

PACKAGES = ("tdc_hil", "firmware_sim", "benchmarks")

# layer -> the layers it may import (its own always)
ALLOWED: dict[str, set[str]] = {
    "version": set(),
    "errors": set(),
    "host": {"errors"},
    "config": {"errors"},
    "wire": {"errors", "config", "host"},
    "laws": {"errors", "config"},
    "logs": {"errors", "config", "wire", "laws", "host", "version"},
    "firmware_sim": {"errors", "config", "wire", "laws", "host"},
    "loop": {"errors", "config", "wire", "laws", "host", "logs", "firmware_sim", "version"},
    "study": {"errors", "config", "wire", "laws", "host", "logs", "loop", "version"},
    "api": {"errors", "config", "wire", "laws", "host", "logs", "loop", "study", "version"},
    "cli": {"errors", "config", "wire", "laws", "host", "logs", "loop", "study", "firmware_sim", "version", "api"},
    "main": {"cli"},
    "benchmarks": {"errors", "config", "wire", "laws", "host", "logs", "loop", "study", "firmware_sim", "version",
                   "api"},
}
LAWS_MAY_NOT_USE = {"time", "socket", "os", "io", "threading", "subprocess", "select", "can", "mcap", "signal",
                    "multiprocessing", "asyncio", "pathlib", "shutil", "tempfile"}


@dataclass(frozen=True)
class Import:
    module: str      # the importing module
    target: str      # the imported module (resolved, absolute)
    line: int


def module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules(root: Path) -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        base = root / pkg
        if base.is_dir():
            for path in sorted(base.rglob("*.py")):
                out[module_name(root, path)] = path
    return out


def imports_of(root: Path, path: Path, known: Iterable[str]) -> list[Import]:
    """Every import in ``path``, resolved to absolute module names."""
    known = set(known)
    name = module_name(root, path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [Import(name, alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                target = ".".join([*base, *([node.module] if node.module else [])])
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                out.append(Import(name, sub if sub in known else target, node.lineno))
    return out


def layer_of(module: str) -> str | None:
    """The layer of one of our modules (None for a third-party or standard module)."""
    parts = module.split(".")
    if parts[0] in ("firmware_sim", "benchmarks"):
        return parts[0]
    if parts[0] != "tdc_hil":
        return None
    if len(parts) == 1:
        return "api"
    head = parts[1]
    if head == "__main__":
        return "main"
    return head


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one member (or a self-loop): the cycles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, ()):
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def check(root: Path) -> list[str]:
    """Every violation of the layout's import rule under ``root`` (empty: the rule holds)."""
    mods = modules(root)
    problems: list[str] = []
    module_graph: dict[str, set[str]] = {m: set() for m in mods}
    layer_graph: dict[str, set[str]] = {}
    for mod, path in mods.items():
        src_layer = layer_of(mod)
        assert src_layer is not None
        for imp in imports_of(root, path, mods):
            top = imp.target.split(".")[0]
            where = f"{path.relative_to(root)}:{imp.line}"
            if src_layer == "laws" and top in LAWS_MAY_NOT_USE:
                problems.append(f"{where}: the pure laws import {imp.target}")
            dst_layer = layer_of(imp.target)
            if dst_layer is None:
                continue
            if imp.target in mods and imp.target != mod:
                module_graph[mod].add(imp.target)
            if dst_layer == src_layer:
                continue
            layer_graph.setdefault(src_layer, set()).add(dst_layer)
            if dst_layer == "cli" and src_layer != "main":
                problems.append(f"{where}: {mod} imports the command line ({imp.target}); nothing may")
            elif dst_layer not in ALLOWED.get(src_layer, set()):
                problems.append(f"{where}: {mod} ({src_layer}) imports {imp.target} ({dst_layer}), "
                                f"which {src_layer} may not")
        if src_layer == "laws":
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "open":
                    problems.append(f"{path.relative_to(root)}:{node.lineno}: the pure laws open a file")
    for cycle in _cycles(module_graph):
        problems.append(f"import cycle between modules: {' -> '.join(cycle)}")
    for cycle in _cycles(layer_graph):
        problems.append(f"import cycle between layers: {' -> '.join(cycle)}")
    return problems
