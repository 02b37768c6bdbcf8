"""A trunk's silhouette in the image (stereoloc.trunk_geometry) against the exact geometry of a
vertical cylinder seen by a distortion-free, level pinhole camera whose rectification is the
identity: the radius from the silhouette and where the silhouette's edges meet the ground."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stereoloc.detection import Detection
from stereoloc.frames import T_from_Rt
from stereoloc.ground import ground_from_mount
from stereoloc.rectification import rectify
from stereoloc.rig import CameraModel, ImageSize, Mount, StereoRig
from stereoloc.trunk_geometry import TrunkGeometry, edge_base_px, front_disparity, front_offset

F_PX, CX, CY, BASELINE_M, HEIGHT_M = 434.0, 320.0, 180.0, 0.125, 1.0
RADIUS_REL_TOL = 0.005      # the radius of an off-axis trunk (the on-axis formula was 12 % off here)
BASE_REL_TOL = 0.05         # the edges' ground rows: a first-order model of the silhouette's foot
CENTRAL_FRAC = 0.6
# trunks (axis x, z in G, radius): off-axis near ones, where the old formula failed, and far ones
TRUNKS = [(1.5, 3.0, 0.085), (-1.5, 3.5, 0.06), (1.6, 6.0, 0.12), (-1.4, 2.4, 0.1), (0.0, 5.0, 0.08)]


def level_rig():
    s = ImageSize(640, 360)
    K = np.array([[F_PX, 0, CX], [0, F_PX, CY], [0, 0, 1]])
    return StereoRig(CameraModel(K, [], s), CameraModel(K, [], s), T_from_Rt(np.eye(3), [-BASELINE_M, 0, 0]))


def silhouette(x_m, z_m, r_m):
    """Exact image of a vertical cylinder on the ground seen from (0, -HEIGHT_M, 0) in G, level:
    edge columns (left, right), contact column and row, the edges' ground rows (left, right) and
    the front contact's depth."""
    rho = math.hypot(x_m, z_m)
    th, al = math.atan2(x_m, z_m), math.asin(r_m / rho)
    rho_t = math.sqrt(rho ** 2 - r_m ** 2)
    edges = [th - al, th + al]
    u_edges = [CX + F_PX * math.tan(p) for p in edges]
    v_edges = [CY + F_PX * HEIGHT_M / (rho_t * math.cos(p)) for p in edges]
    Zc = (rho - r_m) * math.cos(th)
    return u_edges, CX + F_PX * math.tan(th), CY + F_PX * HEIGHT_M / Zc, v_edges, Zc


@pytest.mark.parametrize("x_m,z_m,r_m", TRUNKS)
def test_radius_of_an_off_axis_trunk(x_m, z_m, r_m):
    rect = rectify(level_rig())
    assert rect.identity
    (ul, ur), uc, vc, _, Zc = silhouette(x_m, z_m, r_m)
    geom = TrunkGeometry(uc, vc, ul, ur, vc - 100.0)
    # the band's mean depth lies front_offset radii behind the front surface, along the ray
    Zb = Zc + front_offset(CENTRAL_FRAC) * r_m * math.cos(math.atan2(x_m, z_m))
    d_body = rect.disparity_from_depth(Zb)
    for ground in (ground_from_mount(Mount(HEIGHT_M, 0.0, 0.0)), None):   # G, or the rectified frame
        d_front, radius = front_disparity(rect, geom, d_body, CENTRAL_FRAC, ground)
        assert radius == pytest.approx(r_m, rel=RADIUS_REL_TOL)
        assert rect.depth_from_disparity(d_front) == pytest.approx(Zc, abs=2e-4)


def test_radius_without_a_depth_is_nan():
    rect = rectify(level_rig())
    geom = TrunkGeometry(330.0, 250.0, 320.0, 340.0, 150.0)
    d, r = front_disparity(rect, geom, -1.0, CENTRAL_FRAC)
    assert d == -1.0 and math.isnan(r)


@pytest.mark.parametrize("x_m,z_m,r_m", TRUNKS)
def test_edges_meet_the_ground_above_the_contact(x_m, z_m, r_m):
    cam = level_rig().left
    (ul, ur), _, vc, (vl, vr), _ = silhouette(x_m, z_m, r_m)
    # an inclusive box whose outer edges are the silhouette's and whose bottom row is the contact's
    box = Detection(ul + 0.5, vc - 100.0, ur - 0.5, vc)
    bl, br = edge_base_px(cam, box, 0.5 * (box.xmin + box.xmax))
    assert bl == pytest.approx(vc - vl, rel=BASE_REL_TOL, abs=0.05)
    assert br == pytest.approx(vc - vr, rel=BASE_REL_TOL, abs=0.05)
    # the edge nearer the image centre ends higher (its tangent point is farther)
    if x_m > 0:
        assert bl > br
    elif x_m < 0:
        assert br > bl


def test_edge_base_is_zero_above_the_horizon_and_for_degenerate_boxes():
    cam = level_rig().left
    assert edge_base_px(cam, Detection(300, 100, 320, 170), 310.0) == (0.0, 0.0)        # bottom above cy
    assert edge_base_px(cam, Detection(300, 100, 320, 170), 310.0, pitch_deg=5.0)[0] > 0  # looking down
    assert edge_base_px(cam, Detection(0, 100, 639, 300), 320.0) == (0.0, 0.0)           # half-angle >= 0.5
