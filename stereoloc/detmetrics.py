"""Detection metrics: precision, recall, F1, AP@0.5 and AP@0.5:0.95 of boxes against labels.

Definitions (the seeds' equations, Pascal VOC's and COCO's):

- A prediction is a **true positive** at IoU threshold ``t`` when it overlaps a labelled box of
  the same class with ``IoU >= t`` that no better-scored prediction has taken. Predictions are
  visited best score first, over all images; each takes the still-unmatched label it overlaps
  most (COCO's rule). Everything else is a false positive; unmatched labels are false negatives.
- IoU is computed on pixel areas: an inclusive box ``xmin..xmax`` covers ``xmax - xmin + 1``
  pixels (:meth:`Detection.edges`), as the VOC devkit does.
- **P = TP / (TP + FP)**, **R = TP / (TP + FN)**, **F1 = 2PR / (P + R)**, counted over the
  predictions with ``score >= conf`` at ``IoU >= 0.5`` (the threshold is always reported).
- **AP** is the area under the precision-recall curve with *all-point interpolation*
  (VOC 2010 onwards): precision made monotone from the right, summed over the recall steps.
  **AP@0.5:0.95** is the mean AP at IoU 0.50, 0.55, ..., 0.95 (COCO). The mean over classes
  (mAP) takes every class that has labels.

Everything here takes :class:`~stereoloc.detection.Detection` lists; reading files is the CLI's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .detection import Detection
from .errors import ValidationError

__all__ = ["IOU_THRESHOLDS", "iou_matrix", "average_precision", "ClassMetrics", "DetectionMetrics",
           "evaluate_detections", "match_detections", "format_table"]

#: COCO's ten IoU thresholds for AP@0.5:0.95.
IOU_THRESHOLDS = tuple(np.round(np.linspace(0.5, 0.95, 10), 2))


def _edges(dets: Sequence[Detection]) -> np.ndarray:
    if not dets:
        return np.zeros((0, 4))
    return np.array([d.edges() for d in dets], dtype=np.float64)


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in ``a`` with every box in ``b``.

    Parameters
    ----------
    a : (N, 4) float, continuous edges x1 y1 x2 y2
    b : (M, 4) float, continuous edges

    Returns
    -------
    (N, M) float in [0, 1]
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ix = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    iy = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = ix * iy
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(union > 0, inter / union, 0.0)
    return out


def average_precision(recall: np.ndarray, precision: np.ndarray) -> float:
    """VOC all-point interpolated AP from a precision-recall curve (in score order).

    ``mpre`` is made monotonically non-increasing from the right and AP is the sum of
    ``(r[i+1] - r[i]) * p[i+1]`` over the points where recall changes. An empty curve is 0.
    """
    recall = np.asarray(recall, dtype=np.float64)
    precision = np.asarray(precision, dtype=np.float64)
    if recall.size == 0:
        return 0.0
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    i = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(np.sum((mrec[i + 1] - mrec[i]) * mpre[i + 1]))


def match_detections(preds: Sequence[Detection], truth: Sequence[Detection],
                     iou_thresholds: Sequence[float] = IOU_THRESHOLDS) -> tuple[np.ndarray, np.ndarray]:
    """Match one image's predictions of one class to its labels.

    Returns
    -------
    order : (K,) int
        The predictions' indices, best score first (stable for ties).
    tp : (K, T) bool
        Whether prediction ``order[k]`` is a true positive at ``iou_thresholds[t]``.
    """
    scores = np.array([_score(d) for d in preds], dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    thr = np.asarray(iou_thresholds, dtype=np.float64)
    tp = np.zeros((len(preds), len(thr)), dtype=bool)
    if len(preds) == 0 or len(truth) == 0:
        return order, tp
    iou = iou_matrix(_edges([preds[i] for i in order]), _edges(truth))
    for t, th in enumerate(thr):
        taken = np.zeros(len(truth), dtype=bool)
        for k in range(len(order)):
            cand = np.where(taken, -1.0, iou[k])
            j = int(np.argmax(cand))
            if cand[j] >= th - 1e-12:
                taken[j] = True
                tp[k, t] = True
    return order, tp


def _score(d: Detection) -> float:
    return d.score if math.isfinite(d.score) else 1.0


@dataclass(frozen=True)
class ClassMetrics:
    """Metrics of one class (or ``"all"``).

    ``tp, fp, fn, precision, recall, f1`` are at ``conf >= conf_threshold`` and IoU >= 0.5;
    ``ap50`` and ``ap50_95`` use every prediction. Ratios are NaN where undefined (no
    predictions: precision; no labels: recall and AP).
    """

    name: str
    n_images: int
    n_truth: int
    n_pred: int
    tp: int
    fp: int
    fn: int
    precision: float
    recall: float
    f1: float
    ap50: float
    ap50_95: float
    ap_by_iou: tuple[float, ...]


@dataclass(frozen=True)
class DetectionMetrics:
    """Per-class metrics and their summary (``overall``: TP/FP/FN summed over classes, AP the
    mean over classes with labels)."""

    classes: tuple[ClassMetrics, ...]
    overall: ClassMetrics
    conf_threshold: float
    iou_threshold: float
    n_images: int
    n_unscored: int = 0
    class_agnostic: bool = False
    notes: tuple[str, ...] = field(default_factory=tuple)


def _ratio(a, b) -> float:
    return a / b if b > 0 else float("nan")


def _f1(p, r) -> float:
    if not (math.isfinite(p) and math.isfinite(r)):
        return float("nan")
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def evaluate_detections(pairs: Mapping[str, tuple[Sequence[Detection], Sequence[Detection]]] |
                        Sequence[tuple[Sequence[Detection], Sequence[Detection]]], *,
                        conf: float = 0.25, iou: float = 0.5, class_agnostic: bool = False
                        ) -> DetectionMetrics:
    """Metrics of predictions against labels over a set of images.

    Parameters
    ----------
    pairs : mapping image -> (predictions, labels), or a sequence of (predictions, labels)
        Both lists in the same image's pixels. A prediction without a score (NaN) counts as
        score 1.0 and is counted in ``n_unscored`` (its AP then depends on file order).
    conf : float
        Confidence threshold for P, R and F1.
    iou : float
        IoU threshold for P, R and F1 (AP@0.5 and AP@0.5:0.95 are fixed by definition).
    class_agnostic : bool
        Ignore class names (every box is one class ``"all"``).
    """
    if not 0.0 <= conf <= 1.0:
        raise ValidationError(f"must be in [0, 1], got {conf}", field="conf")
    if not 0.0 < iou <= 1.0:
        raise ValidationError(f"must be in (0, 1], got {iou}", field="iou")
    items = list(pairs.values()) if isinstance(pairs, Mapping) else list(pairs)
    thresholds = tuple(sorted(set(IOU_THRESHOLDS) | {round(float(iou), 6)}))
    t50 = thresholds.index(0.5)
    t_pr = thresholds.index(round(float(iou), 6))
    coco = [thresholds.index(t) for t in IOU_THRESHOLDS]

    def key(d: Detection) -> str:
        return "all" if class_agnostic else d.class_name

    per_class: dict[str, dict] = {}
    n_unscored = 0
    for preds, truth in items:
        n_unscored += sum(1 for d in preds if not math.isfinite(d.score))
        names = {key(d) for d in preds} | {key(d) for d in truth}
        for name in names:
            p = [d for d in preds if key(d) == name]
            g = [d for d in truth if key(d) == name]
            order, tp = match_detections(p, g, thresholds)
            acc = per_class.setdefault(name, {"scores": [], "tp": [], "n_truth": 0, "images": 0})
            acc["scores"].append(np.array([_score(p[i]) for i in order]))
            acc["tp"].append(tp)
            acc["n_truth"] += len(g)
            acc["images"] += 1 if g else 0

    results = []
    for name in sorted(per_class):
        acc = per_class[name]
        scores = np.concatenate(acc["scores"]) if acc["scores"] else np.zeros(0)
        tp = np.concatenate(acc["tp"], axis=0) if acc["tp"] else np.zeros((0, len(thresholds)), bool)
        order = np.argsort(-scores, kind="stable")
        scores, tp = scores[order], tp[order]
        n_truth = acc["n_truth"]
        aps = []
        for t in range(len(thresholds)):
            ctp = np.cumsum(tp[:, t])
            cfp = np.cumsum(~tp[:, t])
            if n_truth == 0:
                aps.append(float("nan"))
                continue
            aps.append(average_precision(ctp / n_truth, ctp / np.maximum(ctp + cfp, 1)))
        sel = scores >= conf
        n_tp = int(tp[sel, t_pr].sum())
        n_fp = int(sel.sum()) - n_tp
        n_fn = n_truth - n_tp
        p, r = _ratio(n_tp, n_tp + n_fp), _ratio(n_tp, n_truth)
        results.append(ClassMetrics(
            name=name, n_images=acc["images"], n_truth=n_truth, n_pred=len(scores), tp=n_tp, fp=n_fp,
            fn=n_fn, precision=p, recall=r, f1=_f1(p, r), ap50=aps[t50],
            ap50_95=float(np.mean([aps[i] for i in coco])) if n_truth else float("nan"),
            ap_by_iou=tuple(aps[i] for i in coco)))

    labelled = [c for c in results if c.n_truth > 0]
    TP, FP, FN = (sum(c.tp for c in results), sum(c.fp for c in results), sum(c.fn for c in results))
    P, R = _ratio(TP, TP + FP), _ratio(TP, TP + FN)
    n_images = len(items)
    overall = ClassMetrics(
        name="all", n_images=sum(1 for _, g in items if len(g)), n_truth=sum(c.n_truth for c in results),
        n_pred=sum(c.n_pred for c in results), tp=TP, fp=FP, fn=FN, precision=P, recall=R, f1=_f1(P, R),
        ap50=float(np.mean([c.ap50 for c in labelled])) if labelled else float("nan"),
        ap50_95=float(np.mean([c.ap50_95 for c in labelled])) if labelled else float("nan"),
        ap_by_iou=tuple(float(np.mean([c.ap_by_iou[i] for c in labelled])) if labelled else float("nan")
                        for i in range(len(IOU_THRESHOLDS))))
    return DetectionMetrics(classes=tuple(results), overall=overall, conf_threshold=float(conf),
                            iou_threshold=float(iou), n_images=n_images, n_unscored=n_unscored,
                            class_agnostic=class_agnostic)


def format_table(m: DetectionMetrics) -> str:
    """The metrics as the seeds print them: one row per class (and ``all`` when several)."""
    def pct(v):
        return "-" if not math.isfinite(v) else f"{100 * v:.1f}"

    head = ["Class", "Images", "Labels", "Preds", "TP", "FP", "FN", "P(%)", "R(%)", "F1(%)",
            "AP@0.5(%)", "AP@0.5:0.95(%)"]
    rows = list(m.classes) + ([m.overall] if len(m.classes) != 1 else [])
    body = [[c.name, str(c.n_images), str(c.n_truth), str(c.n_pred), str(c.tp), str(c.fp), str(c.fn),
             pct(c.precision), pct(c.recall), pct(c.f1), pct(c.ap50), pct(c.ap50_95)] for c in rows]
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(widths[0]) if i == 0 else h.rjust(widths[i]) for i, h in enumerate(head))]
    for r in body:
        lines.append("  ".join(v.ljust(widths[0]) if i == 0 else v.rjust(widths[i]) for i, v in enumerate(r)))
    lines.append(f"P, R, F1 at confidence >= {m.conf_threshold:g} and IoU >= {m.iou_threshold:g}; "
                 "AP with all-point interpolation (VOC), AP@0.5:0.95 the mean over IoU 0.50:0.05:0.95 (COCO)"
                 + ("; classes ignored" if m.class_agnostic else "") + ".")
    return "\n".join(lines)
