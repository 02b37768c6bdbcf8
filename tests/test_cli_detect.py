"""``stereoloc detect`` and ``stereoloc evaldet`` end to end, on a built ONNX model."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from stereoloc.io.boxes import read_boxes, write_voc  # noqa: E402
from stereoloc.io.images import write_image  # noqa: E402
from test_onnx_yolo import DECODE_TOL_PX, make_model, v8_output  # noqa: E402

W, H = 1280, 720
NAMES = {0: "trunk", 1: "post", 2: "person"}


@pytest.fixture
def setup(tmp_path):
    out, boxes, cls, scores = v8_output(W, H)
    model = make_model(tmp_path / "det.onnx", out, metadata={"names": NAMES, "author": "Ultralytics"})
    images = tmp_path / "images"
    images.mkdir()
    for i in range(3):
        write_image(images / f"frame{i}.png", np.full((H, W, 3), 40 * i, np.uint8))
    order = np.argsort(-scores)
    return model, images, boxes[order], cls[order], scores[order]


def test_detect_writes_voc_with_scores(setup, tmp_path, cli):
    model, images, boxes, cls, scores = setup
    code, out, err = cli("detect", "--detector", model, "--images", images, "-o", tmp_path / "voc")
    assert code == 0, err
    assert "wrote 3 VOC box files" in out and "9 boxes" in out
    files = sorted((tmp_path / "voc").glob("*.xml"))
    assert [f.stem for f in files] == ["frame0", "frame1", "frame2"]
    got = read_boxes(files[0])
    assert got.image_size.width == W and got.image_name == "frame0.png"
    assert "<score>" in files[0].read_text()
    for d, b, c, s in zip(got, boxes, cls, scores):
        assert np.allclose(d.edges(), b, atol=DECODE_TOL_PX + 1e-3)
        assert d.class_name == NAMES[c] and d.score == pytest.approx(s, abs=1e-5)


def test_detect_yolo_with_conf_column_and_class_filter(setup, tmp_path, cli):
    model, images, boxes, cls, scores = setup
    code, out, err = cli("detect", "--detector", model, "--images", str(images / "*.png"), "-o",
                         tmp_path / "yolo", "--format", "yolo", "--classes", "trunk", "person",
                         "--conf", "0.3")
    assert code == 0, err
    rows = (tmp_path / "yolo" / "frame1.txt").read_text().split("\n")
    rows = [r.split() for r in rows if r]
    assert len(rows) == 2 and all(len(r) == 6 for r in rows)
    assert sorted(int(r[0]) for r in rows) == [0, 2]
    assert (tmp_path / "yolo" / "classes.txt").read_text().split() == ["trunk", "post", "person"]
    got = read_boxes(tmp_path / "yolo" / "frame1.txt", image_size=(W, H))
    assert got[0].class_name == "trunk" and got[0].score == pytest.approx(0.9, abs=1e-5)


def test_detect_bad_image_is_reported_and_the_rest_processed(setup, tmp_path, cli):
    model, images, *_ = setup
    (images / "broken.png").write_bytes(b"not an image")
    code, out, err = cli("detect", "--detector", model, "--images", images, "-o", tmp_path / "o")
    assert code == 1
    assert "broken.png" in err and "1 images failed" in out
    assert len(list((tmp_path / "o").glob("*.xml"))) == 3


def test_detect_errors_are_one_line(setup, tmp_path, cli):
    model, images, *_ = setup
    code, out, err = cli("detect", "--detector", tmp_path / "none.onnx", "--images", images, "-o", tmp_path / "o")
    assert code == 2 and err.startswith("stereoloc: error: ") and err.count("\n") == 1
    assert "none.onnx" in err
    code, out, err = cli("detect", "--detector", model, "--images", tmp_path / "nowhere", "-o", tmp_path / "o")
    assert code == 2 and "no images found" in err
    code, out, err = cli("detect", "--detector", tmp_path / "model.pt", "--images", images, "-o", tmp_path / "o")
    assert code == 2 and ".onnx" in err
    code, out, err = cli("detect", "--detector", model, "--images", images, "-o", tmp_path / "o",
                         "--classes", "elephant")
    assert code == 2 and "unknown class 'elephant'" in err
    code, out, err = cli("detect", "--detector", "stereo", "--images", images, "-o", tmp_path / "o")
    assert code == 2 and "--rig" in err


def _truth_folder(tmp_path, boxes, cls, drop_last=False):
    from stereoloc.detection import Detection

    truth = tmp_path / "truth"
    truth.mkdir()
    for i in range(3):
        dets = [Detection.from_edges(*b, class_name=NAMES[c]) for b, c in zip(boxes, cls)]
        if drop_last and i == 0:
            dets = dets[:-1]
        write_voc(truth / f"frame{i}.xml", dets, image_path=f"frame{i}.png", image_size=(W, H))
    return truth


def test_evaldet_perfect_and_with_an_extra_prediction(setup, tmp_path, cli):
    model, images, boxes, cls, scores = setup
    assert cli("detect", "--detector", model, "--images", images, "-o", tmp_path / "pred")[0] == 0
    truth = _truth_folder(tmp_path, boxes, cls, drop_last=True)
    code, out, err = cli("evaldet", "--pred", tmp_path / "pred", "--truth", truth, "--json", tmp_path / "m.json")
    assert code == 0, err
    assert "P(%)" in out and "AP@0.5(%)" in out and "AP@0.5:0.95(%)" in out
    assert "confidence >= 0.25 and IoU >= 0.5" in out
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    # the lowest-scored class ('post') has one unlabelled prediction in frame0: P = 2/3. All three
    # have the same score; ties keep image order, so the FP comes first: AP = 2/3
    post = lines["post"]
    assert post[1:7] == ["2", "2", "3", "2", "1", "0"]
    assert post[7] == "66.7" and post[8] == "100.0" and post[10] == "66.7"
    assert lines["trunk"][7:] == ["100.0"] * 5
    import json

    m = json.loads((tmp_path / "m.json").read_text())
    assert m["metrics"]["overall"]["tp"] == 8 and m["metrics"]["overall"]["fp"] == 1


def test_evaldet_reads_yolo_predictions_with_sizes_from_voc_labels(setup, tmp_path, cli):
    model, images, boxes, cls, scores = setup
    cli("detect", "--detector", model, "--images", images, "-o", tmp_path / "pred", "--format", "yolo")
    truth = _truth_folder(tmp_path, boxes, cls)
    code, out, err = cli("evaldet", "--pred", tmp_path / "pred", "--truth", truth)
    assert code == 0, err
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    assert lines["all"][7:] == ["100.0"] * 5


def test_evaldet_missing_and_broken_files(setup, tmp_path, cli):
    model, images, boxes, cls, scores = setup
    pred = tmp_path / "pred"
    cli("detect", "--detector", model, "--images", images, "-o", pred)
    (pred / "frame2.xml").unlink()
    truth = _truth_folder(tmp_path, boxes, cls)
    (truth / "frame9.xml").write_text("<annotation><object></object></annotation>")
    code, out, err = cli("evaldet", "--pred", pred, "--truth", truth)
    assert code == 1
    assert "frame9.xml" in err and "1 images without a prediction file" in out
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    assert lines["all"][8] == "66.7"              # recall: frame2's trunks are missed
    code, out, err = cli("evaldet", "--pred", pred, "--truth", tmp_path / "nope")
    assert code == 2 and "not a folder" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    code, out, err = cli("evaldet", "--pred", pred, "--truth", empty)
    assert code == 2 and "no label files" in err
    code, out, err = cli("evaldet", "--pred", pred, "--truth", truth, "--conf", "3")
    assert code == 2 and "--conf" in err


def test_evaldet_one_class_each_side_with_different_names(tmp_path, cli):
    from stereoloc.detection import Detection

    pred, truth = tmp_path / "p", tmp_path / "t"
    pred.mkdir()
    truth.mkdir()
    write_voc(pred / "a.xml", [Detection(10, 10, 50, 200, score=0.8, class_name="class0")],
              image_path="a.png", image_size=(640, 480))
    write_voc(truth / "a.xml", [Detection(10, 10, 50, 200, class_name="pear_trunk")],
              image_path="a.png", image_size=(640, 480))
    (pred / "b.xml").write_text("")                         # an unlabelled image: skipped
    code, out, err = cli("evaldet", "--pred", pred, "--truth", truth)
    assert code == 0, err
    assert "comparing them as one class" in out and "have no label file" in out
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    assert lines["all"][7:] == ["100.0"] * 5


@pytest.mark.slow
def test_detect_stereo_finder_on_a_simulated_pair(tmp_path, cli):
    """`--detector stereo` pairs left/right by name in --images and writes boxes that
    evaldet scores against the simulator's labels."""
    import simcache
    from stereoloc.io.simfiles import write_orchard

    pair = simcache.orchard_pair_full("example", 1)
    scene = tmp_path / "scene"
    write_orchard(pair, scene)
    code, out, err = cli("detect", "--detector", "stereo", "--rig", scene / "rig.yaml", "--images", scene,
                         "-o", tmp_path / "found")
    assert code == 0, err
    assert "wrote 1 VOC box files" in out
    found = read_boxes(tmp_path / "found" / "left.xml")
    assert len(found) >= 8 and all(d.class_name == "trunk" for d in found)
    truth = tmp_path / "truth"
    truth.mkdir()
    (truth / "left.xml").write_text((scene / "boxes.xml").read_text())
    code, out, err = cli("evaldet", "--pred", tmp_path / "found", "--truth", truth)
    assert code == 0, err
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    # recall at IoU 0.5 of the labelled boxes (small far boxes miss 0.5 by their tops)
    assert float(lines["trunk"][8]) >= 70.0
    code, out, err = cli("detect", "--detector", "stereo", "--rig", scene / "rig.yaml", "--images",
                         scene / "left.png", "-o", tmp_path / "f2")
    assert code == 2 and "no stereo pairs" in err


def test_evaldet_nothing_readable(tmp_path, cli):
    pred, truth = tmp_path / "p", tmp_path / "t"
    pred.mkdir()
    truth.mkdir()
    (truth / "a.xml").write_text("<html/>")
    code, out, err = cli("evaldet", "--pred", pred, "--truth", truth)
    assert code == 2 and "no image could be evaluated" in err and "a.xml" in err


def test_evaldet_yolo_labels_sized_from_images(setup, tmp_path, cli):
    """YOLO labels (normalised) get their image size from --images."""
    from stereoloc.detection import Detection
    from stereoloc.io.boxes import write_yolo

    model, images, boxes, cls, scores = setup
    cli("detect", "--detector", model, "--images", images, "-o", tmp_path / "pred")
    labels = tmp_path / "labels"
    labels.mkdir()
    for i in range(3):
        write_yolo(labels / f"frame{i}.txt", [Detection.from_edges(*b, class_id=int(c), class_name=NAMES[c])
                                              for b, c in zip(boxes, cls)], image_size=(W, H))
    (labels / "classes.txt").write_text("trunk\npost\nperson\n")
    code, out, err = cli("evaldet", "--pred", tmp_path / "pred", "--truth", labels, "--images", images)
    assert code == 0, err
    lines = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    assert lines["all"][7:] == ["100.0"] * 5
