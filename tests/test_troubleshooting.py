"""docs/troubleshooting.md quotes real messages: run each quoted command and compare.

The document's ``bash`` blocks prepare a folder (tests/test_docs.py runs them too); every
``text`` block that starts with ``$ stereoloc ...`` lists commands, each followed by lines of
its output. Each command must exit with 2 when a quoted line is a ``stereoloc: error:``, with N
when a line says ``[exit N]``, else 0; and every quoted line must appear in its output.
"""
from __future__ import annotations

import re
import shlex
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "troubleshooting.md"
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
EXIT = re.compile(r"^\[exit (\d+)\]$")


def quoted_runs(text: str):
    """(command, expected lines) of every ``$ stereoloc`` text block, in document order."""
    runs = []
    for m in FENCE.finditer(text):
        if m.group(1) != "text" or not m.group(2).lstrip().startswith("$ stereoloc"):
            continue
        for line in m.group(2).splitlines():
            if line.startswith("$ "):
                runs.append((line[2:].strip(), []))
            elif line.strip():
                runs[-1][1].append(line.strip())
    return runs


@pytest.mark.slow
def test_quoted_messages_are_what_the_cli_prints(tmp_path, monkeypatch, cli):
    (tmp_path / "calib").symlink_to(REPO / "calib", target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    text = DOC.read_text()
    setup = next(m.group(2) for m in FENCE.finditer(text) if m.group(1) == "bash")
    for line in setup.splitlines():
        if line.startswith("stereoloc "):
            code, out, err = cli(*shlex.split(line)[1:])
            assert code == 0, f"setup `{line}`: {out}{err}"
        elif line.strip():
            subprocess.run(line, shell=True, check=True)
    runs = quoted_runs(text)
    assert len(runs) >= 20
    for command, expected in runs:
        want = 0
        for e in expected:
            if e.startswith("stereoloc: error:"):
                want = 2
            if EXIT.match(e):
                want = int(EXIT.match(e).group(1))
        code, out, err = cli(*shlex.split(command)[1:])
        got = [l.strip() for l in (out + err).splitlines()]
        assert code == want, f"`{command}` exited {code}, the page says {want}\n{out}{err}"
        for e in expected:
            if not EXIT.match(e):
                assert e in got, f"`{command}`: the page quotes\n  {e}\nbut it printed\n{out}{err}"
