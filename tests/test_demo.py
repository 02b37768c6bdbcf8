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
#: The demo's map step at 640x360 (14 pairs, calibrated rig, exact boxes, no odometry), against the
#: true trees boxed in >= 2 pairs (at any distance: trees at 11-14 m carry most of the error).
#: Measured at 640x360: 12 of 13 matched, RMS 3.5 cm, end 0.32 % of the 4.1 m drive.
MAP_MIN_RECALL = 0.85
MAP_MAX_RMS_M = 0.05
MAP_GATE_M = 0.25            # an ok tree farther than this from every true tree is a false tree
MAP_MAX_END_REL = 0.01       # end of the drive, share of the distance driven (issue 15's target)

#: integration runs of whole commands: in `make test`, not in the `-m "not slow"` loop
pytestmark = pytest.mark.slow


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
                "navline/scene1.json", "navline/scene1.png", "drive/trees_truth.csv", "drive/trees_seen_truth.csv",
                "map/trees.csv", "map/trajectory.csv", "map/observations.csv", "map/rows.json",
                "map/trees.geojson", "map/map.png", "map/map_report.md", "map/map_report.json"):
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


def test_demo_map_matches_truth(demo_dir):
    import math

    import numpy as np

    from stereoloc.io import mapfiles as mf

    s = json.loads((demo_dir / "map" / "map_report.json").read_text())["summary"]
    assert s["surveyed"] >= 8 and s["matched"] / s["surveyed"] >= MAP_MIN_RECALL, s
    assert s["duplicates"] == 0 and s["false"] == 0, s
    # independently of the report: every ok tree's nearest true tree, over the whole true map
    truth = mf.read_trees_truth(demo_dir / "drive" / "trees_truth.csv")
    T = np.array([[t.x_m, t.z_m] for t in truth])
    ok = [t for t in mf.read_trees(demo_dir / "map" / "trees.csv") if t.status == "ok"]
    d = np.array([np.min(np.hypot(*(T - [t.x_m, t.z_m]).T)) for t in ok])
    assert len(ok) >= 8 and np.all(d < MAP_GATE_M), d
    assert math.sqrt(float(np.mean(d ** 2))) <= MAP_MAX_RMS_M
    est = mf.read_trajectory(demo_dir / "map" / "trajectory.csv")
    true = [p for _, p in mf.read_trajectory_truth(demo_dir / "drive" / "trajectory_truth.csv")]
    dist = sum(math.hypot(b.x_m - a.x_m, b.z_m - a.z_m) for a, b in zip(true[:-1], true[1:]))
    assert math.hypot(est[-1].x_m - true[-1].x_m, est[-1].z_m - true[-1].z_m) <= MAP_MAX_END_REL * dist


def test_demo_rejects_bad_options(cli, tmp_path):
    code, _, err = cli("demo", "-o", tmp_path, "--pairs", "9")
    assert code == 2 and "--pairs" in err
    code, _, err = cli("demo", "-o", tmp_path, "--views", "2")
    assert code == 2 and "--views" in err
    code, _, err = cli("demo", "-o", tmp_path, "--map-pairs", "-1")
    assert code == 2 and "--map-pairs" in err
