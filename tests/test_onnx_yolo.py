"""OnnxDetector: every output layout, built as a real ONNX graph whose output is a known tensor.

Each test model is ``images -> Constant``: onnxruntime runs it like any exported detector, and
the output holds boxes placed in the model's input by an independent letterbox computation
(below, from the YOLO definition, not from the module). Decoding must give the planted boxes
back in original-image pixels.
"""
from __future__ import annotations

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402

from stereoloc.detection import Detection  # noqa: E402
from stereoloc.detectors.onnx_yolo import (  # noqa: E402
    OnnxDetector, letterbox, nms_xyxy, plan_letterbox, yolov5_anchor_count)
from stereoloc.errors import DetectorError  # noqa: E402

#: Decoded boxes must be within this of the planted ones (original-image pixels).
DECODE_TOL_PX = 0.5
#: The real YOLOv8n against its README's reference boxes.
REAL_MODEL_TOL_PX = 2.0
OPSET = 17

#: Non-square images: landscape, portrait, and sizes that do not scale to whole pixels.
IMAGE_SIZES = [(1280, 720), (600, 1000), (1001, 599)]


# -- building models -----------------------------------------------------------------------------
def make_model(path, output, *, input_shape=(1, 3, 640, 640), metadata=None, extra_outputs=(),
               input_type=TensorProto.FLOAT):
    """An ONNX file whose single image input yields ``output`` (plus optional extra outputs)."""
    nodes, outs = [], []
    for name, arr in [("output0", output), *extra_outputs]:
        arr = np.asarray(arr, dtype=np.float32)
        nodes.append(helper.make_node("Constant", [], [name], value=numpy_helper.from_array(arr, name + "_v")))
        outs.append(helper.make_tensor_value_info(name, TensorProto.FLOAT, list(arr.shape)))
    graph = helper.make_graph(nodes, "known_output",
                              [helper.make_tensor_value_info("images", input_type, list(input_shape))],
                              outs)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    if metadata:
        helper.set_model_props(model, {k: str(v) for k, v in metadata.items()})
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


def reference_letterbox(w, h, size=640):
    """YOLO letterbox, written out: scale to fit, centre, pad (left/top get the smaller half)."""
    r = min(size / w, size / h)
    rw, rh = round(w * r), round(h * r)
    left, top = (size - rw) // 2, (size - rh) // 2
    return rw / w, rh / h, left, top


def to_input(boxes_xyxy, w, h, size=640):
    sx, sy, left, top = reference_letterbox(w, h, size)
    b = np.asarray(boxes_xyxy, dtype=np.float64)
    return np.stack([b[:, 0] * sx + left, b[:, 1] * sy + top, b[:, 2] * sx + left, b[:, 3] * sy + top], 1)


def cxcywh(xyxy):
    return np.stack([(xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2,
                     xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]], 1)


def truth_boxes(w, h):
    """Three well-separated boxes (continuous edges, original pixels), classes, scores."""
    boxes = np.array([[0.1 * w + 0.3, 0.2 * h + 0.7, 0.25 * w, 0.9 * h],
                      [0.4 * w, 0.1 * h + 0.2, 0.55 * w + 0.4, 0.5 * h],
                      [0.7 * w + 0.6, 0.6 * h, 0.95 * w, 0.95 * h + 0.1]])
    return boxes, np.array([0, 2, 1]), np.array([0.9, 0.8, 0.6])


def v8_output(w, h, n=8400, n_cls=3):
    boxes, cls, scores = truth_boxes(w, h)
    cls = cls % n_cls
    out = np.zeros((1, 4 + n_cls, n), np.float32)
    out[0, :4, :] = 10.0                                  # empty anchors: tiny boxes, score 0
    idx = [5, 4000, n - 1]
    out[0][:4, idx] = cxcywh(to_input(boxes, w, h)).T
    out[0, 4 + cls, idx] = scores
    out[0, 4 + (cls + 1) % n_cls, idx] = 0.1             # a weaker second class must not win
    return out, boxes, cls, scores


def v5_output(w, h, n_cls=3, n=25200, obj=0.95):
    boxes, cls, scores = truth_boxes(w, h)
    cls = cls % n_cls
    out = np.zeros((1, n, 5 + n_cls), np.float32)
    idx = [7, n // 2, n - 3]
    out[0, idx, :4] = cxcywh(to_input(boxes, w, h))
    out[0, idx, 4] = obj
    out[0, idx, 5 + cls] = scores
    return out, boxes, cls, scores * obj


def e2e_output(w, h, n=300):
    boxes, cls, scores = truth_boxes(w, h)
    out = np.zeros((1, n, 6), np.float32)
    out[0, :3, :4] = to_input(boxes, w, h)
    out[0, :3, 4] = scores
    out[0, :3, 5] = cls
    return out, boxes, cls, scores


def blank(w, h):
    return np.full((h, w, 3), 60, np.uint8)


def assert_boxes(dets, boxes, cls, scores, tol=DECODE_TOL_PX):
    assert len(dets) == len(boxes)
    order = np.argsort(-scores)
    for d, i in zip(dets, order):
        assert np.allclose(d.edges(), boxes[i], atol=tol), (d.edges(), boxes[i])
        assert d.class_id == cls[i]
        assert d.score == pytest.approx(scores[i], abs=1e-5)


# -- letterbox ------------------------------------------------------------------------------------
@pytest.mark.parametrize("w,h", IMAGE_SIZES)
def test_letterbox_places_the_image_where_the_mapping_says(w, h):
    """An image whose red channel is its column and blue its row (float, so exact): bilinear
    resizing reproduces linear functions, so every blob pixel tells which original point it
    samples, which must be where the letterbox mapping says."""
    plan = plan_letterbox(w, h, (640, 640))
    sx, sy, left, top = reference_letterbox(w, h)
    assert (plan.scale_x, plan.scale_y, plan.pad_left_px, plan.pad_top_px) == (sx, sy, left, top)
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    img = np.dstack([v, np.zeros_like(u), u])          # BGR: B = row, R = column
    blob = letterbox(img, plan)
    assert blob.shape == (1, 3, 640, 640) and blob.dtype == np.float32
    j = np.arange(left + 2, left + plan.resized_w - 2)
    i = np.arange(top + 2, top + plan.resized_h - 2)
    # blob pixel centre j (edge coordinate j + 0.5) samples original edge coordinate
    # (j + 0.5 - left) / sx, i.e. pixel-centre column (j + 0.5 - left) / sx - 0.5
    col = blob[0, 0, top + plan.resized_h // 2, j] * 255.0
    row = blob[0, 2, i, left + plan.resized_w // 2] * 255.0
    assert np.allclose(col, (j + 0.5 - left) / sx - 0.5, atol=1e-2)
    assert np.allclose(row, (i + 0.5 - top) / sy - 0.5, atol=1e-2)
    # the pad is grey 114 and the mapping is invertible
    pad = blob[0, 1, 0, 0] if top or left else blob[0, 1, -1, -1]
    assert pad == pytest.approx(114 / 255)
    box = np.array([[10.0, 20.0, 0.5 * w, 0.7 * h]])
    assert np.allclose(plan.original_from_input(plan.input_from_original(box)), box)
    assert np.allclose(plan.input_from_original(box), to_input(box, w, h))


def test_letterbox_bgr_to_rgb_and_scale():
    img = np.zeros((64, 64, 3), np.uint8)
    img[..., 0] = 255                     # pure blue in BGR
    blob = letterbox(img, plan_letterbox(64, 64, (64, 64)))
    assert blob[0, 2].min() == pytest.approx(1.0) and blob[0, 0].max() == 0.0


def test_dynamic_plan_pads_only_to_the_stride():
    plan = plan_letterbox(1280, 720, (640, 640), stride=32, auto=True)
    assert (plan.input_w, plan.input_h, plan.resized_h, plan.pad_top_px) == (640, 384, 360, 12)


def test_yolov5_anchor_count():
    assert yolov5_anchor_count(640, 640) == 25200


# -- layouts --------------------------------------------------------------------------------------
@pytest.mark.parametrize("w,h", IMAGE_SIZES)
def test_v8_layout_decodes_known_boxes(tmp_path, w, h):
    out, boxes, cls, scores = v8_output(w, h)
    meta = {"names": {0: "trunk", 1: "post", 2: "person"}, "author": "Ultralytics", "stride": 32}
    det = OnnxDetector(make_model(tmp_path / "v8.onnx", out, metadata=meta))
    assert det.layout == "v8" and det.names[0] == "trunk"
    dets = det.detect(blank(w, h))
    assert_boxes(dets, boxes, cls, scores)
    assert [d.class_name for d in dets] == ["trunk", "person", "post"]


@pytest.mark.parametrize("w,h", IMAGE_SIZES)
def test_v5_layout_decodes_known_boxes_with_objectness(tmp_path, w, h):
    out, boxes, cls, scores = v5_output(w, h)
    det = OnnxDetector(make_model(tmp_path / "v5.onnx", out, metadata={"stride": 32,
                                  "names": ["a", "b", "c"]}))
    assert det.layout == "v5"
    assert_boxes(det.detect(blank(w, h)), boxes, cls, scores)


@pytest.mark.parametrize("w,h", IMAGE_SIZES)
def test_e2e_layout_decodes_known_boxes(tmp_path, w, h):
    out, boxes, cls, scores = e2e_output(w, h)
    det = OnnxDetector(make_model(tmp_path / "e2e.onnx", out,
                                  metadata={"end2end": True, "names": {0: "a", 1: "b", 2: "c"}}))
    assert det.layout == "e2e"
    assert_boxes(det.detect(blank(w, h)), boxes, cls, scores)


def test_v8_without_metadata_from_the_shape(tmp_path):
    out, boxes, cls, scores = v8_output(1280, 720)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    assert det.layout == "v8" and det.names == {}
    dets = det.detect(blank(1280, 720))
    assert_boxes(dets, boxes, cls, scores)
    assert dets[0].class_name == "class0"


def test_dynamic_input_uses_metadata_size_and_stride_padding(tmp_path):
    w, h = 1280, 720
    boxes, cls, scores = truth_boxes(w, h)
    sx = sy = 640 / 1280
    xy = np.stack([boxes[:, 0] * sx, boxes[:, 1] * sy + 12, boxes[:, 2] * sx, boxes[:, 3] * sy + 12], 1)
    out = np.zeros((1, 7, 5040), np.float32)
    out[0, :4, :3] = cxcywh(xy).T
    out[0, 4 + cls, np.arange(3)] = scores
    det = OnnxDetector(make_model(tmp_path / "dyn.onnx", out, input_shape=["batch", 3, "h", "w"],
                                  metadata={"imgsz": [640, 640], "stride": 32}))
    assert det.dynamic_input and det.input_wh == (640, 640)
    blob, plan = det.preprocess(blank(w, h))
    assert blob.shape == (1, 3, 384, 640)
    assert_boxes(det.detect(blank(w, h)), boxes, cls, scores)


# -- single-class YOLOv5 (1, 25200, 6) versus end-to-end (1, N, 6) ----------------------------------
def test_single_class_v5_from_names_metadata(tmp_path):
    out, boxes, cls, scores = v5_output(1280, 720, n_cls=1)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out, metadata={"names": {0: "trunk"}, "stride": 32}))
    assert det.layout == "v5"
    dets = det.detect(blank(1280, 720))
    assert len(dets) == 3 and all(d.class_name == "trunk" for d in dets)


def test_single_class_v5_without_metadata_from_anchor_count(tmp_path):
    out, *_ = v5_output(1280, 720, n_cls=1)
    assert out.shape == (1, 25200, 6)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    assert det.layout == "v5"


def test_single_class_e2e_from_ultralytics_metadata(tmp_path):
    out, boxes, cls, scores = e2e_output(1280, 720, n=300)
    out[0, :3, 5] = 0
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out,
                                  metadata={"names": {0: "trunk"}, "author": "Ultralytics"}))
    assert det.layout == "e2e"
    dets = det.detect(blank(1280, 720))
    assert np.allclose([d.edges() for d in dets], boxes[np.argsort(-scores)], atol=DECODE_TOL_PX)


def test_e2e_from_values_when_no_metadata(tmp_path):
    out, boxes, cls, scores = e2e_output(1280, 720, n=300)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    assert det.layout is None                         # undecidable from the shape alone
    assert_boxes(det.detect(blank(1280, 720)), boxes, cls, scores)


def test_v5_from_values_when_no_metadata(tmp_path):
    out, boxes, cls, scores = v5_output(1280, 720, n_cls=1, n=1000)
    out[0, :, 5] = np.where(out[0, :, 4] > 0, 0.87, 0.0)   # sigmoided class score, not an integer
    dets = OnnxDetector(make_model(tmp_path / "m.onnx", out)).detect(blank(1280, 720))
    assert len(dets) == 3
    assert dets[0].score == pytest.approx(0.95 * 0.87, abs=1e-5)


def test_ambiguous_values_raise_asking_for_layout(tmp_path):
    out = np.zeros((1, 300, 6), np.float32)
    out[0, 0] = [100, 100, 20, 30, 0.9, 0.0]          # integral class, but x2 < x1
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    with pytest.raises(DetectorError, match="--layout"):
        det.detect(blank(640, 480))


def test_layout_override(tmp_path):
    out, boxes, cls, scores = v5_output(1280, 720, n_cls=1)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out), layout="v5")
    assert det.layout == "v5"
    # forcing e2e on the same tensor reads cx, cy, w, h as corners (x2 < x1: no box survives),
    # which proves the override is obeyed
    det_e2e = OnnxDetector(tmp_path / "m.onnx", layout="e2e")
    assert det_e2e.layout == "e2e"
    a = det.detect(blank(1280, 720))
    b = det_e2e.detect(blank(1280, 720))
    assert len(a) == 3 and [d.edges() for d in a] != [d.edges() for d in b]


def test_forced_layout_that_does_not_fit_the_shape(tmp_path):
    out, *_ = v8_output(640, 640)
    with pytest.raises(DetectorError, match=r"\(1, 7, 8400\)"):
        OnnxDetector(make_model(tmp_path / "m.onnx", out), layout="e2e")


@pytest.mark.parametrize("shape", [(1, 3, 2), (2, 84, 8400), (1, 4, 100), (1, 100)])
def test_other_layouts_give_one_line_error_naming_the_shape(tmp_path, shape):
    out = np.zeros(shape, np.float32)
    with pytest.raises(DetectorError) as e:
        OnnxDetector(make_model(tmp_path / "m.onnx", out))
    msg = str(e.value)
    assert "\n" not in msg and "m.onnx" in msg
    assert "(" + ", ".join(map(str, shape)) + ")" in msg
    assert "(1, 4+C, N)" in msg and "(1, N, 5+C)" in msg and "(1, N, 6)" in msg


def test_names_that_fit_no_layout(tmp_path):
    out = np.zeros((1, 100, 12), np.float32)
    with pytest.raises(DetectorError, match="3 class names"):
        OnnxDetector(make_model(tmp_path / "m.onnx", out, metadata={"names": ["a", "b", "c"]}))


def test_two_candidate_outputs_are_refused(tmp_path):
    out = np.zeros((1, 7, 100), np.float32)
    with pytest.raises(DetectorError, match="output1"):
        OnnxDetector(make_model(tmp_path / "m.onnx", out, extra_outputs=[("output1", out)]))


# -- thresholds, classes, NMS, clipping ---------------------------------------------------------------
def test_conf_threshold_and_class_filter(tmp_path):
    out, boxes, cls, scores = v8_output(1280, 720)
    path = make_model(tmp_path / "m.onnx", out, metadata={"names": {0: "trunk", 1: "post", 2: "person"}})
    assert len(OnnxDetector(path, conf=0.7).detect(blank(1280, 720))) == 2
    only = OnnxDetector(path, classes=["person", 0]).detect(blank(1280, 720))
    assert sorted(d.class_name for d in only) == ["person", "trunk"]
    assert [d.class_id for d in OnnxDetector(path, classes=["1"]).detect(blank(1280, 720))] == [1]
    with pytest.raises(DetectorError, match="unknown class 'tree'"):
        OnnxDetector(path, classes=["tree"])


def test_class_filter_v5_and_e2e(tmp_path):
    out, *_ = v5_output(1280, 720)
    assert [d.class_id for d in OnnxDetector(make_model(tmp_path / "a.onnx", out), classes=[2])
            .detect(blank(1280, 720))] == [2]
    out, *_ = e2e_output(1280, 720)
    assert [d.class_id for d in OnnxDetector(make_model(tmp_path / "b.onnx", out), classes=[1],
                                              layout="e2e").detect(blank(1280, 720))] == [1]


def test_nms_is_class_aware(tmp_path):
    w, h = 1280, 720
    boxes = np.array([[100, 100, 300, 500], [104, 102, 302, 505], [106, 100, 300, 498.0]])
    out = np.zeros((1, 6, 100), np.float32)
    out[0, :4, :3] = cxcywh(to_input(boxes, w, h)).T
    out[0, 4, 0], out[0, 4, 1], out[0, 5, 2] = 0.9, 0.8, 0.7    # two of class 0, one of class 1
    dets = OnnxDetector(make_model(tmp_path / "m.onnx", out)).detect(blank(w, h))
    assert [(d.class_id, round(d.score, 2)) for d in dets] == [(0, 0.9), (1, 0.7)]
    dets = OnnxDetector(tmp_path / "m.onnx", iou=0.99).detect(blank(w, h))
    assert len(dets) == 3


def slow_nms(boxes, scores, iou, cls):
    order = sorted(range(len(boxes)), key=lambda i: -scores[i])
    keep = []
    for i in order:
        ok = True
        for j in keep:
            if cls[i] != cls[j]:
                continue
            xx1, yy1 = max(boxes[i][0], boxes[j][0]), max(boxes[i][1], boxes[j][1])
            xx2, yy2 = min(boxes[i][2], boxes[j][2]), min(boxes[i][3], boxes[j][3])
            inter = max(0, xx2 - xx1) * max(0, yy2 - yy1)
            area = lambda b: (b[2] - b[0]) * (b[3] - b[1])  # noqa: E731
            if inter / (area(boxes[i]) + area(boxes[j]) - inter) > iou:
                ok = False
                break
        if ok:
            keep.append(i)
    return keep


def test_nms_matches_a_slow_reference():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 200, (300, 2))
    wh = rng.uniform(10, 60, (300, 2))
    boxes = np.hstack([xy, xy + wh])
    scores = rng.uniform(0.3, 1.0, 300)
    cls = rng.integers(0, 3, 300)
    keep = nms_xyxy(boxes, scores, 0.45, cls, max_det=1000)
    assert list(keep) == slow_nms(boxes, scores, 0.45, cls)


def test_boxes_are_clipped_and_boxes_in_the_padding_dropped(tmp_path):
    w, h = 1280, 720
    boxes = np.array([[-40.0, 600.0, 100.0, 760.0],      # crosses the left and bottom edges
                      [10.0, -30.0, 80.0, -5.0]])        # wholly above the image, in the padding
    out = np.zeros((1, 5, 50), np.float32)
    out[0, :4, :2] = cxcywh(to_input(boxes, w, h)).T
    out[0, 4, :2] = [0.9, 0.8]
    dets = OnnxDetector(make_model(tmp_path / "m.onnx", out)).detect(blank(w, h))
    assert len(dets) == 1
    d = dets[0]
    assert (d.xmin, d.ymax) == (0.0, h - 1.0)
    assert d.xmax == pytest.approx(99.0, abs=DECODE_TOL_PX) and d.ymin == pytest.approx(600, abs=DECODE_TOL_PX)


def test_detect_pair_uses_the_left_image(tmp_path):
    out, boxes, cls, scores = v8_output(1280, 720)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    assert det.detect_pair(blank(1280, 720), blank(1280, 720)) == det.detect(blank(1280, 720))


def test_grayscale_and_bgra_images(tmp_path):
    out, *_ = v8_output(1280, 720)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    assert len(det.detect(np.zeros((720, 1280), np.uint8))) == 3
    assert len(det.detect(np.zeros((720, 1280, 4), np.uint8))) == 3
    with pytest.raises(DetectorError, match="image"):
        det.detect(np.zeros((0, 0, 3), np.uint8))


# -- load errors ------------------------------------------------------------------------------------
def test_load_errors(tmp_path):
    with pytest.raises(DetectorError, match="no such model file"):
        OnnxDetector(tmp_path / "missing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(DetectorError, match="not a loadable ONNX model") as e:
        OnnxDetector(bad)
    assert "\n" not in str(e.value)
    out, *_ = v8_output(640, 640)
    good = make_model(tmp_path / "m.onnx", out)
    with pytest.raises(DetectorError, match="conf"):
        OnnxDetector(good, conf=1.5)
    with pytest.raises(DetectorError, match="iou"):
        OnnxDetector(good, iou=0.0)
    with pytest.raises(DetectorError, match="layout"):
        OnnxDetector(good, layout="v7")
    with pytest.raises(DetectorError, match="NoSuchExecutionProvider"):
        OnnxDetector(good, providers=["NoSuchExecutionProvider"])
    with pytest.raises(DetectorError, match=r"expected \(1, 3, H, W\)"):
        OnnxDetector(make_model(tmp_path / "r.onnx", out, input_shape=[1, 640, 640]))


def test_inference_failure_is_a_detector_error(tmp_path):
    out, *_ = v8_output(640, 640)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out))
    with pytest.raises(DetectorError, match="inference failed"):
        det.infer(np.zeros((1, 3, 10, 10), np.float32))


# -- the real exported YOLOv8n ------------------------------------------------------------------------
#: ../shared/data/README.md section 7: (class, score, x1 y1 x2 y2 in original bus.jpg pixels).
BUS_REFERENCE = [("person", 0.899, (50.5, 397.8, 243.5, 903.4)),
                 ("person", 0.896, (221.4, 407.7, 342.8, 856.2)),
                 ("person", 0.890, (671.6, 372.3, 809.8, 879.2)),
                 ("bus", 0.822, (34.4, 230.8, 800.0, 766.4)),
                 ("person", 0.312, (0.1, 561.7, 55.8, 868.2))]


def test_real_yolov8n_reproduces_the_reference_boxes_on_bus(shared_data):
    from stereoloc.io.images import read_image

    folder = shared_data / "yolov8n_int8_onnx"
    det = OnnxDetector(folder / "yolov8n_int8.onnx", conf=0.25, iou=0.45)
    assert det.layout == "v8" and det.input_wh == (640, 640) and len(det.names) == 80
    dets = det.detect(read_image(folder / "bus.jpg"))
    assert len(dets) == len(BUS_REFERENCE)
    for d, (name, score, box) in zip(dets, BUS_REFERENCE):
        assert d.class_name == name
        assert d.score == pytest.approx(score, abs=0.002)
        assert np.allclose(d.edges(), box, atol=REAL_MODEL_TOL_PX)
    buses = OnnxDetector(folder / "yolov8n_int8.onnx", classes=["bus"]).detect(read_image(folder / "bus.jpg"))
    assert [d.class_name for d in buses] == ["bus"]
    assert isinstance(buses[0], Detection)


def test_two_inputs_are_refused(tmp_path):
    out = np.zeros((1, 7, 100), np.float32)
    node = helper.make_node("Constant", [], ["output0"], value=numpy_helper.from_array(out, "v"))
    graph = helper.make_graph(
        [node], "two_inputs",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 640, 640]),
         helper.make_tensor_value_info("extra", TensorProto.FLOAT, [1])],
        [helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(out.shape))])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    model.ir_version = 8
    onnx.save(model, str(tmp_path / "m.onnx"))
    with pytest.raises(DetectorError, match="expected one image input"):
        OnnxDetector(tmp_path / "m.onnx")


def test_dynamic_output_shape_is_checked_per_output(tmp_path):
    """An output with a dynamic N is decided when it arrives; a wrong batch is refused then."""
    det_out = np.zeros((1, 7, 100), np.float32)
    path = make_model(tmp_path / "m.onnx", det_out)
    det = OnnxDetector(path)
    det.layout = None                    # as for a model whose output shape is dynamic
    det._out_shape_static = None
    blob, plan = det.preprocess(blank(640, 480))
    assert det.postprocess(det_out, plan) == []
    with pytest.raises(DetectorError, match=r"\(2, 7, 100\)"):
        det.postprocess(np.zeros((2, 7, 100), np.float32), plan)


def test_half_precision_input(tmp_path):
    """A model exported with ``half=True`` takes a float16 blob."""
    out, boxes, cls, scores = v8_output(1280, 720)
    det = OnnxDetector(make_model(tmp_path / "h.onnx", out, input_type=TensorProto.FLOAT16))
    blob, _ = det.preprocess(blank(1280, 720))
    assert blob.dtype == np.float16 and blob[0, 0, 0, 0] == np.float16(114 / 255)
    assert_boxes(det.detect(blank(1280, 720)), boxes, cls, scores)


def test_single_class_e2e_with_names_is_not_decoded_as_v5(tmp_path):
    # a (1, 300, 6) output with names {0: 'trunk'}: 300 candidates cannot be a YOLOv5 head at
    # 640x640 (25,200), so the names must not force v5 (that decoded 0 boxes)
    out, boxes, cls, scores = e2e_output(1280, 720, n=300)
    out[0, :3, 5] = 0
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out, metadata={"names": {0: "trunk"}}))
    dets = det.detect(blank(1280, 720))
    assert len(dets) == 3 and all(d.class_name == "trunk" for d in dets)
    assert np.allclose([d.edges() for d in dets], boxes[np.argsort(-scores)], atol=DECODE_TOL_PX)


def test_single_class_v5_p6_anchor_count(tmp_path):
    n = 3 * sum((640 // s) ** 2 for s in (8, 16, 32, 64))
    out, *_ = v5_output(1280, 720, n_cls=1, n=n)
    det = OnnxDetector(make_model(tmp_path / "m.onnx", out, metadata={"names": {0: "trunk"}}))
    assert det.layout == "v5"
    assert len(det.detect(blank(1280, 720))) == 3
