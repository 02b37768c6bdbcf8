"""``stereoloc map`` and ``sim sequence --step-m`` end to end, and the map files' round trips."""
import csv
import math
import shutil

import numpy as np
import pytest

from stereoloc.errors import FileFormatError, ValidationError
from stereoloc.io import mapfiles as mf
from stereoloc.mapping import MapPose, MapTree


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    from stereoloc.cli.main import main

    out = tmp_path_factory.mktemp("drive") / "d"
    assert main(["sim", "sequence", "--size", "320x180", "--frames", "6", "--step-m", "0.30:0.35", "--seed", "21",
                 "-o", str(out)]) == 0
    return out


def test_sim_sequence_writes_the_true_map_and_flat_pairs(drive):
    truth = mf.read_trees_truth(drive / "trees_truth.csv")
    traj = mf.read_trajectory_truth(drive / "trajectory_truth.csv")
    assert len(traj) == 6 and traj[0][0] == "000000_left.png"
    assert traj[0][1].x_m == 0 and traj[0][1].z_m == 0 and traj[0][1].heading_deg == 0
    steps = np.hypot(np.diff([p.x_m for _, p in traj]), np.diff([p.z_m for _, p in traj]))
    assert np.all((steps > 0.29) & (steps < 0.37))
    assert {t.row for t in truth} == {"left", "right"} and all(0.05 < t.diameter_m < 0.3 for t in truth)
    assert len(list((drive / "pairs").glob("*_left.png"))) == 6 and len(list((drive / "boxes").glob("*.xml"))) == 6


def test_map_cli_writes_every_output(drive, tmp_path, cli):
    code, out, err = cli("map", "--rig", drive / "rig.yaml", "--pairs", drive / "pairs", "--boxes", drive / "boxes",
                         "-o", tmp_path / "m", "--no-progress")
    assert code == 0, err
    assert "trees.csv (" in out and "trajectory.csv (6 pairs)" in out
    trees = mf.read_trees(tmp_path / "m" / "trees.csv")
    with open(tmp_path / "m" / "trees.csv") as f:
        assert next(csv.reader(f)) == list(mf.TREES_COLUMNS)
    assert trees and all(t.status in ("ok", "tentative") for t in trees)
    traj = mf.read_trajectory(tmp_path / "m" / "trajectory.csv")
    assert [p.image for p in traj] == [f"{i:06d}_left.png" for i in range(6)]
    obs = mf.read_observations(tmp_path / "m" / "observations.csv")
    ids = {t.tree_id for t in trees}
    assert {j for _, j in obs if j >= 0} == ids
    rows = mf.read_rows_json(tmp_path / "m" / "rows.json")
    assert len(rows["pairs"]) == 6 and "inventory" in rows
    gj = mf.read_trees_geojson(tmp_path / "m" / "trees.geojson")
    assert len(gj["features"]) == len(trees)
    assert (tmp_path / "m" / "map.png").stat().st_size > 1000


def test_map_cli_odometry_and_origin(drive, tmp_path, cli):
    truth = mf.read_trajectory_truth(drive / "trajectory_truth.csv")
    # the odometry in another fixed frame (turned and shifted): only relative motion is used
    a = math.radians(30.0)
    with open(tmp_path / "odo.csv", "w") as f:
        f.write("image,x_m,z_m,heading_deg\n")
        for im, p in truth:
            x = 5 + math.cos(a) * p.x_m + math.sin(a) * p.z_m
            z = -2 - math.sin(a) * p.x_m + math.cos(a) * p.z_m
            f.write(f"{im},{x},{z},{p.heading_deg + 30.0}\n")
    code, out, err = cli("map", "--rig", drive / "rig.yaml", "--pairs", drive / "pairs", "--boxes", drive / "boxes",
                         "--odometry", tmp_path / "odo.csv", "--odometry-sigma-m", "1e-4", "--odometry-sigma-rel", "0",
                         "--odometry-sigma-deg", "0.005", "--origin", "46.5,6.6,90", "-o", tmp_path / "m",
                         "--no-progress")
    assert code == 0, err
    traj = mf.read_trajectory(tmp_path / "m" / "trajectory.csv")
    end_true = truth[-1][1]
    # exact odometry with a tight σ holds the trajectory to it
    assert f"odometry for {len(truth)} of {len(truth)} pairs" in out
    assert math.hypot(traj[-1].x_m - end_true.x_m, traj[-1].z_m - end_true.z_m) < 0.002
    assert abs(traj[-1].heading_deg - end_true.heading_deg) < 0.02
    gj = mf.read_trees_geojson(tmp_path / "m" / "trees.geojson")
    lon, lat = gj["features"][0]["geometry"]["coordinates"]
    assert abs(lat - 46.5) < 1e-3 and abs(lon - 6.6) < 1e-3


def test_map_cli_bad_inputs(drive, tmp_path, cli):
    base = ["map", "--rig", drive / "rig.yaml", "--boxes", drive / "boxes", "-o", tmp_path / "m", "--no-progress"]
    (tmp_path / "odo.csv").write_text("image,x_m\n000000_left.png,1\n")
    code, out, err = cli(*base, "--pairs", drive / "pairs", "--odometry", tmp_path / "odo.csv")
    assert code == 2 and "odo.csv" in err and "heading_deg" in err and "Traceback" not in err
    code, out, err = cli(*base, "--pairs", drive / "pairs", "--origin", "91,0,0")
    assert code == 2 and "--origin" in err
    # an odometry file that names none of the drive's images is its fault, not a map without it
    (tmp_path / "other.csv").write_text("image,x_m,z_m,heading_deg\nframe_a.png,0,0,0\nframe_b.png,0.3,0,0\n")
    code, out, err = cli(*base, "--pairs", drive / "pairs", "--odometry", tmp_path / "other.csv")
    assert code == 2 and "other.csv" in err and "frame_a.png" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    # option values are named by their flags
    for bad, flag in ((["--box-sigma-px", "-1"], "--box-sigma-px"), (["--odometry-sigma-deg", "0"], "--odometry-sigma-deg"),
                      (["--odometry-sigma-m", "0", "--odometry-sigma-rel", "0"], "--odometry-sigma-m")):
        code, out, err = cli(*base, "--pairs", drive / "pairs", *bad)
        assert code == 2 and flag in err and "Traceback" not in err, (bad, err)
    code, out, err = cli(*base)
    assert code == 2 and "--pairs" in err
    code, out, err = cli(*base, "--bag", tmp_path / "x.bag")
    assert code == 2 and "--left-topic" in err
    # one broken pair: the rest is mapped, the pair reported, exit 1
    broken = tmp_path / "pairs"
    shutil.copytree(drive / "pairs", broken)
    (broken / "000003_left.png").write_bytes(b"not a png")
    code, out, err = cli(*base, "--pairs", broken)
    assert code == 1 and "000003_left.png" in err
    traj = mf.read_trajectory(tmp_path / "m" / "trajectory.csv")
    assert traj[3].status == "failed" and math.isnan(traj[3].x_m) and traj[4].status != "failed"
    assert traj[3].image == "000003_left.png"


def test_map_files_round_trip(tmp_path):
    trees = [MapTree(1, "left", -1.5, 3.25, 0.01, 0.02, math.nan, 0.2, 0.004, 5, "a.png", "e.png", "ok"),
             MapTree(2, "", 1.5, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, 1, "c.png", "c.png",
                     "tentative")]
    got = mf.read_trees(mf.write_trees(tmp_path / "t.csv", trees))
    assert got[0] == trees[0]
    assert got[1].row == "" and math.isnan(got[1].z_m) and got[1].observations == 1
    poses = [MapPose("a.png", 0.0, 0.0, 0.0, 1e-6, 1e-6, 1e-4, "ok"),
             MapPose("b.png", math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, "failed")]
    back = mf.read_trajectory(mf.write_trajectory(tmp_path / "p.csv", poses))
    assert back[0] == poses[0] and back[1].status == "failed" and math.isnan(back[1].x_m)
    doc = {"schema_version": 1, "rows": {}, "pairs": [{"image": "a", "heading_deg": math.nan, "offset_m": 0.1}]}
    text = mf.write_rows_json(tmp_path / "r.json", doc).read_text()
    assert "NaN" not in text and mf.read_rows_json(tmp_path / "r.json")["pairs"][0]["heading_deg"] is None
    with pytest.raises(FileFormatError, match="rows"):
        mf.read_rows_json(mf.write_rows_json(tmp_path / "x.json", {"a": 1}))
    with pytest.raises(FileFormatError, match="missing column"):
        (tmp_path / "bad.csv").write_text("tree_id,row\n1,left\n")
        mf.read_trees(tmp_path / "bad.csv")
    with pytest.raises(FileFormatError, match="not a number"):
        (tmp_path / "bad2.csv").write_text("image,x_m,z_m,heading_deg\na,1,zz,0\n")
        mf.read_odometry(tmp_path / "bad2.csv")


def test_geo_from_map_against_the_meridian_arc():
    # 1000 m north at 45 deg: the meridian radius of curvature of WGS84 there is 6367381.8 m
    lon, lat = mf.geo_from_map([0.0], [1000.0], (45.0, 7.0, 0.0))
    assert lat[0] - 45.0 == pytest.approx(math.degrees(1000.0 / 6367381.8), rel=1e-6)
    assert lon[0] == pytest.approx(7.0)
    # heading 90: M's z axis points east
    lon, lat = mf.geo_from_map([0.0], [1000.0], (45.0, 7.0, 90.0))
    assert lat[0] == pytest.approx(45.0) and lon[0] > 7.0
    with pytest.raises(ValidationError):
        mf.parse_origin("45,7")


# -- --detector stereo against the exact boxes (issue 15: recall and duplicates within 5 points) ------------
STEREO_VS_BOXES_POINTS = 5.0     # percentage points, recall; duplicates: the same bound on their share


@pytest.mark.slow
def test_map_with_the_stereo_finder_matches_the_exact_boxes(tmp_path, cli):
    """A 640x360 20-pair pitched, low-light drive (seed 14, judged, not tuned on; level seed 13 was
    measured too: 100 % recall and 0 duplicates with both): ``map --detector stereo`` against
    ``map --boxes`` with the same scoring (targets: the trees boxed in >= 2 pairs within 9 m)."""
    from stereoloc.io.boxes import write_voc
    from stereoloc.io.images import write_image
    from stereoloc.io.rigfiles import save_rig
    from stereoloc.rig import ImageSize
    from stereoloc.sim import CameraPose, OrchardParams, example_rig, orchard_scene
    from stereoloc.sim.sequence import DRIVES, drive_poses, render_drive, score_drive, true_map, true_trajectory

    seed, d = 14, DRIVES["pitched-low-light"]
    scene = orchard_scene(OrchardParams(), seed=seed)
    poses = drive_poses(CameraPose(height_m=d["height_m"], pitch_deg=d["pitch_deg"], roll_deg=d["roll_deg"]),
                        n_pairs=20, seed=seed)
    seq = render_drive(example_rig().scaled(ImageSize(640, 360)), scene, poses, seed=seed, light=d["light"])
    for i, p in enumerate(seq):
        write_image(tmp_path / "pairs" / f"{i:06d}_left.png", p.left)
        write_image(tmp_path / "pairs" / f"{i:06d}_right.png", p.right)
        write_voc(tmp_path / "boxes" / f"{i:06d}_left.xml", p.labelled_boxes(),
                  image_path=tmp_path / "pairs" / f"{i:06d}_left.png", image_size=p.rig.image_size)
    save_rig(seq[0].rig, tmp_path / "rig.yaml")
    base = ["map", "--rig", tmp_path / "rig.yaml", "--pairs", tmp_path / "pairs", "--no-progress"]
    assert cli(*base, "--boxes", tmp_path / "boxes", "-o", tmp_path / "boxes_map")[0] == 0
    assert cli(*base, "--detector", "stereo", "-o", tmp_path / "stereo_map")[0] == 0
    by_image = {}
    for fix, _ in mf.read_observations(tmp_path / "boxes_map" / "observations.csv"):
        by_image.setdefault(fix.image, []).append(fix)
    seen = [[(t.id, t.distance_m, f.ok and "truncated" not in f.flag_set)
             for t, f in zip(p.labelled_truth(), by_image.get(f"{i:06d}_left.png", []))] for i, p in enumerate(seq)]
    truth, traj = true_map(scene, poses[0].pose), true_trajectory(poses)
    s = {k: score_drive(mf.read_trees(tmp_path / f"{k}_map" / "trees.csv"),
                        mf.read_trajectory(tmp_path / f"{k}_map" / "trajectory.csv"), truth, traj, seen)
         for k in ("boxes", "stereo")}
    assert s["boxes"].n_target >= 10
    assert abs(s["stereo"].recall - s["boxes"].recall) * 100 <= STEREO_VS_BOXES_POINTS, s
    dup = {k: v.duplicates / max(v.n_ok, 1) for k, v in s.items()}
    assert abs(dup["stereo"] - dup["boxes"]) * 100 <= STEREO_VS_BOXES_POINTS, s
