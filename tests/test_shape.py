"""The shape of the code (issue 12, STYLE.md "Code shape"), read from the source so that it holds
after later issues too: new code lands in modules of the same kind, split where the concepts split.

The measures, stated once:

* a module's length is its number of physical lines (``len(text.splitlines())``, blank lines,
  comments and docstrings included);
* a function's length is ``end_lineno - first_line + 1`` of its ``def`` node (ast), where
  ``first_line`` is its first decorator's line when it has one, else the ``def`` line: the
  signature, docstring, body, comments and blank lines inside it, nested functions included
  (a nested function is also measured on its own);
* every module under ``stereoloc/``, every ``def`` and ``async def`` (methods included).
"""
from __future__ import annotations

import ast
from pathlib import Path


import stereoloc

PKG = Path(stereoloc.__file__).parent
MAX_MODULE_LINES = 700
MAX_ORCHESTRATION_LINES = 500          # stereoloc/localisation.py: the orchestration only
MAX_FUNCTION_LINES = 100

#: Offenders today in files this branch does not own, with the owner who splits them; the
#: coordinator removes each entry once the split is merged. An entry that no longer offends
#: fails the test (so the list only shrinks).
KNOWN_LONG_MODULES: dict[str, str] = {}
KNOWN_LONG_FUNCTIONS = {
}


def _modules():
    return sorted(PKG.rglob("*.py"))


def _rel(path: Path) -> str:
    return path.relative_to(PKG).as_posix()


def module_lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def function_lengths(path: Path) -> list[tuple[str, int, int]]:
    """``(name, first_line, length)`` of every function in ``path``, measured as the module
    docstring says."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            out.append((node.name, first, node.end_lineno - first + 1))
    return out


def test_the_measure_counts_the_whole_def(tmp_path):
    """The function measure includes decorators, the docstring and blank lines of the body."""
    src = tmp_path / "m.py"
    src.write_text('@staticmethod\ndef f(a):\n    """Doc.\n\n    More.\n    """\n\n    return a\n\n\nx = 1\n')
    assert function_lengths(src) == [("f", 1, 8)]
    assert module_lines(src) == 11


def test_no_module_over_the_limit():
    long = {_rel(p): module_lines(p) for p in _modules() if module_lines(p) > MAX_MODULE_LINES}
    new = {k: v for k, v in long.items() if k not in KNOWN_LONG_MODULES}
    assert not new, f"modules over {MAX_MODULE_LINES} lines (split where the concepts split): {new}"
    stale = set(KNOWN_LONG_MODULES) - set(long)
    assert not stale, f"no longer over the limit: remove from KNOWN_LONG_MODULES: {stale}"


def test_localisation_is_only_the_orchestration():
    n = module_lines(PKG / "localisation.py")
    assert n < MAX_ORCHESTRATION_LINES, f"stereoloc/localisation.py has {n} lines"


def test_no_function_over_the_limit():
    long = {}
    for p in _modules():
        for name, first, length in function_lengths(p):
            if length > MAX_FUNCTION_LINES:
                long[(_rel(p), name)] = (first, length)
    new = {k: v for k, v in long.items() if k not in KNOWN_LONG_FUNCTIONS}
    assert not new, (f"functions over {MAX_FUNCTION_LINES} lines ((file, name): (line, length)): "
                     f"{new}")
    stale = set(KNOWN_LONG_FUNCTIONS) - set(long)
    assert not stale, f"no longer over the limit: remove from KNOWN_LONG_FUNCTIONS: {stale}"


def test_the_allow_lists_only_name_real_files():
    names = set(KNOWN_LONG_MODULES) | {f for f, _ in KNOWN_LONG_FUNCTIONS}
    missing = sorted(f for f in names if not (PKG / f).is_file())
    assert not missing, f"allow-list names files that do not exist: {missing}"
