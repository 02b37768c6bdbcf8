"""Every examples/*.py runs (in a subprocess, in a fresh folder) and prints what it promises.

Run with no arguments, each example renders its own small simulated input; the chained tests
then feed one example's files to the next with arguments, as a user would with their own data.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((REPO / "examples").glob("*.py"))
TIMEOUT_S = 120

#: What each example must print when run with no arguments (regular expressions).
EXPECTED = {
    "calibrate.py": [r"board found in both images of 8 of 8 pairs",
                     r"verdict: (good|acceptable|poor)",
                     r"baseline mm\s+125\.0\d\s+12\d\.\d\d",
                     r"wrote .*rig\.yaml and report\.json, report\.md"],
    "locate_pair.py": [r"rendered an orchard pair with \d+ labelled trunks",
                       r"\d+ of \d+ trunks ok",
                       r"mean \|distance error\| 0\.\d+ m",
                       r"wrote .*trunks\.csv \(\d+ trunks\)"],
    "batch_folder.py": [r"rendered 3 positions", r"pos1_left\.png: \d+ boxes",
                        r"pos3_left\.png: \d+ boxes", r"from 3 of 3 pairs\)"],
    "report.py": [r"rendered and located 2 positions", r"matched \d+, missed \d+, false positives \d+",
                  r"mean distance error \d+\.\d+ %", r"wrote .*errors\.md"],
    "navline.py": [r"heading \+\d\.\d\d deg, offset \+0\.\d{3} m", r"true pose: heading \+4\.00 deg",
                   r"wrote .*nav\.json \(1 image\)"],
}

#: Largest errors the no-argument runs may show (exact simulator truth, 640x360).
MAX_BASELINE_ERR_MM = 3.0
MAX_MEAN_DISTANCE_ERR_M = 0.2
MAX_HEADING_ERR_DEG = 1.0
MAX_OFFSET_ERR_M = 0.1

#: integration runs of whole commands: in `make test`, not in the `-m "not slow"` loop
pytestmark = pytest.mark.slow


def run(script: str, *args, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, str(REPO / "examples" / script), *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, env=env, timeout=TIMEOUT_S)
    return proc


def test_every_example_is_listed():
    assert {p.name for p in EXAMPLES} == set(EXPECTED)


#: Examples whose no-argument run is checked in a --workdir test below (to reuse its files).
RUN_WITH_WORKDIR = {"batch_folder.py", "calibrate.py"}


@pytest.mark.parametrize("script", sorted(set(EXPECTED) - RUN_WITH_WORKDIR))
def test_example_runs_without_arguments(script, tmp_path):
    proc = run(script, cwd=tmp_path)
    assert proc.returncode == 0, f"{script} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    for pattern in EXPECTED[script]:
        assert re.search(pattern, proc.stdout), f"{script}: no {pattern!r} in\n{proc.stdout}"
    assert list(tmp_path.iterdir()) == [], f"{script} left files in the working folder"
    assert "removed on exit" in proc.stdout
    out = proc.stdout
    if script == "locate_pair.py":
        assert float(re.search(r"mean \|distance error\| (\S+) m", out).group(1)) < MAX_MEAN_DISTANCE_ERR_M
    if script == "navline.py":
        dh, do = map(float, re.search(r"error ([-+]\S+) deg, ([-+]\S+) m", out).groups())
        assert abs(dh) < MAX_HEADING_ERR_DEG and abs(do) < MAX_OFFSET_ERR_M


def test_calibrate_example_renders_then_calibrates_a_folder(tmp_path):
    """The render path into --workdir, then the user's path: --views FOLDER -o RIG."""
    from stereoloc.io.rig import load_rig

    w = tmp_path / "w"
    proc = run("calibrate.py", "--workdir", w, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for pattern in EXPECTED["calibrate.py"]:
        assert re.search(pattern, proc.stdout), f"no {pattern!r} in\n{proc.stdout}"
    true_mm, est_mm = map(float, re.search(r"baseline mm\s+(\S+)\s+(\S+)", proc.stdout).groups())
    assert abs(est_mm - true_mm) < MAX_BASELINE_ERR_MM
    assert len(list((w / "views").glob("left*.png"))) == 8
    proc = run("calibrate.py", "--views", w / "views", "--board-file", "seed_8x12_40mm", "-o", w / "again.yaml",
               cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "baseline mm" not in proc.stdout and "removed on exit" not in proc.stdout
    a, b = load_rig(w / "again.yaml"), load_rig(w / "rig.yaml")      # same views, same solve
    for name in ("left", "right"):
        assert np.allclose(getattr(a, name).K, getattr(b, name).K, rtol=0, atol=1e-9)
    assert np.allclose(a.T_right_left, b.T_right_left, rtol=0, atol=1e-12)
    assert (w / "again_report" / "report.md").is_file()


def test_examples_chain_on_files(tmp_path):
    """locate_pair's files -> locate_pair with arguments -> report and navline on its table."""
    w = tmp_path / "w"
    assert run("locate_pair.py", "--workdir", w, cwd=tmp_path).returncode == 0
    for name in ("left.png", "right.png", "boxes.xml", "rig.yaml", "truth.csv", "trunks.csv"):
        assert (w / name).is_file(), name
    proc = run("locate_pair.py", "--rig", w / "rig.yaml", "--left", w / "left.png", "--right", w / "right.png",
               "--boxes", w / "boxes.xml", "-o", w / "again.csv", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (w / "again.csv").read_text() == (w / "trunks.csv").read_text()
    proc = run("report.py", "--measured", w / "again.csv", "--truth", w / "truth.csv", "--rig", w / "rig.yaml",
               "-o", w / "errors.json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"matched [1-9]\d*, missed", proc.stdout)
    assert (w / "errors.json").read_text().lstrip().startswith("{")
    proc = run("navline.py", "--trunks", w / "again.csv", "--workdir", w, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"left\.png: heading [-+]\d", proc.stdout) and (w / "nav.json").is_file()


def test_batch_example_reports_a_bad_pair_and_goes_on(tmp_path):
    """Its render path (into --workdir rather than a temporary folder, to reuse the field)."""
    proc = run("batch_folder.py", "--workdir", tmp_path, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for pattern in EXPECTED["batch_folder.py"]:
        assert re.search(pattern, proc.stdout), f"no {pattern!r} in\n{proc.stdout}"
    field = tmp_path / "field"
    (field / "pairs" / "pos2_right.png").write_bytes(b"not an image")
    proc = run("batch_folder.py", field, "-o", tmp_path / "partial.csv", cwd=tmp_path)
    assert proc.returncode == 1
    assert re.search(r"pair failed: pos2_left\.png: .*pos2_right\.png", proc.stdout)
    assert "from 2 of 3 pairs" in proc.stdout
    images = {line.split(",")[0] for line in (tmp_path / "partial.csv").read_text().splitlines()[1:]}
    assert images == {"pos1_left.png", "pos3_left.png"}


def test_example_user_error_is_one_line(tmp_path):
    proc = run("locate_pair.py", "--rig", tmp_path / "missing.yaml", "--left", "l.png", "--right", "r.png",
               "--boxes", "b.xml", cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "missing.yaml" in proc.stderr
