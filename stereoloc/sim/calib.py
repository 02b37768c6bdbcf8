"""Rendered stereo calibration views of chessboard and ChArUco boards with true corners.

The board is a planar rectangle intersected analytically by each sample ray; the chessboard
pattern is filtered exactly over each sample's footprint (the box filter of a square wave
has a closed form), so corners land where the camera model projects them, with the area
anti-aliasing a real sensor does. ChArUco boards use OpenCV's own ``generateImage`` as the
printed pattern, sampled with trilinear mip-mapping. A printed white margin surrounds the
pattern; behind the board are a textured floor and wall.

A :class:`CalibLook` sets what differs between cameras, prints and renderers: the print's
contrast, a gloss highlight on the board, a bow of the board (the print wrapped round a
cylinder, as a print glued to card bends), defocus and motion blur, noise, JPEG, vignetting, the
gain mismatch between the two cameras and the tone curve; :func:`random_look` draws one, and
:func:`random_lens_rig` gives a rig a random (also stronger) lens distortion. Corner-refinement
accuracy is measured over such looks, not on one.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from ..board import Board
from ..errors import ValidationError
from ..frames import T_from_Rt, rot_x, rot_y, rot_z, transform_points
from ..rig import StereoRig
from . import render as rd
from .raycast import bent_from_print
from .scenes import CameraPose
from .textures import noise_tables

__all__ = ["CalibView", "CalibLook", "calibration_views", "random_look", "random_lens_rig", "board_margin_m",
           "board_bend", "board_points", "CAMERA_HEIGHT_M", "MAX_BOW_MM"]

#: height of the rig above the floor in calibration scenes (the floor is part of the background)
CAMERA_HEIGHT_M = 1.3
#: the wall behind the board, metres in front of the camera
WALL_DISTANCE_M = 7.0
#: ChArUco print resolution, pixels per square
CHARUCO_PX_PER_SQUARE = 96
#: boards are held between these distances from the camera, metres
BOARD_DISTANCE_M = (0.2, 8.0)
#: the pattern must stay this far inside both images (pixels) for full views
FULL_VIEW_MARGIN_PX = 6.0
#: :func:`random_look` bows the board in this fraction of the looks, by up to MAX_BOW_MM
BOW_FRACTION = 0.5
MAX_BOW_MM = 3.0
#: a bow deeper than this fraction of the board's half-diagonal is not "slightly non-flat"
BOW_LIMIT = 0.1


@dataclass(frozen=True, eq=False)
class CalibView:
    """One rendered calibration view.

    left, right : (H, W, 3) uint8 BGR original images (None when rendered without images)
    corners_left, corners_right : (N, 2) float, TRUE projections of ``board.object_points()``
        in pixel-centre coordinates of the original images; NaN where out of frame
    ids : (N,) int, corner ids (chessboard: row-major index; ChArUco: charuco corner id)
    T_left_board : (4, 4) board frame -> left camera frame (a bowed board's frame is that of
        the flat board touching it along its bend line, see :func:`board_points`)
    points_board : (N, 3) the corners in the board frame, whose projections the corners are:
        ``board.object_points()`` of a flat board, off the plane z = 0 on a bowed one
    """

    left: np.ndarray | None
    right: np.ndarray | None
    corners_left: np.ndarray
    corners_right: np.ndarray
    ids: np.ndarray
    T_left_board: np.ndarray
    light_scale: float = 1.0
    points_board: np.ndarray | None = None


@dataclass(frozen=True)
class CalibLook:
    """How a set of calibration views looks (the default is the simulator's original look).

    white, black : reflectance of the print's white and black (contrast)
    gloss : peak of a specular highlight on the board, in units of the white's radiance (0: none);
        each view gets one at a random place, 10-35 % of the image's width across
    defocus_px : Gaussian lens blur sigma, px; each view draws from [0.4, 1] of it
    motion_px : length of a straight motion streak, px; each view draws from [0, 1] of it and a
        direction (both cameras alike: they are triggered together)
    noise_scale : multiplies the shot and read noise
    jpeg_quality : None for none, else the JPEG quality of the delivered images
    vignetting : fall-off at the image corner, left and right camera
    gain_right : right camera gain relative to the left (gain mismatch)
    gamma : the tone curve's gamma (both cameras)
    distance_m : (near, far) board distance range, or None for "fills 30-75 % of the width"
    bow_mm : the board's bow: the print is wrapped round a cylinder whose axis lies in the board
        through the centre of its corners, and ``bow_mm`` is how far the corner farthest from
        that line lies off the plane touching the board along it, mm (the sag over the corners,
        which is what a calibration sees; the margin beyond them bends further); > 0: the edges
        bend away from the camera (the printed face is convex), < 0: towards it; 0: flat
    bow_axis_deg : direction of the bend's axis in the board plane, degrees from the board's x
        axis (0: the board bends about a line along its x axis)
    """

    white: float = 0.82
    black: float = 0.045
    gloss: float = 0.0
    defocus_px: float = 0.0
    motion_px: float = 0.0
    noise_scale: float = 1.0
    jpeg_quality: int | None = None
    vignetting: tuple[float, float] = (0.25, 0.32)
    gain_right: float = 1.06
    gamma: float = 2.2
    distance_m: tuple[float, float] | None = None
    bow_mm: float = 0.0
    bow_axis_deg: float = 0.0


def random_look(rng: np.random.Generator, *, distance_m: tuple[float, float] | None = None,
                max_bow_mm: float = MAX_BOW_MM) -> CalibLook:
    """A random :class:`CalibLook` spanning what real calibration sets vary in.

    Ranges: print white 0.6-0.9 and black 0.03-0.2; gloss 0-1.5 in half of the looks; defocus
    sigma up to 0.4-1.6 px; motion up to 0-3 px in a third; noise x0.5-3; JPEG 70-95 in half;
    vignetting 0.1-0.5 per camera; right gain 0.85-1.2; gamma 1.8-2.6; a bow of 0-``max_bow_mm``
    (either way, any axis) in half of the looks.

    The bow is drawn from a child stream (``rng.spawn(1)``), which leaves ``rng``'s own draws
    alone: every other field, and whatever the caller draws from ``rng`` afterwards, are those
    of the looks drawn before bows existed. ``max_bow_mm=0`` gives a flat board and does not
    touch ``rng`` beyond the draws above.
    """
    look = CalibLook(
        white=float(rng.uniform(0.6, 0.9)), black=float(rng.uniform(0.03, 0.2)),
        gloss=float(rng.uniform(0.0, 1.5)) if rng.uniform() < 0.5 else 0.0,
        defocus_px=float(rng.uniform(0.4, 1.6)),
        motion_px=float(rng.uniform(0.0, 3.0)) if rng.uniform() < 0.33 else 0.0,
        noise_scale=float(rng.uniform(0.5, 3.0)),
        jpeg_quality=int(rng.integers(70, 96)) if rng.uniform() < 0.5 else None,
        vignetting=(float(rng.uniform(0.1, 0.5)), float(rng.uniform(0.1, 0.5))),
        gain_right=float(rng.uniform(0.85, 1.2)), gamma=float(rng.uniform(1.8, 2.6)), distance_m=distance_m)
    if max_bow_mm > 0:
        brng = rng.spawn(1)[0]
        if brng.uniform() < BOW_FRACTION:
            bow = float(brng.uniform(0.0, max_bow_mm)) * float(brng.choice((-1.0, 1.0)))
            look = replace(look, bow_mm=bow, bow_axis_deg=float(brng.uniform(0.0, 180.0)))
    return look


def _monotonic_over_image(cam, d) -> bool:
    """True when ``r_d(r)`` of distortion ``d`` increases until it is beyond 1.1 x the image
    corners' (distorted) radius: every pixel then has one ray."""
    W, H = cam.image_size.as_tuple()
    corners = np.array([[-0.5, -0.5], [W - 0.5, -0.5], [-0.5, H - 0.5], [W - 0.5, H - 0.5]])
    rd_corner = float(np.max(np.linalg.norm((corners - cam.K[:2, 2]) / np.diag(cam.K)[:2], axis=1)))
    r = np.linspace(0.0, 4.0, 2000)
    r2 = r * r
    rd = r * (1 + d[0] * r2 + d[1] * r2 ** 2 + d[4] * r2 ** 3)
    fold = np.flatnonzero(np.diff(rd) <= 0)
    reach = rd[fold[0]] if fold.size else rd[-1]
    return bool(reach > 1.1 * rd_corner)


def random_lens_rig(rig: StereoRig, rng: np.random.Generator, *, strength: float = 1.0) -> StereoRig:
    """``rig`` with each camera's radial distortion redrawn: k1 in [-0.45, -0.05] * strength
    (barrel, up to stronger than the built-in rigs), k2 and k3 drawn with it, tangential terms up
    to 1e-3, redrawn until the mapping stays monotonic out to 1.1 x the image corners (a real
    lens does not fold back inside its image). Intrinsics and extrinsics kept."""
    from ..rig import CameraModel

    cams = []
    for cam in (rig.left, rig.right):
        for _ in range(200):
            k1 = float(rng.uniform(-0.45, -0.05)) * strength
            k2 = float(-0.4 * k1 * rng.uniform(0.2, 1.0))
            k3 = float(rng.uniform(-0.3, 0.3) * abs(k1) * 0.1)
            d = [k1, k2, float(rng.uniform(-1e-3, 1e-3)), float(rng.uniform(-1e-3, 1e-3)), k3]
            if _monotonic_over_image(cam, d):
                break
        else:                                      # pragma: no cover (a mild lens always passes)
            d = list(cam.dist[:5])
        cams.append(CameraModel(cam.K, np.array(d), cam.image_size, cam.distortion_model, name=cam.name))
    return replace(rig, left=cams[0], right=cams[1])


def _post_radiance(rad: np.ndarray, obj: np.ndarray, look: CalibLook, gloss_uv, motion) -> np.ndarray:
    """Gloss highlight on the board's pixels and motion streak, on linear radiance (full res)."""
    import cv2

    if look.gloss > 0 and gloss_uv is not None:
        H, W = rad.shape[:2]
        u0, v0, r = gloss_uv[0] * W, gloss_uv[1] * H, gloss_uv[2] * W
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        blob = np.exp(-((xx - u0) ** 2 + (yy - v0) ** 2) / (2 * r * r)).astype(np.float32)
        white = float(np.percentile(rad[obj == 1].mean(axis=1), 95)) if np.any(obj == 1) else 1.0
        rad = rad + (look.gloss * white * blob * (obj == 1))[..., None]
    if motion is not None:
        length, ang = motion
        n = max(1, int(np.ceil(length)) * 2 + 1)
        k = np.zeros((n, n), np.float32)
        c = n // 2
        for t in np.linspace(-length / 2, length / 2, 4 * n):
            k[int(round(c + t * np.sin(ang))), int(round(c + t * np.cos(ang)))] += 1.0
        rad = cv2.filter2D(rad, -1, k / k.sum(), borderType=cv2.BORDER_REPLICATE)
    return rad


def board_margin_m(board: Board) -> float:
    """Width of the printed white margin around the pattern."""
    return board.square_size_m * (1.0 if board.kind == "chessboard" else 0.5)


def _pattern_area(board: Board):
    s = board.square_size_m
    if board.kind == "chessboard":
        return (-s, board.cols * s, -s, board.rows * s)
    return (0.0, board.cols * s, 0.0, board.rows * s)


@lru_cache(maxsize=8)
def _charuco_texture(kind, cols, rows, square_m, marker_m, dictionary, legacy):
    b = Board(kind, cols, rows, square_m, marker_m, dictionary, legacy)
    p = CHARUCO_PX_PER_SQUARE
    m = p // 2
    W, H = cols * p + 2 * m, rows * p + 2 * m
    img = b.cv2_charuco_board().generateImage((W, H), marginSize=m, borderBits=1)
    img = img.astype(np.float64) / 255.0
    pyr = [img]
    while min(pyr[-1].shape) >= 16 and pyr[-1].shape[0] % 2 == 0 and pyr[-1].shape[1] % 2 == 0:
        a = pyr[-1]
        pyr.append(0.25 * (a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]))
    return {"pyramid": tuple(pyr), "px_per_m": p / square_m, "origin_m": (-m / p * square_m, -m / p * square_m)}


def _board_texture(board: Board, look: CalibLook = CalibLook()):
    info = {"kind": board.kind, "square_m": board.square_size_m, "area": _pattern_area(board),
            "white": look.white, "black": look.black}
    if board.kind == "charuco":
        info.update(_charuco_texture(board.kind, board.cols, board.rows, board.square_size_m,
                                     board.marker_size_m, board.dictionary, board.legacy_pattern))
    return info


def _board_extent(board: Board):
    x0, x1, y0, y1 = _pattern_area(board)
    m = board_margin_m(board)
    return (x0 - m, x1 + m, y0 - m, y1 + m)


def _project(cam, T_cam_board, pts_board):
    p = transform_points(T_cam_board, pts_board)
    W, H = cam.image_size.as_tuple()
    uv = np.full((len(p), 2), np.nan)
    front = p[:, 2] > 1e-6
    if front.any():
        uv[front] = cam.project(p[front])
    inside = front & (uv[:, 0] >= -0.5) & (uv[:, 0] <= W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= H - 0.5)
    uv[~inside] = np.nan
    return uv, p


def board_bend(board: Board, look: CalibLook | None):
    """The bend (kappa 1/m, axis angle rad, x_m, y_m) of the board's rectangle
    (:func:`stereoloc.sim.raycast.bent_from_print`) for ``look.bow_mm``, or None for a flat board.

    The bend line runs through the centre of the board's corners along ``look.bow_axis_deg``;
    kappa is solved so that the corner farthest from it, at print distance s, lies ``bow_mm`` off
    the plane: (1 - cos(kappa s)) / kappa = bow_mm.
    """
    if look is None or look.bow_mm == 0:
        return None
    xy = board.object_points()[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre = 0.5 * (lo + hi)
    ang = np.radians(look.bow_axis_deg)
    p = np.array([-np.sin(ang), np.cos(ang)])
    s = float(np.max(np.abs((xy - centre) @ p)))
    d = abs(float(look.bow_mm)) * 1e-3
    if not np.isfinite(d) or d > BOW_LIMIT * 0.5 * float(np.hypot(*(hi - lo))) or s <= 0:
        raise ValidationError(f"must be within {BOW_LIMIT:g} x the half-diagonal of the board's corners, got "
                              f"{look.bow_mm!r} mm", field="look.bow_mm")
    kappa = 2.0 * d / (s * s)
    for _ in range(4):              # Newton on (1 - cos(kappa s)) / kappa = d
        f = (1.0 - np.cos(kappa * s)) - kappa * d
        kappa -= f / (s * np.sin(kappa * s) - d)
    return (float(np.copysign(kappa, look.bow_mm)), float(ang), float(centre[0]), float(centre[1]))


def board_points(board: Board, look: CalibLook | None = None) -> np.ndarray:
    """The board's corners (N, 3) in the board frame: ``board.object_points()`` on a flat board;
    on a bowed one (``look.bow_mm``) where the bent print carries them. The board frame of a
    bowed board is the flat board's, placed on the plane that touches the bent board along its
    bend line; the print is not stretched, so squares keep their size along the surface."""
    obj = board.object_points()
    bend = board_bend(board, look)
    return obj if bend is None else bent_from_print(obj[:, :2], bend)


def _outline(board: Board, n=9):
    x0, x1, y0, y1 = _board_extent(board)
    t = np.linspace(0, 1, n)
    xs = np.concatenate([x0 + (x1 - x0) * t, np.full(n, x1), x1 - (x1 - x0) * t, np.full(n, x0)])
    ys = np.concatenate([np.full(n, y0), y0 + (y1 - y0) * t, np.full(n, y1), y1 - (y1 - y0) * t])
    return np.stack([xs, ys, np.zeros_like(xs)], 1)


def _sample_pose(rig: StereoRig, board: Board, rng, partial: bool, distance_m=None):
    """A random board pose seen by both cameras (rejection sampling)."""
    cam = rig.left
    W, H = cam.image_size.as_tuple()
    x0, x1, y0, y1 = _board_extent(board)
    bw = x1 - x0
    centre_board = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    obj = board.object_points()
    outline = _outline(board)
    for _ in range(4000):
        frac = rng.uniform(0.3, 0.75) if not partial else rng.uniform(0.45, 1.0)
        Z = cam.fx_px * bw / (frac * W) if distance_m is None else rng.uniform(*distance_m)
        if not BOARD_DISTANCE_M[0] <= Z <= BOARD_DISTANCE_M[1]:
            continue
        # board centre anywhere in the image, the corners included
        u = rng.uniform(0.08, 0.92) * W if not partial else rng.uniform(-0.05, 1.05) * W
        v = rng.uniform(0.08, 0.92) * H if not partial else rng.uniform(-0.05, 1.05) * H
        ray = cam.rays_from_pixels(np.array([[u, v]]))[0]
        centre = ray / ray[2] * Z
        tilt = rng.uniform(0, 50.0)
        axis = rng.uniform(0, 2 * np.pi)
        R = rot_z(rng.uniform(-25, 25)) @ rot_x(tilt * np.cos(axis)) @ rot_y(tilt * np.sin(axis))
        t = centre - R @ centre_board
        T_left_board = T_from_Rt(R, t)
        # the printed side faces the camera (board z points away from it)
        if (R[:, 2] @ (centre / np.linalg.norm(centre))) < 0.25:
            continue
        T_right_board = rig.T_right_left @ T_left_board
        ok = True
        n_in = []
        for cam_i, T_cam_board in ((rig.left, T_left_board), (rig.right, T_right_board)):
            uv, p = _project(cam_i, T_cam_board, obj)
            if np.any(p[:, 2] < 0.2):
                ok = False
                break
            inside = np.isfinite(uv[:, 0])
            if partial:
                n_in.append(inside.mean())
            else:
                uvo, _ = _project(cam_i, T_cam_board, outline)
                uvc = cam_i.project(transform_points(T_cam_board, obj))
                if not np.all(np.isfinite(uvo[:, 0])) or not inside.all():
                    ok = False
                    break
                Wc, Hc = cam_i.image_size.as_tuple()
                if (uvc.min() < FULL_VIEW_MARGIN_PX or uvc[:, 0].max() > Wc - FULL_VIEW_MARGIN_PX
                        or uvc[:, 1].max() > Hc - FULL_VIEW_MARGIN_PX):
                    ok = False
                    break
        if not ok:
            continue
        if partial and not (0.3 <= min(n_in) and min(n_in) < 0.97 or rng.uniform() < 0.3 and min(n_in) >= 0.3):
            continue
        return T_left_board
    raise ValidationError("could not place the board in both views (board too large for the rig?)",
                          field="board")


def _look_sensors(look: CalibLook | None):
    """The light preset (noise) and the two sensor models of a look."""
    light = rd.LIGHTS["moderate"]
    if look is None:
        return light, (rd.SENSOR_LEFT, rd.SENSOR_RIGHT)
    light = replace(light, shot_noise=light.shot_noise * look.noise_scale ** 2,
                    read_noise=light.read_noise * look.noise_scale)
    left = replace(rd.SENSOR_LEFT, vignetting=look.vignetting[0], gamma=look.gamma)
    right = replace(rd.SENSOR_RIGHT, gain=rd.SENSOR_LEFT.gain * look.gain_right, vignetting=look.vignetting[1],
                    gamma=look.gamma)
    return light, (left, right)


def _view_look(look: CalibLook | None, lrng, blur: float):
    """One view's draws of a look: blur sigma (px), gloss spot (u, v, radius as fractions of the
    image) or None, motion (length px, direction rad) or None."""
    if look is None:
        return blur, None, None
    vblur = float(np.hypot(blur, look.defocus_px * lrng.uniform(0.4, 1.0)))
    gloss_uv = (float(lrng.uniform(0.2, 0.8)), float(lrng.uniform(0.2, 0.8)), float(lrng.uniform(0.1, 0.35)))
    length = float(look.motion_px * lrng.uniform(0.0, 1.0))
    motion = (length, float(lrng.uniform(0, np.pi))) if length > 0.3 else None
    return vblur, gloss_uv, motion


def _check_args(rig, board, n_views, supersample, blur=0.0, look=None):
    if not isinstance(rig, StereoRig) or rig.image_size is None:
        raise ValidationError("must be a StereoRig with an image size", field="rig")
    if not isinstance(board, Board):
        raise ValidationError("must be a Board", field="board")
    if isinstance(n_views, bool) or not float(n_views).is_integer() or not 1 <= int(n_views) <= 1000:
        raise ValidationError(f"must be an integer in [1, 1000], got {n_views!r}", field="n_views")
    if isinstance(supersample, bool) or not float(supersample).is_integer() or not 1 <= int(supersample) <= 8:
        raise ValidationError(f"must be an integer in [1, 8], got {supersample!r}", field="supersample")
    if not (np.isfinite(blur) and 0 <= blur <= 20):
        raise ValidationError(f"must be in [0, 20] px, got {blur!r}", field="blur")
    q = None if look is None else look.jpeg_quality
    if q is not None and not (float(q).is_integer() and 1 <= int(q) <= 100):
        raise ValidationError(f"must be an integer in [1, 100], got {q!r}", field="look.jpeg_quality")


def calibration_views(rig: StereoRig, board: Board, n_views: int, *, seed: int, partial: bool = False,
                      light_variation: bool = True, noise: bool = True, supersample: int = 2,
                      images: bool = True, blur: float = 0.0, bayer: bool = False,
                      look: CalibLook | None = None) -> list[CalibView]:
    """Render ``n_views`` stereo views of ``board`` at random poses visible in both cameras.

    Poses cover distances (the board fills 30-75 % of the width), tilts up to 50 deg and board
    positions over the whole image including its corners. ``partial`` (for ChArUco) lets the
    board run out of the frame (30-100 % of the corners inside). ``light_variation`` varies
    the exposure and the sun per view. ``images=False`` returns only poses and true corners
    (fast, for calibration-maths tests). ``blur`` (sigma, px) and ``bayer`` as in
    :func:`stereoloc.sim.render_pair`. ``look`` (see :class:`CalibLook`, :func:`random_look`):
    print, gloss, blur, noise, JPEG, vignetting, gain mismatch, tone curve and distance range;
    its per-view draws come from their own stream, so the poses are those of ``look=None``
    unless ``look.distance_m`` is set. A bowed board (``look.bow_mm``) is placed as the flat one
    would be (the same poses, so bowed and flat sets compare view by view); its true corners are
    the bent board's (:func:`board_points`).
    """
    _check_args(rig, board, n_views, supersample, blur, look)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xCA1B]))
    pose = CameraPose(height_m=CAMERA_HEIGHT_M)
    T_alley_left = pose.T_alley_cam()
    T_alley_right = T_alley_left @ rig.T_left_right
    bend = board_bend(board, look)
    obj = board_points(board, look)
    ids = np.arange(len(obj))
    tex = _board_texture(board, look or CalibLook())
    tables = noise_tables(int(rng.integers(0, 2**31 - 1)))
    lrng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x100C]))
    light, sensors = _look_sensors(look)
    views = []
    for k in range(int(n_views)):
        T_left_board = _sample_pose(rig, board, rng, partial, None if look is None else look.distance_m)
        cl, _ = _project(rig.left, T_left_board, obj)
        cr, _ = _project(rig.right, rig.T_right_left @ T_left_board, obj)
        scale = float(rng.uniform(0.55, 1.35)) if light_variation else 1.0
        az = float(rng.uniform(-180, 180)) if light_variation else 30.0
        nseed = int(rng.integers(0, 2**31 - 1))
        left = right = None
        if images:
            T_alley_board = T_alley_left @ T_left_board
            wall_R = np.eye(3)
            wall_c = np.array([0.0, -CAMERA_HEIGHT_M, WALL_DISTANCE_M])
            items = [dict(geom=rd.GEOM_RECT, mat=rd.MAT_BOARD, c=T_alley_board[:3, 3], s=(0, 0, 0),
                          tint=(1.0, 1.0, 1.0), caster=False, R=T_alley_board[:3, :3], ext=_board_extent(board),
                          tex=0, bend=bend or (0.0, 0.0, 0.0, 0.0)),
                     dict(geom=rd.GEOM_RECT, mat=rd.MAT_WALL, c=wall_c, s=(0, 0, 0), tint=(0.9, 0.85, 0.75),
                          caster=False, R=wall_R, ext=(-30.0, 30.0, -5.0, CAMERA_HEIGHT_M), tex=-1)]
            prims = rd.Prims.build(items)
            prims.textures = (tex,)
            ctx = rd.shading_context(prims, rd.LIGHTS["moderate"], az, tables, shadows=False,
                                     ground_kind="floor")
            nss = np.random.SeedSequence([nseed, 0x5E45])
            rngs = [np.random.default_rng(s) for s in nss.spawn(2)]
            vblur, gloss_uv, motion = _view_look(look, lrng, blur)
            out = []
            for i, (cam, Ta, sensor) in enumerate(((rig.left, T_alley_left, sensors[0]),
                                                   (rig.right, T_alley_right, sensors[1]))):
                rad, _, hit, _ = rd.trace(cam, Ta, prims, ss=int(supersample), shade=ctx)
                if look is not None:
                    mot = None if motion is None else (motion[0] * int(supersample), motion[1])
                    rad = _post_radiance(rad, hit, look, gloss_uv, mot)
                out.append(rd.expose(rd.downsample(rad, int(supersample)), cam, sensor, light,
                                     rng=rngs[i], noise=noise, blur=vblur, exposure_scale=scale, bayer=bayer,
                                     jpeg_quality=None if look is None else look.jpeg_quality))
            left, right = out
        views.append(CalibView(left=left, right=right, corners_left=cl, corners_right=cr, ids=ids.copy(),
                               T_left_board=T_left_board, light_scale=scale, points_board=obj.copy()))
    return views
