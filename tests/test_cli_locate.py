"""``stereoloc locate``: single pair, batch, side-by-side, formats, outputs, and bad inputs."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

import simcache
from stereoloc.io.boxes import write_voc, write_yolo
from stereoloc.io.images import write_image
from stereoloc.io.rig import save_rig


@pytest.fixture(scope="module")
def pair_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("locate")
    pr = simcache.orchard_pair_full("cheap", 0)        # shared with test_localisation
    W, H = pr.rig.image_size.as_tuple()
    save_rig(pr.rig, d / "rig.yaml")
    write_image(d / "left01.png", pr.left)
    write_image(d / "right01.png", pr.right)
    boxes = pr.labelled_boxes()
    write_voc(d / "boxes.xml", boxes, image_path=d / "left01.png", image_size=(W, H))
    write_yolo(d / "left01.txt", boxes, image_size=(W, H))
    return d, pr, boxes


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_single_pair_all_outputs(cli, pair_files, tmp_path):
    d, pr, boxes = pair_files
    out = tmp_path / "trunks.csv"
    code, so, se = cli("locate", "--rig", d / "rig.yaml", "--left", d / "left01.png", "--right",
                       d / "right01.png", "--boxes", d / "boxes.xml", "-o", out, "--annotate",
                       tmp_path / "ann.png", "--ply", tmp_path / "cloud.ply", "--no-progress")
    assert code == 0, se
    assert f"wrote {out} ({len(boxes)} trunks" in so
    r = rows(out)
    assert len(r) == len(boxes) and r[0]["image"] == "left01.png"
    assert sum(x["status"] == "ok" for x in r) >= 0.5 * len(boxes)   # all distances, cheap rig
    assert (tmp_path / "ann.png").stat().st_size > 1000
    head = (tmp_path / "cloud.ply").read_bytes()[:200]
    assert head.startswith(b"ply\nformat binary_little_endian 1.0")


def test_exchanged_images_get_a_note(cli, pair_files, tmp_path):
    """Left and right exchanged: every disparity is negative, nothing matches, and the summary
    says what the likely cause is (the right pair in the right order gets no such note)."""
    d, pr, boxes = pair_files
    args = ["locate", "--rig", d / "rig.yaml", "--boxes", d / "boxes.xml", "--no-progress"]
    code, so, se = cli(*args, "--left", d / "right01.png", "--right", d / "left01.png", "-o", tmp_path / "s.csv")
    assert code == 0 and "note:" in se and "exchanged" in se, se
    assert sum(x["status"] == "ok" for x in rows(tmp_path / "s.csv")) <= 0.1 * len(boxes)
    code, so, se = cli(*args, "--left", d / "left01.png", "--right", d / "right01.png", "-o", tmp_path / "t.csv")
    assert code == 0 and "note:" not in se


def test_json_yolo_methods_mount_and_auto(cli, pair_files, tmp_path):
    d, pr, boxes = pair_files
    base = ["locate", "--rig", d / "rig.yaml", "--left", d / "left01.png", "--right", d / "right01.png",
            "--boxes", d / "left01.txt", "--no-progress"]
    code, _, se = cli(*base, "-o", tmp_path / "t.json", "--format", "json", "--method", "band-roi")
    assert code == 0, se
    doc = json.loads((tmp_path / "t.json").read_text())
    assert len(doc["trunks"]) == len(boxes)
    code, _, se = cli(*base, "-o", tmp_path / "p.csv", "--mount-pitch-deg", "3")
    assert code == 0, se
    code, _, se = cli(*base, "-o", tmp_path / "a.csv", "--ground", "auto")
    assert code == 0, se
    a, p = rows(tmp_path / "a.csv"), rows(tmp_path / "p.csv")
    k = next(i for i, (x, y) in enumerate(zip(a, p)) if x["status"] == y["status"] == "ok")
    assert float(a[k]["Z_m"]) == pytest.approx(float(p[k]["Z_m"]), rel=0.02)  # a 3 deg pitch error tilts the assumed trunk axis: Z moves 0.3-2.8 % over this pair's rows (0.96 % on the first; measured)
    assert a[k]["z_m"] != p[k]["z_m"]


def test_batch_with_one_bad_pair(cli, pair_files, tmp_path):
    d, pr, boxes = pair_files
    frames, labels = tmp_path / "frames", tmp_path / "labels"
    frames.mkdir()
    labels.mkdir()
    for i in (1, 2):
        write_image(frames / f"left{i:02d}.png", pr.left)
        write_image(frames / f"right{i:02d}.png", pr.right)
    write_image(frames / "left03.png", pr.left[:100])               # wrong size
    write_image(frames / "right03.png", pr.right[:100])
    W, H = pr.rig.image_size.as_tuple()
    for i in (1, 3):
        write_voc(labels / f"left{i:02d}.xml", boxes, image_path=frames / f"left{i:02d}.png", image_size=(W, H))
    # left02 has no box file
    code, so, se = cli("locate", "--rig", d / "rig.yaml", "--pairs", frames, "--boxes", labels,
                       "-o", tmp_path / "all.csv", "--annotate", tmp_path / "ann", "--no-progress")
    assert code == 1
    assert "pair failed: left02.png" in se and "pair failed: left03.png" in se
    assert "2 of 3 pairs failed" in se
    r = rows(tmp_path / "all.csv")
    assert len(r) == len(boxes) and {x["image"] for x in r} == {"left01.png"}
    assert (tmp_path / "ann" / "left01.png").exists()
    assert "from 1 of 3 pairs" in so


def test_side_by_side_frames(cli, pair_files, tmp_path):
    d, pr, boxes = pair_files
    sbs = np.concatenate([pr.left, pr.right], axis=1)
    write_image(tmp_path / "frame0.png", sbs)
    W, H = pr.rig.image_size.as_tuple()
    lab = tmp_path / "lab"
    lab.mkdir()
    write_voc(lab / "frame0.xml", boxes, image_path=tmp_path / "frame0.png", image_size=(W, H))
    code, so, se = cli("locate", "--rig", d / "rig.yaml", "--sbs", tmp_path / "frame0.png", "--boxes",
                       lab, "-o", tmp_path / "s.csv", "--no-progress")
    assert code == 0, se
    assert len(rows(tmp_path / "s.csv")) == len(boxes)


def test_empty_box_file_gives_no_rows(cli, pair_files, tmp_path):
    d, _, _ = pair_files
    (tmp_path / "empty.txt").write_text("")
    code, so, se = cli("locate", "--rig", d / "rig.yaml", "--left", d / "left01.png", "--right",
                       d / "right01.png", "--boxes", tmp_path / "empty.txt", "-o", tmp_path / "e.csv",
                       "--no-progress")
    assert code == 0, se
    assert "(0 trunks" in so and rows(tmp_path / "e.csv") == []


@pytest.mark.parametrize("case,needle", [
    ("size", "small.png: image is 200x"),          # names the file, not just "left"
    ("size_right", "small.png: image is 200x"),
    ("unreadable", "not a readable image"),
    ("yolo_no_image", "no such file"),
    ("no_right", "--right"),
    ("both", "not both"),
    ("method", "unknown method"),
    ("batch_file", "must be a folder"),
    ("no_boxes", "no such file or folder"),
    ("detector", "no such model file"),
    ("modes", "exactly one"),
])
def test_bad_inputs_exit_2_with_one_line(cli, pair_files, tmp_path, case, needle):
    d, pr, _ = pair_files
    rig = ["--rig", d / "rig.yaml"]
    one = ["--left", d / "left01.png", "--right", d / "right01.png"]
    out = ["-o", tmp_path / "x.csv", "--no-progress"]
    if case == "size":
        write_image(tmp_path / "small.png", pr.left[:, :200])
        argv = rig + ["--left", tmp_path / "small.png", "--right", d / "right01.png", "--boxes", d / "boxes.xml"]
    elif case == "size_right":
        write_image(tmp_path / "small.png", pr.right[:, :200])
        argv = rig + ["--left", d / "left01.png", "--right", tmp_path / "small.png", "--boxes", d / "boxes.xml"]
    elif case == "unreadable":
        (tmp_path / "bad.png").write_bytes(b"not an image")
        argv = rig + ["--left", tmp_path / "bad.png", "--right", d / "right01.png", "--boxes", d / "boxes.xml"]
    elif case == "yolo_no_image":
        argv = rig + ["--left", tmp_path / "gone.png", "--right", d / "right01.png", "--boxes", d / "left01.txt"]
    elif case == "no_right":
        argv = rig + ["--left", d / "left01.png", "--boxes", d / "boxes.xml"]
    elif case == "both":
        argv = rig + one + ["--boxes", d / "boxes.xml", "--detector", "stereo"]
    elif case == "method":
        argv = rig + one + ["--boxes", d / "boxes.xml", "--method", "magic"]
    elif case == "batch_file":
        argv = rig + ["--pairs", d, "--boxes", d / "boxes.xml"]
    elif case == "no_boxes":
        argv = rig + one + ["--boxes", tmp_path / "nothing.xml"]
    elif case == "detector":
        argv = rig + one + ["--detector", tmp_path / "missing.onnx"]
    else:
        argv = rig + one + ["--pairs", d, "--boxes", d / "boxes.xml"]
    code, so, se = cli("locate", *argv, *out)
    assert code == 2, (so, se)
    assert se.startswith("stereoloc: error:") and needle in se and len(se.strip().splitlines()) == 1
    assert not (tmp_path / "x.csv").exists()


def test_mount_height_needed_without_rig_mount(cli, pair_files, tmp_path):
    d, pr, _ = pair_files
    save_rig(pr.rig.replace(mount=None), tmp_path / "bare.yaml")
    code, so, se = cli("locate", "--rig", tmp_path / "bare.yaml", "--left", d / "left01.png", "--right",
                       d / "right01.png", "--boxes", d / "boxes.xml", "-o", tmp_path / "x.csv",
                       "--mount-pitch-deg", "2", "--no-progress")
    assert code == 2 and "--mount-height-m" in se
    code, so, se = cli("locate", "--rig", tmp_path / "bare.yaml", "--left", d / "left01.png", "--right",
                       d / "right01.png", "--boxes", d / "boxes.xml", "-o", tmp_path / "y.csv",
                       "--mount-height-m", "1.0", "--no-progress")
    assert code == 0 and rows(tmp_path / "y.csv")[0]["x_m"] != ""


def test_help_is_instant(cli):
    code, so, _ = cli("locate", "--help")
    assert code == 0 and "Example:" in so and "--method" in so


@pytest.mark.parametrize("case,needle", [
    ("pairs_empty", "no left/right image pairs"),
    ("sbs_missing", "no such file"),
    ("sbs_empty_dir", "no images in the folder"),
    ("sbs_bad_video", "not a readable video"),
])
def test_bad_batch_sources(cli, pair_files, tmp_path, case, needle):
    d, _, _ = pair_files
    empty = tmp_path / "empty"
    empty.mkdir()
    if case == "pairs_empty":
        src = ["--pairs", empty]
    elif case == "sbs_missing":
        src = ["--sbs", tmp_path / "nothing.mp4"]
    elif case == "sbs_empty_dir":
        src = ["--sbs", empty]
    else:
        (tmp_path / "bad.mp4").write_bytes(b"not a video at all")
        src = ["--sbs", tmp_path / "bad.mp4"]
    code, so, se = cli("locate", "--rig", d / "rig.yaml", *src, "--boxes", empty, "-o", tmp_path / "x.csv",
                       "--no-progress")
    assert code == 2 and needle in se, se


def test_classes_parse_like_detect():
    from stereoloc.cli.locate import parse_classes

    assert parse_classes(None) is None
    assert parse_classes(["trunk", "person"]) == ["trunk", "person"]       # detect's form
    assert parse_classes(["0,2"]) == [0, 2]                               # the comma form still works
    assert parse_classes(["trunk,", "2", " post "]) == ["trunk", 2, "post"]


def test_classes_filter_a_model_in_both_forms(cli, pair_files, tmp_path):
    pytest.importorskip("onnxruntime")
    from test_onnx_yolo import make_model, v8_output

    d, pr, _ = pair_files
    W, H = pr.rig.image_size.as_tuple()
    out, _, cls, _ = v8_output(W, H)
    model = make_model(tmp_path / "det.onnx", out, metadata={"names": {0: "trunk", 1: "post", 2: "person"}})
    one = ["--rig", d / "rig.yaml", "--left", d / "left01.png", "--right", d / "right01.png",
           "--detector", model, "--no-progress"]
    n = {}
    for key, cl in (("all", []), ("names", ["--classes", "trunk", "person"]), ("ids", ["--classes", "0,2"])):
        code, _, err = cli("locate", *one, *cl, "-o", tmp_path / f"{key}.csv")
        assert code == 0, err
        n[key] = len(rows(tmp_path / f"{key}.csv"))
    assert n["names"] == n["ids"] == int(np.isin(cls, [0, 2]).sum()) < n["all"]
    code, _, err = cli("locate", *one, "--classes", "elephant", "-o", tmp_path / "x.csv")
    assert code == 2 and "elephant" in err


def test_voc_size_must_match_the_image(cli, pair_files, tmp_path):
    """A VOC file whose <size> differs from the image (boxes drawn on a resized or letterboxed
    copy) is a file-level error naming the file and both sizes; a batch reports that pair."""
    d, pr, boxes = pair_files
    W, H = pr.rig.image_size.as_tuple()
    bad = tmp_path / "left01.xml"
    write_voc(bad, boxes, image_path=d / "left01.png", image_size=(W // 2, H // 2))
    code, _, err = cli("locate", "--rig", d / "rig.yaml", "--left", d / "left01.png", "--right",
                       d / "right01.png", "--boxes", bad, "-o", tmp_path / "x.csv", "--no-progress")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "left01.xml" in err and "size" in err
    assert f"{W // 2}x{H // 2}" in err and f"{W}x{H}" in err
    assert not (tmp_path / "x.csv").exists()
    pairs = tmp_path / "pairs"
    pairs.mkdir()
    for n in ("left01.png", "right01.png"):
        (pairs / n).write_bytes((d / n).read_bytes())
    labels = tmp_path / "labels"
    labels.mkdir()
    bad.replace(labels / "left01.xml")
    code, _, err = cli("locate", "--rig", d / "rig.yaml", "--pairs", pairs, "--boxes", labels,
                       "-o", tmp_path / "b.csv", "--no-progress")
    assert code == 1 and f"{W // 2}x{H // 2}" in err
