"""YOLO detectors exported to ONNX (YOLOv5, YOLOv8/v11, end-to-end exports), run with onnxruntime.

The three output layouts met in practice, for one image (batch 1), ``C`` classes and ``N``
candidates:

``v5``
    ``(1, N, 5 + C)``: ``cx, cy, w, h, objectness, class scores...`` (the YOLOv5 repository's
    export; ``N = 25200`` at 640x640). The confidence is ``objectness * class score``.
``v8``
    ``(1, 4 + C, N)``: ``cx, cy, w, h, class scores...`` (Ultralytics YOLOv8/v11 without NMS;
    ``N = 8400`` at 640x640); no objectness row, scores already sigmoided.
``e2e``
    ``(1, N, 6)``: ``x1, y1, x2, y2, score, class`` after NMS inside the model (Ultralytics
    ``nms=True`` or ``end2end`` exports, YOLOv10/26).

A single-class YOLOv5 export is ``(1, 25200, 6)``, the same shape family as an end-to-end one.
The layout is decided, in order: from the ``layout=`` argument; from the model metadata
(Ultralytics' ``end2end`` / ``nms`` / ``author``, and the number of class ``names``, which
decides every case but one class with six columns); from ``N`` (a YOLOv5 head has exactly the
anchor count of its input size, P5 or P6 strides); from the values (an end-to-end export's class
column holds integers and its boxes have ``x2 >= x1``). Anything else is a
:class:`~stereoloc.errors.DetectorError` that names the shapes.

Coordinates: the model sees a letterboxed image (resized with the aspect kept, padded with grey
114). Its boxes are continuous edges in that image; :class:`Letterbox` undoes the scale and the
pad exactly (one scale per axis, from the integer resized size) and boxes become
:class:`~stereoloc.detection.Detection` values in the ORIGINAL image through
:meth:`Detection.from_edges`, clipped to the image.
"""
from __future__ import annotations

import ast
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..detection import Detection
from ..errors import DetectorError

__all__ = ["LAYOUTS", "Letterbox", "letterbox", "OnnxDetector", "yolov5_anchor_count", "nms_xyxy"]

#: The output layouts this module decodes.
LAYOUTS = ("v5", "v8", "e2e")
#: The grey YOLO pads with (Ultralytics, YOLOv5).
PAD_VALUE = 114
#: Candidates kept (best scores first) before NMS, as Ultralytics' ``max_nms``.
MAX_NMS_CANDIDATES = 30000
_LAYOUT_TEXT = ("YOLOv5 (1, N, 5+C), YOLOv8/v11 (1, 4+C, N) or end-to-end (1, N, 6) "
                "x1 y1 x2 y2 score class")


# ---------------------------------------------------------------------------------------------
# letterbox
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Letterbox:
    """How an original image was placed in the model's input.

    A continuous coordinate ``x`` of the original image lands at ``x * scale_x + pad_left_px``
    in the model input (and the same in y). The resized image is ``resized_w x resized_h``
    pixels, so ``scale_x = resized_w / width`` exactly (cv2.resize maps continuous edges
    linearly), which can differ from ``scale_y`` by a rounding.
    """

    width: int                 #: original image width, px
    height: int                #: original image height, px
    input_w: int               #: model input width, px
    input_h: int               #: model input height, px
    resized_w: int
    resized_h: int
    pad_left_px: int
    pad_top_px: int

    @property
    def scale_x(self) -> float:
        return self.resized_w / self.width

    @property
    def scale_y(self) -> float:
        return self.resized_h / self.height

    def original_from_input(self, xyxy: np.ndarray) -> np.ndarray:
        """Continuous edges ``(K, 4)`` x1 y1 x2 y2 in the model input -> in the original image."""
        out = np.empty_like(xyxy, dtype=np.float64)
        out[:, 0::2] = (xyxy[:, 0::2] - self.pad_left_px) / self.scale_x
        out[:, 1::2] = (xyxy[:, 1::2] - self.pad_top_px) / self.scale_y
        return out

    def input_from_original(self, xyxy: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`original_from_input` (used by tests and tools)."""
        xyxy = np.asarray(xyxy, dtype=np.float64)
        out = np.empty_like(xyxy)
        out[..., 0::2] = xyxy[..., 0::2] * self.scale_x + self.pad_left_px
        out[..., 1::2] = xyxy[..., 1::2] * self.scale_y + self.pad_top_px
        return out


def plan_letterbox(width: int, height: int, target_wh: tuple[int, int], *, stride: int = 32,
                   auto: bool = False) -> Letterbox:
    """Place a ``width x height`` image into ``target_wh`` keeping its aspect ratio.

    With ``auto`` (a model with a dynamic input size) the padding is only what makes each side
    a multiple of ``stride``; otherwise the image is padded to exactly ``target_wh``. The pad is
    split evenly, the odd pixel going right/bottom, as Ultralytics and YOLOv5 do.
    """
    tw, th = int(target_wh[0]), int(target_wh[1])
    r = min(tw / width, th / height)
    rw, rh = max(1, int(round(width * r))), max(1, int(round(height * r)))
    dw, dh = tw - rw, th - rh
    if auto:
        dw, dh = (-rw) % stride, (-rh) % stride
    left = int(round(dw / 2 - 0.1))
    top = int(round(dh / 2 - 0.1))
    return Letterbox(width=int(width), height=int(height), input_w=rw + dw, input_h=rh + dh,
                     resized_w=rw, resized_h=rh, pad_left_px=left, pad_top_px=top)


def letterbox(image_bgr: np.ndarray, plan: Letterbox, *, dtype=np.float32) -> np.ndarray:
    """The model's input blob ``(1, 3, input_h, input_w)``: resized, padded with 114, RGB, /255.

    Written plane by plane into a fresh array (``cv2.dnn.blobFromImage`` on the padded image
    costs several times more for the same result).
    """
    import cv2

    img = image_bgr
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if (img.shape[1], img.shape[0]) != (plan.resized_w, plan.resized_h):
        img = cv2.resize(img, (plan.resized_w, plan.resized_h), interpolation=cv2.INTER_LINEAR)
    blob = np.empty((1, 3, plan.input_h, plan.input_w), dtype=dtype)
    t, l = plan.pad_top_px, plan.pad_left_px
    b, r = t + plan.resized_h, l + plan.resized_w
    pad = dtype(PAD_VALUE / 255.0)
    blob[0, :, :t, :] = pad
    blob[0, :, b:, :] = pad
    blob[0, :, t:b, :l] = pad
    blob[0, :, t:b, r:] = pad
    scale = dtype(1.0 / 255.0)
    planes = cv2.split(img)
    for c in range(3):                       # blob channel c = RGB; image plane 2 - c = BGR
        np.multiply(planes[2 - c], scale, out=blob[0, c, t:b, l:r], casting="unsafe")
    return blob


def yolov5_anchor_count(input_w: int, input_h: int, strides: Iterable[int] = (8, 16, 32),
                        anchors_per_cell: int = 3) -> int:
    """Candidates of a YOLOv5 head: 3 anchors per cell of each stride (25200 at 640x640)."""
    return anchors_per_cell * sum((input_w // s) * (input_h // s) for s in strides)


def nms_xyxy(boxes: np.ndarray, scores: np.ndarray, iou: float, class_ids: np.ndarray | None = None,
             max_det: int = 300) -> np.ndarray:
    """Greedy class-aware non-maximum suppression (OpenCV's ``NMSBoxesBatched``).

    Parameters
    ----------
    boxes : (K, 4) float, continuous edges x1 y1 x2 y2
    scores : (K,) float
    iou : float
        A box whose IoU with a better one of the same class exceeds this is dropped.
    class_ids : (K,) int, optional
        Boxes of different classes never suppress each other; ``None`` = class-agnostic.

    Returns
    -------
    (M,) int indices into ``boxes``, best score first.
    """
    import cv2

    k = len(boxes)
    if k == 0:
        return np.zeros(0, dtype=np.int64)
    xywh = np.empty((k, 4), dtype=np.float64)
    xywh[:, :2] = boxes[:, :2]
    xywh[:, 2:] = boxes[:, 2:] - boxes[:, :2]
    cls = np.zeros(k, np.int32) if class_ids is None else np.asarray(class_ids, np.int32)
    keep = cv2.dnn.NMSBoxesBatched(xywh, np.asarray(scores, np.float32), cls, -np.inf, float(iou),
                                   1.0, int(max_det))
    return np.asarray(keep, dtype=np.int64).reshape(-1)


# ---------------------------------------------------------------------------------------------
# metadata
# ---------------------------------------------------------------------------------------------
def _parse_literal(text):
    if not isinstance(text, str):
        return text
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _is_v5_anchor_count(n: int, input_w: int, input_h: int) -> bool:
    """Whether ``n`` candidates is a YOLOv5 head's count at this input (P5 or P6 strides)."""
    return n in (yolov5_anchor_count(input_w, input_h),
                 yolov5_anchor_count(input_w, input_h, strides=(8, 16, 32, 64)))


def names_from_metadata(meta: dict) -> dict[int, str] | None:
    """Class names from the metadata (Ultralytics / YOLOv5 ``names``: a dict or a list)."""
    raw = _parse_literal(meta.get("names"))
    if isinstance(raw, dict):
        try:
            return {int(k): str(v) for k, v in raw.items()}
        except (TypeError, ValueError):
            return None
    if isinstance(raw, (list, tuple)):
        return {i: str(v) for i, v in enumerate(raw)}
    return None


def _truthy(value) -> bool | None:
    if value is None:
        return None
    if isinstance(value, bool):
        return value
    return str(value).strip().lower() in ("true", "1", "yes")


# ---------------------------------------------------------------------------------------------
# the detector
# ---------------------------------------------------------------------------------------------
class OnnxDetector:
    """A YOLO ONNX model as a trunk detector.

    Parameters
    ----------
    model_path : path to the ``.onnx`` file
    conf : float
        Confidence threshold in [0, 1] (YOLOv5: objectness x class score).
    iou : float
        NMS IoU threshold (class-aware; not applied to end-to-end outputs, which are already
        suppressed).
    classes : sequence of int or str, optional
        Keep only these classes (ids, or names from the model's metadata).
    layout : {"v5", "v8", "e2e"}, optional
        Force the output layout instead of deciding it (see the module docs).
    providers : list of str, optional
        onnxruntime execution providers; default ``["CPUExecutionProvider"]``.
    imgsz : int or (w, h), optional
        Input size for a model with a dynamic input (default: the metadata's ``imgsz``, else 640).
    max_det : int
        At most this many boxes per image.

    The session is built once; :meth:`detect` is re-entrant for one thread at a time.
    """

    def __init__(self, model_path: str | os.PathLike, *, conf: float = 0.25, iou: float = 0.45,
                 classes: Sequence[int | str] | None = None, layout: str | None = None,
                 providers: Sequence[str] | None = None, imgsz: int | tuple[int, int] | None = None,
                 max_det: int = 300):
        self.path = Path(model_path)
        if not (0.0 <= float(conf) <= 1.0):
            raise DetectorError(f"must be in [0, 1], got {conf}", field="conf")
        if not (0.0 < float(iou) <= 1.0):
            raise DetectorError(f"must be in (0, 1], got {iou}", field="iou")
        if layout is not None and layout not in LAYOUTS:
            raise DetectorError(f"must be one of {', '.join(LAYOUTS)}, got {layout!r}", field="layout")
        self.conf = float(conf)
        self.iou = float(iou)
        self.max_det = int(max_det)
        self._forced_layout = layout
        self._session = self._open(providers)
        meta = self._session.get_modelmeta()
        self.metadata: dict[str, str] = dict(meta.custom_metadata_map or {})
        self._read_io(imgsz)
        self.names: dict[int, str] = names_from_metadata(self.metadata) or {}
        self.layout: str | None = None
        if self._out_shape_static is not None:
            self.layout = self._decide_layout(self._out_shape_static, None)
        self.class_filter = self._resolve_classes(classes)

    # -- loading ----------------------------------------------------------------------------
    def _open(self, providers):
        if not self.path.is_file():
            raise DetectorError("no such model file", source=self.path)
        try:
            import onnxruntime as ort
        except ImportError:                                            # pragma: no cover
            raise DetectorError("onnxruntime is not installed (pip install onnxruntime)",
                                source=self.path) from None
        available = ort.get_available_providers()
        providers = list(providers) if providers else ["CPUExecutionProvider"]
        unknown = [p for p in providers if p not in available]
        if unknown:
            raise DetectorError(f"execution provider(s) {', '.join(unknown)} not available "
                                f"(available: {', '.join(available)})", source=self.path,
                                field="providers")
        opts = ort.SessionOptions()
        opts.log_severity_level = 3
        try:
            return ort.InferenceSession(str(self.path), sess_options=opts, providers=providers)
        except Exception as e:   # onnxruntime raises its own untyped errors
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise DetectorError(f"not a loadable ONNX model ({first})", source=self.path) from None

    def _read_io(self, imgsz):
        inputs = self._session.get_inputs()
        if len(inputs) != 1:
            raise DetectorError(f"expected one image input, the model has {len(inputs)}: "
                                + ", ".join(f"{i.name} {i.shape}" for i in inputs), source=self.path)
        inp = inputs[0]
        shape = list(inp.shape)
        if len(shape) != 4 or (isinstance(shape[1], int) and shape[1] != 3):
            raise DetectorError(f"input {inp.name} has shape {tuple(shape)}; expected "
                                "(1, 3, H, W)", source=self.path)
        self.input_name = inp.name
        self._input_dtype = np.float16 if "float16" in inp.type else np.float32
        h, w = shape[2], shape[3]
        self.stride = int(_parse_literal(self.metadata.get("stride", 32)) or 32)
        if isinstance(h, int) and isinstance(w, int) and h > 0 and w > 0:
            self.input_wh = (w, h)
            self.dynamic_input = False
        else:
            self.dynamic_input = True
            size = imgsz if imgsz is not None else _parse_literal(self.metadata.get("imgsz", 640))
            if isinstance(size, (list, tuple)):   # metadata stores [h, w]; the argument (w, h)
                size = (int(size[1]), int(size[0])) if imgsz is None else (int(size[0]), int(size[1]))
            else:
                size = (int(size), int(size))
            self.input_wh = size
        outs = self._session.get_outputs()
        rank3 = [o for o in outs if len(o.shape) == 3]
        if len(rank3) != 1:
            raise DetectorError("cannot decode outputs " + ", ".join(f"{o.name} {_shape_text(o.shape)}"
                                for o in outs) + f"; expected one output in a layout {_LAYOUT_TEXT}",
                                source=self.path)
        self.output_name = rank3[0].name
        self._output_shapes_text = ", ".join(f"{o.name} {_shape_text(o.shape)}" for o in outs)
        s = rank3[0].shape
        self._out_shape_static = tuple(s) if all(isinstance(d, int) and d > 0 for d in s) else None

    def _resolve_classes(self, classes):
        if classes is None:
            return None
        ids = set()
        by_name = {v.lower(): k for k, v in self.names.items()}
        for c in classes:
            if isinstance(c, (int, np.integer)):
                ids.add(int(c))
            elif isinstance(c, str) and c.strip().lstrip("-").isdigit():
                ids.add(int(c))
            elif isinstance(c, str) and c.strip().lower() in by_name:
                ids.add(by_name[c.strip().lower()])
            else:
                known = ", ".join(self.names.values()) if self.names else "none (no names in the metadata)"
                raise DetectorError(f"unknown class {c!r}; the model's classes: {known}",
                                    source=self.path, field="classes")
        return np.array(sorted(ids), dtype=np.int64)

    # -- layout -----------------------------------------------------------------------------
    def _layout_error(self, shape, why=""):
        return DetectorError(f"cannot decode output {_shape_text(shape)} (outputs: "
                             f"{self._output_shapes_text}){why}; expected {_LAYOUT_TEXT}; "
                             "pass --layout v5|v8|e2e if it is one of them", source=self.path)

    def _decide_layout(self, shape, values, input_wh=None):
        """The layout for an output of ``shape``; ``values`` (its array) for the last resort."""
        if len(shape) != 3 or shape[0] != 1:
            raise self._layout_error(shape)
        a, b = int(shape[1]), int(shape[2])
        forced = self._forced_layout
        if forced is not None:
            ok = {"v5": b >= 6, "v8": a >= 5, "e2e": b == 6}[forced]
            if not ok:
                raise self._layout_error(shape, f" which is not a {forced} layout")
            return forced
        meta = self.metadata
        args = _parse_literal(meta.get("args"))
        e2e_meta = _truthy(meta.get("end2end"))
        nms_meta = bool(args.get("nms")) if isinstance(args, dict) else False
        if (e2e_meta or nms_meta) and b == 6:
            return "e2e"
        names = names_from_metadata(meta)
        c = len(names) if names else None
        ultralytics = "ultralytics" in str(meta.get("author", "")).lower()
        if c is not None:
            if a == 4 + c and b != a:
                return "v8"
            if b == 6 and ultralytics:
                return "e2e"     # Ultralytics never exports a YOLOv5 head layout
            if b == 5 + c and c > 1:
                return "v5"
            if b != 6:
                raise self._layout_error(shape, f" with {c} class names in the metadata")
            # one class name and six columns: a single-class YOLOv5 head and an end-to-end export
            # have the same shape, and the names cannot tell them apart; the candidate count can
        # (1, N, 6) without names, or with one: the anchor count of the input, then the values
        if b == 6:
            w, h = input_wh or self.input_wh
            if _is_v5_anchor_count(a, w, h):
                return "v5"
            if values is None:
                return None      # decide on the first output
            return self._layout_from_values(values, shape)
        if b > 6 and a > b:
            return "v5"
        if a >= 5 and b > a:
            return "v8"
        raise self._layout_error(shape)

    def _layout_from_values(self, out, shape):
        rows = out.reshape(-1, 6)
        live = rows[rows[:, 4] > 0]
        if len(live) == 0:
            return "e2e"         # nothing to decode either way
        integral_cls = np.all(np.abs(live[:, 5] - np.round(live[:, 5])) < 1e-6)
        ordered = np.all(live[:, 2] >= live[:, 0]) and np.all(live[:, 3] >= live[:, 1])
        if integral_cls and ordered:
            return "e2e"
        if not integral_cls:
            return "v5"
        raise self._layout_error(shape, " (single-class YOLOv5 or end-to-end: ambiguous from "
                                        "its values)")

    # -- running ------------------------------------------------------------------------------
    def plan(self, width: int, height: int) -> Letterbox:
        """The letterbox for a ``width x height`` image."""
        return plan_letterbox(width, height, self.input_wh, stride=self.stride, auto=self.dynamic_input)

    def preprocess(self, image_bgr: np.ndarray) -> tuple[np.ndarray, Letterbox]:
        """``(blob (1, 3, h, w), letterbox)`` for one BGR image."""
        if image_bgr is None or image_bgr.ndim not in (2, 3) or image_bgr.size == 0:
            raise DetectorError(f"expected an (H, W, 3) image, got {getattr(image_bgr, 'shape', None)}",
                                field="image")
        h, w = image_bgr.shape[:2]
        plan = self.plan(w, h)
        return letterbox(image_bgr, plan, dtype=self._input_dtype), plan

    def infer(self, blob: np.ndarray) -> np.ndarray:
        """The raw model output (the decoded rank-3 output)."""
        try:
            return self._session.run([self.output_name], {self.input_name: blob})[0]
        except Exception as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise DetectorError(f"inference failed ({first})", source=self.path) from None

    def postprocess(self, out: np.ndarray, plan: Letterbox) -> list[Detection]:
        """Decode one raw output into detections in the original image, best score first."""
        out = np.asarray(out)
        # a dynamic output shape is decided per output: N changes with the input size
        layout = self.layout or self._decide_layout(out.shape, out, (plan.input_w, plan.input_h))
        if out.ndim != 3 or out.shape[0] != 1:
            raise self._layout_error(out.shape)
        if layout == "v8":
            xyxy, scores, cls = self._decode_v8(out[0])
        elif layout == "v5":
            xyxy, scores, cls = self._decode_v5(out[0])
        else:
            xyxy, scores, cls = self._decode_e2e(out[0])
        if len(scores) == 0:
            return []
        if layout != "e2e":
            if len(scores) > MAX_NMS_CANDIDATES:
                top = np.argpartition(-scores, MAX_NMS_CANDIDATES)[:MAX_NMS_CANDIDATES]
                xyxy, scores, cls = xyxy[top], scores[top], cls[top]
            keep = nms_xyxy(xyxy, scores, self.iou, cls, self.max_det)
        else:
            keep = np.argsort(-scores, kind="stable")[: self.max_det]
        xyxy, scores, cls = xyxy[keep], scores[keep], cls[keep]
        return self._to_detections(plan.original_from_input(xyxy), scores, cls, plan)

    def detect(self, image_bgr: np.ndarray) -> list[Detection]:
        """Boxes in ``image_bgr`` ((H, W, 3) uint8 BGR, original image), best score first."""
        blob, plan = self.preprocess(image_bgr)
        return self.postprocess(self.infer(blob), plan)

    def detect_pair(self, left_bgr: np.ndarray, right_bgr: np.ndarray | None = None) -> list[Detection]:
        """Boxes in the ORIGINAL left image (the right image is not used by a mono detector)."""
        return self.detect(left_bgr)

    # -- decoders ---------------------------------------------------------------------------
    def _class_rows(self, n_classes):
        if self.class_filter is None:
            return None
        return self.class_filter[(self.class_filter >= 0) & (self.class_filter < n_classes)]

    def _decode_v8(self, o):          # (4 + C, N)
        o = o.astype(np.float32, copy=False)
        n_cls = o.shape[0] - 4
        rows = self._class_rows(n_cls)
        cls_scores = o[4:] if rows is None else o[4 + rows]
        if cls_scores.shape[0] == 0:
            return _empty()
        best = cls_scores.max(axis=0)
        idx = np.nonzero(best > self.conf)[0]
        if len(idx) == 0:
            return _empty()
        sub = cls_scores[:, idx]
        arg = sub.argmax(axis=0)
        cls = arg if rows is None else rows[arg]
        return _xyxy_from_cxcywh(o[:4, idx].T), best[idx].astype(np.float64), cls.astype(np.int64)

    def _decode_v5(self, o):          # (N, 5 + C)
        o = o.astype(np.float32, copy=False)
        n_cls = o.shape[1] - 5
        cand = o[o[:, 4] > self.conf]
        if len(cand) == 0:
            return _empty()
        rows = self._class_rows(n_cls)
        cls_scores = cand[:, 5:] if rows is None else cand[:, 5 + rows]
        if cls_scores.shape[1] == 0:
            return _empty()
        conf = cls_scores * cand[:, 4:5]
        arg = conf.argmax(axis=1)
        best = conf[np.arange(len(conf)), arg]
        ok = best > self.conf
        cls = (arg if rows is None else rows[arg])[ok]
        return _xyxy_from_cxcywh(cand[ok, :4]), best[ok].astype(np.float64), cls.astype(np.int64)

    def _decode_e2e(self, o):         # (N, 6): x1 y1 x2 y2 score class
        o = o.astype(np.float64, copy=False)
        keep = o[:, 4] > self.conf
        cls = np.round(o[:, 5]).astype(np.int64)
        if self.class_filter is not None:
            keep &= np.isin(cls, self.class_filter)
        return o[keep, :4], o[keep, 4], cls[keep]

    def _to_detections(self, xyxy, scores, cls, plan):
        w, h = plan.width, plan.height
        x1 = np.clip(xyxy[:, 0], 0.0, w)
        x2 = np.clip(xyxy[:, 2], 0.0, w)
        y1 = np.clip(xyxy[:, 1], 0.0, h)
        y2 = np.clip(xyxy[:, 3], 0.0, h)
        dets = []
        for i in range(len(scores)):
            # a box narrower than one pixel once clipped covers no pixel: not a detection
            if x2[i] - x1[i] < 1.0 or y2[i] - y1[i] < 1.0 or not np.isfinite(scores[i]):
                continue
            c = int(cls[i])
            dets.append(Detection.from_edges(float(x1[i]), float(y1[i]), float(x2[i]), float(y2[i]),
                                             score=float(scores[i]), class_id=c,
                                             class_name=self.names.get(c, f"class{c}")))
        return dets

    def __repr__(self) -> str:
        return (f"OnnxDetector({str(self.path)!r}, layout={self.layout}, input={self.input_wh}, "
                f"classes={len(self.names)}, conf={self.conf}, iou={self.iou})")


def _empty():
    return np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype=np.int64)


def _xyxy_from_cxcywh(b: np.ndarray) -> np.ndarray:
    b = b.astype(np.float64)
    out = np.empty_like(b)
    half_w, half_h = b[:, 2] / 2.0, b[:, 3] / 2.0
    out[:, 0] = b[:, 0] - half_w
    out[:, 1] = b[:, 1] - half_h
    out[:, 2] = b[:, 0] + half_w
    out[:, 3] = b[:, 1] + half_h
    return out


def _shape_text(shape) -> str:
    return "(" + ", ".join(str(d) if d is not None else "?" for d in shape) + ")"
