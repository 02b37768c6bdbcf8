"""``stereoloc navline``: synthetic trunk tables, then the simulator end to end."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from test_navline import alley_to_ground, located_sequence, orchard_rows, pinhole_uv
from tolerances import HEADING_TOL_DEG, OFFSET_TOL_M

COLUMNS = ["image", "det_id", "u_px", "v_px", "x_m", "z_m", "axis_x_m", "axis_z_m", "status"]


def strict_json(path):
    return json.loads(path.read_text(), parse_constant=lambda c: pytest.fail(f"{c} in {path}"))


def write_trunks(path, pG, *, image="left.png", extra=(), radius_m=0.08, start_id=0, mode="w"):
    """A trunks.csv like `locate` writes: axis, contact and (u, v) of a level pinhole camera."""
    uv = pinhole_uv(pG)
    contact = pG * (1 - radius_m / np.linalg.norm(pG, axis=1, keepdims=True))
    with open(path, mode, newline="") as fh:
        w = csv.writer(fh)
        if mode == "w":
            w.writerow(COLUMNS)
        for i, (a, c, q) in enumerate(zip(pG, contact, uv)):
            w.writerow([image, start_id + i, q[0], q[1], c[0], c[1], a[0], a[1], "ok"])
        for row in extra:
            w.writerow(row)
    return path


@pytest.fixture
def scene(tmp_path):
    p, rows = orchard_rows(yaw_deg=5.0, offset_m=0.2, z=np.arange(3.0, 15.0, 1.5))
    trunks = write_trunks(tmp_path / "trunks.csv", p, extra=[
        ["left.png", 90, "", "", "", "", "", "", "no_disparity"],
        ["left.png", 91, 10, 10, 1, 1, 1, 1, "outside_roi"],
        ["left.png", 92, "", "", "", "", "", "", "no_disparity"]])
    return tmp_path, trunks, p, rows


def test_ground_method_writes_heading_offset_and_skips_bad_rows(cli, scene):
    tmp, trunks, p, rows = scene
    code, out, err = cli("navline", "--trunks", trunks, "-o", tmp / "nav.json")
    assert code == 0, err
    assert "wrote" in out and "heading +5.00 deg" in out and "3 trunks skipped" in out
    nav = strict_json(tmp / "nav.json")
    assert nav["status"] == "ok" and nav["method"] == "ground" and nav["points"] == "axis"
    assert nav["heading_deg"] == pytest.approx(5.0, abs=1e-6)
    assert nav["offset_m"] == pytest.approx(0.2, abs=1e-6)
    assert nav["spacing_m"] == pytest.approx(3.0, abs=1e-6)
    assert nav["n_rows"] == len(p) + 3 and nav["n_skipped"] == 3
    assert nav["skipped"] == {"no_disparity": 2, "outside_roi": 1}
    assert nav["left"]["det_ids"] == list(np.flatnonzero(rows == 0))
    assert nav["left"]["n_inliers"] == int(np.sum(rows == 0))
    assert set(nav["centre"]) >= {"point", "direction"}
    # the ground rows are also fitted in the image, with slope/intercept forms
    assert nav["image_lines"]["centre"]["u_of_v"]["slope"] is not None


def test_contact_points_are_used_when_no_axis_is_known(cli, tmp_path):
    p, _ = orchard_rows(yaw_deg=-3.0, offset_m=-0.1, z=np.arange(3.0, 15.0, 1.5))
    with open(tmp_path / "t.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["x_m", "z_m", "status"])
        w.writerows([[x, z, "ok"] for x, z in p])
    code, out, err = cli("navline", "--trunks", tmp_path / "t.csv", "-o", tmp_path / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp_path / "nav.json")
    assert nav["points"] == "contact"
    assert abs(nav["heading_deg"] + 3.0) < 1e-6


def test_image_method_annotation_and_truth_points(cli, scene):
    import cv2

    tmp, trunks, p, rows = scene
    cv2.imwrite(str(tmp / "left.png"), np.full((720, 1280, 3), 90, np.uint8))
    uv = pinhole_uv(p)
    with open(tmp / "marked.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "u_px", "v_px"])
        for (u, v), r in zip(uv, rows):
            w.writerow(["left" if r == 0 else "right", u + 1.0, v - 0.5])
    code, out, err = cli("navline", "--trunks", trunks, "--method", "image", "--image", tmp / "left.png",
                         "--annotate", tmp / "ann.png", "--truth-points", tmp / "marked.csv",
                         "-o", tmp / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp / "nav.json")
    assert nav["method"] == "image" and nav["heading_deg"] is None
    assert nav["centre"]["u_of_v"] is not None
    t = nav["truth"]
    assert t["criterion_deg"] == 4.0 and t["all_correct"] is True
    for side in ("left", "right"):
        assert 0 <= t[side]["deviation_deg"] < 0.5 and t[side]["correct"] is True
    assert t["centre"]["deviation_deg"] < 0.5
    img = cv2.imread(str(tmp / "ann.png"))
    blue = np.all(img == (255, 0, 0), axis=2).sum()
    red = np.all(img == (0, 0, 255), axis=2).sum()
    assert blue > 500 and red > 200, (blue, red)


def test_truth_points_that_miss_are_not_correct(cli, scene):
    tmp, trunks, p, rows = scene
    uv = pinhole_uv(p)
    with open(tmp / "marked.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "u_px", "v_px"])
        for (u, v), r in zip(uv, rows):
            if r == 0:     # tilt the marked left row by ~10 degrees about its middle
                w.writerow(["left", u + 0.6 * (v - 500), v])
        w.writerow(["right", uv[-1, 0], uv[-1, 1]])
    code, _, err = cli("navline", "--trunks", trunks, "--method", "image", "--truth-points",
                       tmp / "marked.csv", "-o", tmp / "nav.json")
    assert code == 0, err
    t = strict_json(tmp / "nav.json")["truth"]
    assert t["left"]["deviation_deg"] > 4.0 and t["left"]["correct"] is False
    assert t["right"]["status"] == "too_few_marked_points" and t["right"]["deviation_deg"] is None
    assert t["all_correct"] is False and "centre" not in t


def test_ground_method_annotates_the_image_and_draws_a_top_view(cli, scene):
    import cv2

    tmp, trunks, p, rows = scene
    cv2.imwrite(str(tmp / "left.png"), np.zeros((720, 1280, 3), np.uint8))
    code, out, err = cli("navline", "--trunks", trunks, "--image", tmp / "left.png", "--annotate",
                         tmp / "ann.png", "-o", tmp / "nav.json", "--ransac", "--parallel")
    assert code == 0, err
    img = cv2.imread(str(tmp / "ann.png"))
    assert np.all(img == (255, 0, 0), axis=2).sum() > 500
    code, out, err = cli("navline", "--trunks", trunks, "--annotate", tmp / "top.png",
                         "-o", tmp / "nav2.json", "--row-spacing-m", "3")
    assert code == 0, err
    assert cv2.imread(str(tmp / "top.png")).shape[0] > 100
    assert strict_json(tmp / "nav2.json")["params"]["parallel"] is True
    code, out, err = cli("navline", "--trunks", trunks, "--classify", "reference", "--no-refine",
                         "-o", tmp / "nav3.json")
    nav3 = strict_json(tmp / "nav3.json")
    assert code == 0 and nav3["params"]["refine"] is False and nav3["params"]["classify"] == "reference"
    assert nav3["left"]["det_ids"] == list(np.flatnonzero(rows == 0))


def test_reference_split_flags_carry_their_unit(cli, tmp_path):
    """--reference-m/--threshold-m (ground) give the same split as the old unit-less spellings;
    the pixel flags are refused with the ground method, naming the flag."""
    p, rows = orchard_rows(yaw_deg=3.0, offset_m=0.1, noise_m=0.02, seed=5)
    write_trunks(tmp_path / "t.csv", p)
    navs = []
    for ref, thr in (("--reference", "--threshold"), ("--reference-m", "--threshold-m")):
        out = tmp_path / f"{ref}.json"
        code, _, err = cli("navline", "--trunks", tmp_path / "t.csv", "--classify", "reference", "--no-refine",
                           ref, str(float(p[:, 0].min())), thr, "1.5", "-o", out)
        assert code == 0, err
        navs.append(strict_json(out))
    assert navs[0]["left"]["det_ids"] == navs[1]["left"]["det_ids"] == list(np.flatnonzero(rows == 0))
    assert navs[0]["params"] == navs[1]["params"] and navs[1]["params"]["threshold"] == 1.5
    code, out, err = cli("navline", "--trunks", tmp_path / "t.csv", "--classify", "reference",
                         "--threshold-px", "40", "-o", tmp_path / "bad.json")
    assert code == 2 and "--threshold-px" in err and "--threshold-m" in err
    code, out, err = cli("navline", "--trunks", tmp_path / "t.csv", "--threshold", "1", "--threshold-m", "1",
                         "-o", tmp_path / "bad.json")
    assert code == 2 and "--threshold" in err
    code, out, err = cli("navline", "--trunks", tmp_path / "t.csv", "--threshold-m", "-1", "-o", tmp_path / "b.json")
    assert code == 2 and "--threshold-m" in err


def test_ransac_flag_rejects_planted_outliers(cli, tmp_path):
    p, rows = orchard_rows(yaw_deg=-7.0, offset_m=0.25, noise_m=0.03, seed=3)
    weed = alley_to_ground(np.array([[0.0, 6.0]]), -7.0, 0.25)
    next_row = alley_to_ground(np.array([[4.5, 8.0]]), -7.0, 0.25)
    write_trunks(tmp_path / "t.csv", np.concatenate([p, weed, next_row]))
    code, _, err = cli("navline", "--trunks", tmp_path / "t.csv", "--ransac", "--inlier-m", "0.2",
                       "-o", tmp_path / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp_path / "nav.json")
    rejected = sorted(nav["left"]["outliers"] + nav["right"]["outliers"])
    assert rejected == [len(p), len(p) + 1] and nav["n_rejected"] == 2
    assert abs(nav["heading_deg"] + 7.0) < HEADING_TOL_DEG and abs(nav["offset_m"] - 0.25) < OFFSET_TOL_M


def test_poses_pool_frames_and_report_every_frame(cli, tmp_path):
    poses = [(0, -3.0, 0.2, 0.0), (1, 0.0, 0.1, 1.5), (2, 4.0, 0.0, 3.0)]
    trunks = tmp_path / "trunks.csv"
    with open(tmp_path / "poses.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame", "time_s", "yaw_deg", "offset_m", "forward_m"])
        for f, yaw, off, fwd in poses:
            w.writerow([f, f * 0.5, yaw, off, fwd])
    for k, (f, yaw, off, fwd) in enumerate(poses):
        zA = fwd + np.array([3.0, 5.0])
        pA = np.concatenate([np.stack([np.full(2, -1.5), zA], 1), np.stack([np.full(2, 1.5), zA + 0.7], 1)])
        write_trunks(trunks, alley_to_ground(pA, yaw, off, fwd), image=f"frame_{f:04d}.png",
                     start_id=10 * k, mode="w" if k == 0 else "a")
    code, out, err = cli("navline", "--trunks", trunks, "--poses", tmp_path / "poses.csv",
                         "-o", tmp_path / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp_path / "nav.json")
    assert nav["n_frames"] == 3 and nav["image"] == "frame_0002.png" and nav["points"] == "pooled"
    assert nav["heading_deg"] == pytest.approx(4.0, abs=1e-6)
    assert nav["offset_m"] == pytest.approx(0.0, abs=1e-6)
    for fr, (f, yaw, off, fwd) in zip(nav["frames"], poses):
        assert fr["n_points"] == 4
        assert fr["heading_deg"] == pytest.approx(yaw, abs=1e-6)
        assert fr["offset_m"] == pytest.approx(off, abs=1e-6)
    # without poses: one result per image
    code, out, err = cli("navline", "--trunks", trunks, "-o", tmp_path / "each.json")
    each = strict_json(tmp_path / "each.json")
    assert [r["image"] for r in each["images"]] == [f"frame_{f:04d}.png" for f, *_ in poses]
    assert "3 images" in out
    assert [r["heading_deg"] for r in each["images"]] == pytest.approx([-3.0, 0.0, 4.0], abs=1e-6)


@pytest.mark.parametrize("content,status", [
    ("", "no_points"),
    (",".join(COLUMNS) + "\n", "no_points"),
    (",".join(COLUMNS) + "\nleft.png,0,,,,,,,no_disparity\n", "no_points"),
    (",".join(COLUMNS) + "\n" + "".join(f"left.png,{i},0,0,-1.5,{z},-1.5,{z},ok\n"
                                         for i, z in enumerate((2, 4, 6, 8))), "one_row"),
    (",".join(COLUMNS) + "\n" + "".join(f"left.png,{i},0,0,{x},5,{x},5,ok\n"
                                         for i, x in enumerate((-1.6, -1.4, 1.4, 1.6))), "collinear"),
])
def test_degenerate_files_give_a_status_and_exit_1(cli, tmp_path, content, status):
    (tmp_path / "t.csv").write_text(content)
    code, out, err = cli("navline", "--trunks", tmp_path / "t.csv", "-o", tmp_path / "nav.json")
    assert code == 1, err
    nav = strict_json(tmp_path / "nav.json")
    assert nav["status"] == status and nav["heading_deg"] is None and nav["centre"] is None


def test_json_trunks_input(cli, tmp_path):
    p, rows = orchard_rows(yaw_deg=2.0, offset_m=0.05, z=np.arange(3.0, 12.0, 1.5))
    recs = [{"image": "a.png", "det_id": i, "axis_x_m": float(x), "axis_z_m": float(z), "status": "ok",
             "u_px": None, "v_px": None} for i, (x, z) in enumerate(p)]
    (tmp_path / "t.json").write_text(json.dumps({"trunks": recs}))
    code, out, err = cli("navline", "--trunks", tmp_path / "t.json", "-o", tmp_path / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp_path / "nav.json")
    assert nav["heading_deg"] == pytest.approx(2.0, abs=1e-6)
    assert nav["image_lines"]["left"] is None


def test_help_shows_an_example(cli):
    code, out, _ = cli("navline", "--help")
    assert code == 0 and "Example: stereoloc navline" in out and "--row-spacing-m" in out


@pytest.mark.parametrize("argv,needle", [
    (["--trunks", "missing.csv"], "missing.csv: no such file"),
    (["--trunks", "T", "--inlier-m", "0"], "--inlier-m: must be > 0"),
    (["--trunks", "T", "--row-spacing-m", "-3"], "--row-spacing-m: must be > 0"),
    (["--trunks", "T", "--min-points", "1"], "--min-points: must be >= 2"),
    (["--trunks", "T", "--method", "image", "--row-spacing-m", "3"], "--row-spacing-m: a row spacing"),
    (["--trunks", "T", "--method", "image", "--annotate", "a.png"], "--annotate: the image method"),
    (["--trunks", "T", "--method", "image", "--poses", "P"], "--poses: accumulating"),
    (["--trunks", "T", "--method", "image", "--classify", "side"], "--classify: the side of the camera"),
    (["--trunks", "T", "--poses", "NOPOSE"], "frame: no pose for image"),
    (["--trunks", "T", "--image", "nothere.png"], "nothere.png: no such file"),
    (["--trunks", "BADNUM"], "line 2: u_px: not a number"),
    (["--trunks", "NOCOLS"], "columns: no trunk positions"),
    (["--trunks", "T", "--truth-points", "BADROW"], "line 2: row: row must be left or right"),
])
def test_cli_errors_are_one_line_exit_2(cli, scene, argv, needle):
    tmp, trunks, p, rows = scene
    files = {"T": str(trunks), "P": str(tmp / "p.csv"), "NOPOSE": str(tmp / "p.csv"),
             "BADNUM": str(tmp / "badnum.csv"), "NOCOLS": str(tmp / "nocols.csv"),
             "BADROW": str(tmp / "badrow.csv")}
    (tmp / "p.csv").write_text("frame,yaw_deg,offset_m\n7,0,0\n")
    (tmp / "badnum.csv").write_text("u_px,v_px,status\nabc,3,ok\n")
    (tmp / "nocols.csv").write_text("a,b\n1,2\n")
    (tmp / "badrow.csv").write_text("row,u_px,v_px\nmiddle,1,2\n")
    argv = [files.get(a, a) for a in argv]
    code, out, err = cli("navline", *argv, "-o", tmp / "nav.json")
    assert code == 2, (out, err)
    assert err.startswith("stereoloc: error: ") and needle in err and err.count("\n") == 1, err


# -- end to end on the simulator: sequence -> locate -> navline --poses ------------------------
@pytest.mark.slow
def test_sequence_pooled_over_frames_end_to_end(cli, tmp_path):
    """Three located frames of the default orchard (test_navline.located_sequence)."""
    from stereoloc.io.simfiles import write_poses_csv
    from stereoloc.io.trunks import write_trunks as write_fixes

    seq, per_frame = located_sequence()
    fixes = [f for fx in per_frame for f in fx]
    write_fixes(tmp_path / "trunks.csv", fixes)
    write_poses_csv(tmp_path / "poses.csv", seq.poses)
    code, out, err = cli("navline", "--trunks", tmp_path / "trunks.csv", "--poses", tmp_path / "poses.csv",
                         "--parallel", "--ransac", "-o", tmp_path / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp_path / "nav.json")
    assert nav["n_frames"] == 3 and nav["image"] == "frames/0002/left.png"
    assert nav["n_rows"] == len(fixes)
    for fr, fp in zip(nav["frames"], seq.poses):
        assert abs(fr["heading_deg"] - fp.pose.yaw_deg) <= HEADING_TOL_DEG
        assert abs(fr["offset_m"] - fp.pose.offset_m) <= OFFSET_TOL_M
    last = seq.poses[-1].pose
    # the newest frame's trunks give the image lines (the frame an image would be drawn on)
    n_last = sum(f.status == "ok" for f in per_frame[-1])
    assert nav["image_lines"]["left"] is not None and nav["frames"][-1]["n_points"] == n_last
    assert nav["heading_deg"] == pytest.approx(nav["frames"][-1]["heading_deg"], abs=1e-9)
    assert abs(nav["heading_deg"] - last.yaw_deg) <= HEADING_TOL_DEG
    assert abs(nav["offset_m"] - last.offset_m) <= OFFSET_TOL_M


def test_mono_method_needs_a_rig_with_a_mount(cli, tmp_path):
    import dataclasses

    from stereoloc.io.rig import save_rig
    from stereoloc.io.trunks import write_trunks as write_fixes
    from stereoloc.localisation import locate_pair

    from test_navline import sim_pair

    pair = sim_pair(0, 5.0, 0.2, row_jitter_m=0.0)
    fixes = locate_pair(pair.rig, pair.left, pair.right, pair.labelled_boxes())
    write_fixes(tmp_path / "trunks.csv", fixes)
    save_rig(pair.rig, tmp_path / "rig.yaml")
    code, out, err = cli("navline", "--trunks", tmp_path / "trunks.csv", "--method", "mono", "--rig",
                         tmp_path / "rig.yaml", "-o", tmp_path / "nav.json")
    assert code == 0, err
    nav = strict_json(tmp_path / "nav.json")
    assert nav["points"] == "mono" and nav["params"]["method"] == "mono"
    assert abs(nav["heading_deg"] - 5.0) <= HEADING_TOL_DEG and abs(nav["offset_m"] - 0.2) <= OFFSET_TOL_M
    code, _, err = cli("navline", "--trunks", tmp_path / "trunks.csv", "--method", "mono", "-o", tmp_path / "x.json")
    assert code == 2 and "--method mono: puts pixels on the ground" in err
    save_rig(dataclasses.replace(pair.rig, mount=None), tmp_path / "nomount.yaml")
    code, _, err = cli("navline", "--trunks", tmp_path / "trunks.csv", "--method", "mono", "--rig",
                       tmp_path / "nomount.yaml", "-o", tmp_path / "x.json")
    assert code == 2 and "nomount.yaml: mount: the rig has no mount" in err, err
