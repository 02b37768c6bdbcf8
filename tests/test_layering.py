"""The arrows between stereoloc's layers (docs/api.md, STYLE.md), read from the source with ast:
every ``import`` and ``from ... import``, at module level or inside a function (a lazy import
is still an arrow).

* a stage (any module outside ``cli``, ``io`` and ``plots``) never imports ``cli``, ``io`` or
  ``plots``: it takes arrays and values, reading/writing/drawing is done around it;
* ``io`` never imports ``plots`` (figures are drawn by plots and written by io);
* no cycle between subpackages (``cli``, ``io``, ``plots``, ``sim``, ``detectors``, ...).
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

import stereoloc

PKG = Path(stereoloc.__file__).parent
#: The entry points: they import the CLI by design.
ENTRY_POINTS = {"stereoloc", "stereoloc.__main__"}
#: Layers that do I/O, drawing or the command line; everything else is a stage or a value.
OUTER = {"cli", "io", "plots"}

#: Arrows that break the rules today (none: keep it that way).
KNOWN_EXCEPTIONS: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """Absolute names of the stereoloc modules (or objects in them) that ``path`` imports."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.add(target)
            out.update(f"{target}.{a.name}" for a in node.names if a.name != "*")
    return {t for t in out if t == "stereoloc" or t.startswith("stereoloc.")}


def _layer(module: str) -> str:
    """``cli``, ``io``, ``plots``, another subpackage's name, ``core`` (a top-level module) or
    ``stereoloc`` (the package itself)."""
    parts = module.split(".")
    if len(parts) == 1:
        return "stereoloc"
    return parts[1] if (PKG / parts[1]).is_dir() else "core"


@functools.lru_cache(maxsize=None)
def _edges() -> frozenset[tuple[str, str]]:
    edges = set()
    for path in PKG.rglob("*.py"):
        src = _module_name(path)
        edges.update((src, dst) for dst in _imports(path))
    return frozenset(edges)


@functools.lru_cache(maxsize=None)
def _owner(dst: str) -> str:
    """The module an imported name belongs to (``stereoloc.plots.calibration.plot_coverage`` ->
    ``stereoloc.plots.calibration``), for matching KNOWN_EXCEPTIONS."""
    mod = dst
    while mod.count(".") > 1 and not ((PKG.parent / mod.replace(".", "/")).with_suffix(".py").is_file()
                                      or (PKG.parent / mod.replace(".", "/")).is_dir()):
        mod = mod.rpartition(".")[0]
    return mod


def _violations(rule) -> list[tuple[str, str]]:
    bad = set()
    for src, dst in _edges():
        if rule(src, dst) and (src, _owner(dst)) not in KNOWN_EXCEPTIONS:
            bad.add((src, _owner(dst)))
    return sorted(bad)


def test_the_walker_sees_imports():
    """The rules below pass because the arrows are right, not because none were found:
    relative, absolute and lazy (inside a function) imports are all seen."""
    edges = _edges()
    assert ("stereoloc.cli.board", "stereoloc.io.boardprint") in edges          # lazy, relative
    assert ("stereoloc.io.rig.dispatch", "stereoloc.io.rig.opencv") in edges    # module level
    assert ("stereoloc.io.rig.common", "stereoloc.rig") in edges               # three dots
    assert ("stereoloc.plots.board", "stereoloc.boardprint") in edges
    assert _layer("stereoloc.io.rig.opencv") == "io" and _layer("stereoloc.boardprint") == "core"
    assert _owner("stereoloc.plots.calibration.plot_coverage") == "stereoloc.plots.calibration"


def test_stages_never_import_cli_io_or_plots():
    def rule(src, dst):
        return (src not in ENTRY_POINTS and _layer(src) not in OUTER and _layer(src) != "stereoloc"
                and _layer(dst) in OUTER)

    assert _violations(rule) == []


def test_io_never_imports_plots():
    assert _violations(lambda src, dst: _layer(src) == "io" and _layer(dst) == "plots") == []


def test_no_cycle_between_subpackages():
    graph: dict[str, set[str]] = {}
    for src, dst in _edges():
        a, b = _layer(src), _layer(dst)
        if a != b and a not in ("core", "stereoloc") and b not in ("core", "stereoloc") \
                and (src, _owner(dst)) not in KNOWN_EXCEPTIONS:
            graph.setdefault(a, set()).add(b)
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(n):
        state[n] = 1
        path.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                raise AssertionError("import cycle between subpackages: "
                                     + " -> ".join(path[path.index(m):] + [m]))
            if m not in state:
                visit(m)
        path.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)
    assert "cli" in graph and "io" in graph["cli"]          # the graph is not empty
