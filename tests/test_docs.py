"""Every command in the docs and every example runs.

Fenced blocks in README.md and docs/*.md tagged ``bash``/``console``/``sh`` are run line by line,
in order, in one fresh folder per document (with the repo's ``calib/`` and ``examples/`` linked
in): lines starting with ``stereoloc`` run through the CLI in-process and must exit 0; lines
starting with ``python`` run in a subprocess; ``make`` lines are what CI itself runs and are
skipped; ``#`` comments are skipped. Blocks tagged ``python`` are executed in order in one
namespace per document. Tag a block ``text`` to show it without running it.
"""
from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / "README.md"] + sorted((REPO / "docs").glob("*.md"))
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
SHELL_TAGS = {"bash", "console", "sh", "shell"}


def blocks(path: Path):
    return [(m.group(1).lower(), m.group(2)) for m in FENCE.finditer(path.read_text())]


def shell_lines(text: str):
    """Logical lines of a shell block (backslash continuations joined, prompts stripped)."""
    joined = re.sub(r"\\\n\s*", " ", text)
    for line in joined.splitlines():
        line = line.strip()
        if line.startswith("$ "):
            line = line[2:]
        if line and not line.startswith("#"):
            yield line.split("  #")[0].strip()


def runnable(path: Path) -> bool:
    return any(tag in SHELL_TAGS | {"python"} for tag, _ in blocks(path))


@pytest.mark.slow
@pytest.mark.parametrize("doc", [d for d in DOCS if runnable(d)], ids=lambda p: p.name)
def test_doc_commands_run(doc, tmp_path, monkeypatch, cli):
    for name in ("calib", "examples"):
        (tmp_path / name).symlink_to(REPO / name, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace: dict = {"__name__": "__doc__"}
    ran = 0
    for tag, body in blocks(doc):
        if tag == "python":
            exec(compile(body, f"{doc.name}:python-block", "exec"), namespace)
            ran += 1
            continue
        if tag not in SHELL_TAGS:
            continue
        for line in shell_lines(body):
            argv = shlex.split(line)
            if argv[0] == "make":
                continue
            if argv[0] == "stereoloc":
                code, out, err = cli(*argv[1:])
                assert code == 0, f"{doc.name}: `{line}` exited {code}\n{out}\n{err}"
            elif argv[0] in ("python", "python3"):
                proc = subprocess.run([sys.executable] + argv[1:], capture_output=True, text=True,
                                      env={**os.environ, "MPLBACKEND": "Agg"})
                assert proc.returncode == 0, f"{doc.name}: `{line}` failed\n{proc.stdout}\n{proc.stderr}"
            else:
                proc = subprocess.run(line, shell=True, capture_output=True, text=True)
                assert proc.returncode == 0, f"{doc.name}: `{line}` failed\n{proc.stderr}"
            ran += 1
    assert ran > 0
