"""`stereoloc demo` runs end to end (at a reduced size, so the suite stays quick) and writes
what the README lists; its numbers are checked against the simulator's truth."""
import json

import pytest

from stereoloc.io.rig import load_rig
from stereoloc.sim import example_rig

#: Accuracy a 640x360 demo run must reach (the full-size demo is much better; see README).
BASELINE_TOL = 0.01          # relative
MIN_RECALL_BOXES = 0.85      # labelled trunks within 9 m located from the exact boxes and matched
#   (16 of 16 at 640x360 with the ground-ray fallback; 13 of 16 before it)
MAX_MEAN_DISTANCE_ERR_PCT = 3.0


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    from stereoloc.cli.main import main

    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "-o", str(out), "--size", "640x360", "--views", "8", "--pairs", "2"]) == 0
    return out


def test_demo_writes_listed_outputs(demo_dir):
    for rel in ("calibrated-rig.yaml", "calibration-report/report.json", "calibration-report/report.md",
                "truth.csv", "trunks_boxes.csv", "trunks_stereo.csv", "report_boxes.md", "report_boxes.csv",
                "report_boxes.tex", "report_boxes.json", "report_stereo.json", "annotated/scene1_boxes.png",
                "navline/scene1.json", "navline/scene1.png"):
        assert (demo_dir / rel).is_file(), rel
    assert any((demo_dir / "report-plots-boxes").glob("*.png"))


def test_demo_numbers_match_truth(demo_dir):
    est = load_rig(demo_dir / "calibrated-rig.yaml")
    true = example_rig().scaled((640, 360))
    assert est.baseline_m == pytest.approx(true.baseline_m, rel=BASELINE_TOL)
    rep = json.loads((demo_dir / "report_boxes.json").read_text())
    s = rep["summary"]
    near = [b for b in rep["bins"] if b["hi_m"] <= 9.0]
    matched, missed = sum(b["matched"] for b in near), sum(b["missed"] for b in near)
    assert matched / (matched + missed) >= MIN_RECALL_BOXES
    assert s["mean_distance_error_pct"] <= MAX_MEAN_DISTANCE_ERR_PCT


def test_demo_rejects_bad_options(cli, tmp_path):
    code, _, err = cli("demo", "-o", tmp_path, "--pairs", "9")
    assert code == 2 and "--pairs" in err
    code, _, err = cli("demo", "-o", tmp_path, "--views", "2")
    assert code == 2 and "--views" in err
