"""Real images: Middlebury 2014 (quarter size) with calib.txt imported as an already-rectified
rig (different principal points, doffs). Boxes are placed by a seeded rule: 10x30 px boxes whose
every pixel is non-occluded and whose ground-truth disparity varies by at most 0.3 px; depth is
compared with Z = f B / (d + doffs) of the ground truth at the bottom-midpoint."""
from __future__ import annotations

import numpy as np
import pytest

from stereoloc.detection import Detection
from stereoloc.io.images import read_image
from stereoloc.io.rig import rig_from_middlebury_calib
from stereoloc.localisation import LocateOptions, locate_pair

SCENES = ("Adirondack", "ArtL", "Motorcycle", "Pipes", "Teddy")
BOX_W, BOX_H, GT_SPREAD_PX = 10, 30, 0.3
BOXES_PER_SCENE = 40
WITHIN_1PCT_MIN = 0.80        # share of ALL boxes within 1 % of the true depth
OK_OVER_10PCT_MAX = 0.02      # share of ok rows more than 10 % off
MIN_DISTANCE_M = 1.0          # the scenes are 1.15 .. 8.6 m deep


def read_pfm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"Pf"
        w, h = map(int, f.readline().split())
        s = float(f.readline())
        d = np.fromfile(f, "<f4" if s < 0 else ">f4").reshape(h, w)
    return np.flipud(d)


def seeded_boxes(gt, nocc, n, seed):
    H, W = gt.shape
    rng = np.random.default_rng(seed)
    boxes = []
    for _ in range(40000):
        if len(boxes) == n:
            break
        x, y = int(rng.integers(0, W - BOX_W)), int(rng.integers(0, H - BOX_H))
        g = gt[y:y + BOX_H, x:x + BOX_W]
        if (nocc[y:y + BOX_H, x:x + BOX_W] == 255).all() and np.isfinite(g).all() and np.ptp(g) <= GT_SPREAD_PX:
            boxes.append(Detection(x, y, x + BOX_W - 1, y + BOX_H - 1))
    return boxes


@pytest.fixture(scope="module")
def results(shared_data):
    root = shared_data / "middlebury2014_trainingQ"
    out = {}
    for k, name in enumerate(SCENES):
        d = root / name
        rig = rig_from_middlebury_calib(d / "calib.txt")
        gt = read_pfm(d / "disp0GT.pfm")
        nocc = read_image(d / "mask0nocc.png", grayscale=True)
        boxes = seeded_boxes(gt, nocc, BOXES_PER_SCENE, seed=k)
        left, right = read_image(d / "im0.png"), read_image(d / "im1.png")
        fixes = {m: locate_pair(rig, left, right, boxes, method=m,
                                options=LocateOptions(min_distance_m=MIN_DISTANCE_M))
                 for m in ("match", "naive")}
        f, B = rig.left.fx_px, rig.baseline_m
        doffs = rig.right.cx_px - rig.left.cx_px
        truth = []
        for b in boxes:
            u, v = b.bottom_mid_px
            gd = 0.5 * (gt[int(v), int(np.floor(u))] + gt[int(v), int(np.ceil(u))])
            truth.append(f * B / (gd + doffs))
        out[name] = (fixes, np.array(truth))
    return out


def shares(results, method):
    err, ok = [], []
    for fixes, truth in results.values():
        Z = np.array([x.Z_m for x in fixes[method]])
        err.append(np.abs(Z - truth) / truth)
        ok.append(np.array([x.ok for x in fixes[method]]))
    err, ok = np.concatenate(err), np.concatenate(ok)
    return float(np.mean(ok & (err < 0.01))), float(np.mean(err[ok] > 0.10)), int(ok.size)


@pytest.mark.shared
def test_middlebury_depth(results):
    within, bad, n = shares(results, "match")
    assert n == BOXES_PER_SCENE * len(SCENES)
    assert within >= WITHIN_1PCT_MIN, within
    assert bad <= OK_OVER_10PCT_MAX, bad
    naive_within, _, _ = shares(results, "naive")
    assert within > naive_within


@pytest.mark.shared
def test_middlebury_rig_is_not_resampled(shared_data):
    from stereoloc.rectification import rectify

    rig = rig_from_middlebury_calib(shared_data / "middlebury2014_trainingQ" / "Motorcycle" / "calib.txt")
    rect = rectify(rig)
    assert rect.identity and rect.doffs_px == pytest.approx(32.778, abs=1e-3)
