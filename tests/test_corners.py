"""Corner detection and pair ordering (stereoloc.corners) on boards warped by known homographies."""
from __future__ import annotations

import numpy as np
import pytest

from stereoloc.board import Board
from stereoloc.corners import (Corners, detect_corners, detect_corners_many, pair_corners)
from stereoloc.errors import FileFormatError, ValidationError
from stereoloc.rig import ImageSize

#: Corner accuracy on a clean warped board (px).
CORNER_TOL_PX = 0.1
PX_PER_SQUARE = 24   # texture resolution


def chessboard_texture(board: Board, px=PX_PER_SQUARE, margin_squares=1):
    """Board texture (uint8) and the texture->board-metres scale; square (0, 0) (diagonal
    to corner 0) is dark."""
    sc, sr = board.squares
    m = margin_squares * px
    img = np.full((sr * px + 2 * m, sc * px + 2 * m), 255, np.uint8)
    for j in range(sr):
        for i in range(sc):
            if (i + j) % 2 == 0:
                img[m + j * px:m + (j + 1) * px, m + i * px:m + (i + 1) * px] = 0
    return img, m


def corner_texture_uv(board: Board, px=PX_PER_SQUARE, m=PX_PER_SQUARE):
    """Inner-corner positions in the texture (pixel-centre coordinates), OpenCV order."""
    obj = board.object_points()[:, :2] / board.square_size_m       # in squares, from the first corner
    return (obj + 1.0) * px + m - 0.5


def warp(texture, H, size=(640, 480)):
    import cv2

    return cv2.warpPerspective(texture, H, size, flags=cv2.INTER_LINEAR, borderValue=200)


def apply_H(H, uv):
    p = np.c_[uv, np.ones(len(uv))] @ H.T
    return p[:, :2] / p[:, 2:]


def homography(angle_deg=10.0, scale=1.4, shift=(120, 90), persp=(2e-4, -1e-4)):
    a = np.radians(angle_deg)
    H = np.array([[scale * np.cos(a), -scale * np.sin(a), shift[0]],
                  [scale * np.sin(a), scale * np.cos(a), shift[1]],
                  [persp[0], persp[1], 1.0]])
    return H


def rot180_about(size):
    W, H = size
    return np.array([[-1, 0, W - 1], [0, -1, H - 1], [0, 0, 1.0]])


BOARD_9x6 = Board("chessboard", 9, 6, 0.025)       # 10x7 squares: colour settles the order
BOARD_SEED = Board("chessboard", 7, 11, 0.04)      # 8x12 squares: symmetric under 180 deg


@pytest.fixture(scope="module")
def view_9x6():
    tex, m = chessboard_texture(BOARD_9x6)
    H = homography()
    return warp(tex, H), apply_H(H, corner_texture_uv(BOARD_9x6, m=m)), H, tex, m


def test_chessboard_corners_are_accurate(view_9x6):
    img, truth, *_ = view_9x6
    c = detect_corners(img, BOARD_9x6)
    assert c.found and c.method == "sb" and len(c) == 54
    assert c.image_size == ImageSize(640, 480)
    err = np.linalg.norm(c.uv_px - truth, axis=1)
    assert err.max() < CORNER_TOL_PX, err.max()


def test_colour_fixes_numbering_turned_by_180(view_9x6):
    # the same board turned by 180 degrees in the image: corner 0 must stay the physical corner 0
    img, truth, H, tex, m = view_9x6
    R = rot180_about((640, 480))
    c = detect_corners(warp(tex, R @ H), BOARD_9x6)
    assert c.found
    err = np.linalg.norm(c.uv_px - apply_H(R, truth), axis=1)
    assert err.max() < CORNER_TOL_PX


def test_mirrored_view_is_made_right_handed(view_9x6):
    img, *_ = view_9x6
    c = detect_corners(img[:, ::-1].copy(), BOARD_9x6)   # a mirror image reverses the handedness
    g = c.uv_px.reshape(6, 9, 2)
    ax = g[:, -1] - g[:, 0]
    ay = g[-1, :] - g[0, :]
    cross = ax[:, 0].mean() * ay[:, 1].mean() - ax[:, 1].mean() * ay[:, 0].mean()
    assert cross > 0


@pytest.fixture(scope="module")
def view_9x6_wide():
    tex, m = chessboard_texture(BOARD_9x6)
    H = np.diag([2.0, 2.0, 1.0]) @ homography()
    return warp(tex, H, size=(1280, 960)), apply_H(H, corner_texture_uv(BOARD_9x6, m=m))


def test_wide_images_are_searched_at_half_size_then_refined_in_a_crop(view_9x6_wide, monkeypatch):
    import cv2

    import stereoloc.corners as corners

    img, truth = view_9x6_wide
    calls = []
    real = cv2.findChessboardCornersSB

    def spy(image, *a, **k):
        calls.append(image.shape)
        return real(image, *a, **k)

    monkeypatch.setattr(cv2, "findChessboardCornersSB", spy)
    c = detect_corners(img, BOARD_9x6)
    assert c.found and np.linalg.norm(c.uv_px - truth, axis=1).max() < CORNER_TOL_PX
    assert calls[0] == (480, 640) and calls[1][0] < 960 and calls[1][1] < 1280     # half size, then a crop
    # when the half-size search fails, the full image is searched
    calls.clear()
    monkeypatch.setattr(corners, "_sb_search_then_crop", lambda gray, board: None)
    c = detect_corners(img, BOARD_9x6)
    assert c.found and calls[0] == (960, 1280)
    assert np.linalg.norm(c.uv_px - truth, axis=1).max() < CORNER_TOL_PX


def test_classic_fallback_when_sb_fails(view_9x6, monkeypatch):
    import cv2

    img, truth, *_ = view_9x6
    monkeypatch.setattr(cv2, "findChessboardCornersSB", lambda *a, **k: (False, None))
    c = detect_corners(img, BOARD_9x6)
    assert c.found and c.method == "classic"
    assert np.linalg.norm(c.uv_px - truth, axis=1).max() < 0.2


def test_no_board_is_reported_not_raised():
    c = detect_corners(np.full((240, 320), 128, np.uint8), BOARD_9x6)
    assert not c.found and len(c) == 0 and "no 9x6 chessboard" in c.reason


def test_symmetric_board_pair_order_is_made_consistent():
    tex, m = chessboard_texture(BOARD_SEED)
    truth_tex = corner_texture_uv(BOARD_SEED, m=m)
    H_left = homography(angle_deg=5, scale=1.1, shift=(150, 40))
    H_right = np.array([[1, 0, -60.0], [0, 1, 2.0], [0, 0, 1]]) @ H_left     # a stereo-like shift
    left = detect_corners(warp(tex, H_left), BOARD_SEED)
    right = detect_corners(warp(tex, H_right), BOARD_SEED)
    assert left.found and right.found
    # whatever the detector did, simulate the bad case too: right numbered from the other end
    flipped = Corners(right.uv_px[::-1], right.ids, right.image_size, right.method)
    for r in (right, flipped):
        p = pair_corners(left, r, BOARD_SEED)
        # corner k in both images is the same physical corner: the shift between them is ~(-60, 2)
        d = p.uv_right_px - p.uv_left_px
        assert np.allclose(d, [-60, 2], atol=1.0)
        assert len(p.ids) == BOARD_SEED.n_corners


def test_symmetric_square_grid_takes_the_90_degree_turn_into_account():
    board = Board("chessboard", 5, 5, 0.03)
    uv = (board.object_points()[:, :2] / 0.03) * 30 + 100
    left = Corners(uv, np.arange(25), ImageSize(640, 480), "sb")
    idx = np.rot90(np.arange(25).reshape(5, 5), 1).ravel()
    right = Corners(uv[idx] - [40, 0], np.arange(25), ImageSize(640, 480), "sb")
    p = pair_corners(left, right, board)
    assert np.allclose(p.uv_right_px - p.uv_left_px, [-40, 0])


def test_non_symmetric_board_is_not_reordered_by_pairing():
    board = BOARD_9x6
    uv = board.object_points()[:, :2] * 1000 + 50
    left = Corners(uv, np.arange(54), ImageSize(640, 480), "sb")
    right = Corners(uv[::-1], np.arange(54), ImageSize(640, 480), "sb")
    p = pair_corners(left, right, board)            # colour already settled each image
    assert np.allclose(p.uv_right_px, uv[::-1])


def charuco_view(board: Board, H, size=(640, 480)):
    import cv2

    px = 40
    sc, sr = board.squares
    tex = board.cv2_charuco_board().generateImage((sc * px, sr * px), marginSize=0, borderBits=1)
    img = cv2.warpPerspective(tex, H, size, flags=cv2.INTER_LINEAR, borderValue=255)
    truth = apply_H(H, board.object_points()[:, :2] / board.square_size_m * px - 0.5)
    return img, truth


CHARUCO = Board("charuco", 8, 6, 0.03, 0.022, "5X5_100")


def test_charuco_ids_match_object_points():
    H = homography(angle_deg=-6, scale=1.3, shift=(90, 60))
    img, truth = charuco_view(CHARUCO, H)
    c = detect_corners(img, CHARUCO)
    assert c.found and c.method == "charuco" and len(c) == CHARUCO.n_corners
    assert np.linalg.norm(c.uv_px - truth[c.ids], axis=1).max() < 0.15


def test_charuco_partial_view_keeps_ids_seen_in_both():
    H = homography(angle_deg=4, scale=1.3, shift=(90, 60))
    img, truth = charuco_view(CHARUCO, H)
    cut = img.copy()
    cut[:, 330:] = 255                     # the right part of the board is out of "frame"
    a = detect_corners(img, CHARUCO)
    b = detect_corners(cut, CHARUCO)
    assert a.found and b.found and len(b) < len(a)
    assert np.linalg.norm(b.uv_px - truth[b.ids], axis=1).max() < 0.15
    p = pair_corners(a, b, CHARUCO)
    assert set(p.ids.tolist()) == set(a.ids.tolist()) & set(b.ids.tolist())
    assert np.allclose(p.uv_left_px, truth[p.ids], atol=0.15)


def test_charuco_wrong_pattern_is_explained():
    board = Board("charuco", 8, 6, 0.03, 0.022, "5X5_100")            # even rows: pattern matters
    H = homography(angle_deg=0, scale=1.3, shift=(90, 60))
    img, _ = charuco_view(board, H)
    legacy = Board("charuco", 8, 6, 0.03, 0.022, "5X5_100", legacy_pattern=True)
    c = detect_corners(img, legacy)
    assert not c.found and "markers" in c.reason
    blank = detect_corners(np.full((200, 200), 255, np.uint8), board)
    assert not blank.found and "no 5X5_100 markers" in blank.reason


def test_charuco_too_few_corners():
    H = homography(angle_deg=0, scale=1.3, shift=(90, 60))
    img, _ = charuco_view(CHARUCO, H)
    c = detect_corners(img, CHARUCO, min_corners=1000)
    assert not c.found and "only" in c.reason


def test_detect_many_in_parallel_keeps_order_and_reports_bad_items(view_9x6):
    img, truth, *_ = view_9x6
    blank = np.full((480, 640), 90, np.uint8)

    def load(key):
        if key == "bad":
            raise FileFormatError("not a readable image", source="bad.png")
        return {"board": img, "blank": blank}[key]

    out = detect_corners_many(["board", "blank", "bad", "board"], BOARD_9x6, load=load, workers=2,
                              progress=False)
    assert out[0].found and not out[1].found and out[3].found
    assert isinstance(out[2], FileFormatError) and "bad.png" in str(out[2])


def test_bad_inputs_raise():
    with pytest.raises(ValidationError):
        detect_corners(np.zeros((4, 4, 2), np.uint8), BOARD_9x6)
    with pytest.raises(ValidationError):
        Corners(np.zeros((3, 2)), np.zeros(2), ImageSize(10, 10))
    with pytest.raises(ValidationError, match="finite"):
        Corners(np.full((2, 2), np.nan), np.zeros(2), ImageSize(10, 10))


def test_gray_conversions(view_9x6):
    img, truth, *_ = view_9x6
    bgr = np.repeat(img[:, :, None], 3, axis=2)
    bgra = np.concatenate([bgr, np.full(img.shape + (1,), 255, np.uint8)], axis=2)
    for im in (bgr, bgra, img[:, :, None], img.astype(np.float32) / 255.0):
        c = detect_corners(im, BOARD_9x6)
        assert c.found and np.linalg.norm(c.uv_px - truth, axis=1).max() < CORNER_TOL_PX


# -- corner refinements ------------------------------------------------------------------------
def _blurred_corner(u0, v0, angle_deg, size=41, sigma=1.0, ss=16):
    """A chessboard X-junction at (u0, v0) (pixel-centre coordinates), edges turned by
    ``angle_deg``, area-sampled (ss x ss per pixel) and Gaussian-blurred: (size, size) uint8.
    (An axis-aligned edge is exact only on the 1/ss sample grid: the test places it there.)"""
    import cv2

    n = size * ss
    c = (np.arange(n) + 0.5) / ss - 0.5
    xx, yy = np.meshgrid(c - u0, c - v0)
    a = np.radians(angle_deg)
    p, q = np.cos(a) * xx + np.sin(a) * yy, -np.sin(a) * xx + np.cos(a) * yy
    img = np.where(p * q > 0, 200.0, 30.0)
    img = img.reshape(size, ss, size, ss).mean(axis=(1, 3))
    return np.clip(np.rint(cv2.GaussianBlur(img, (0, 0), sigma)), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("u0,v0,angle", [(20.3125, 19.8125, 0.0), (19.61, 20.27, 23.0), (20.05, 20.45, -37.0)])
def test_saddle_refine_finds_a_blurred_corner(u0, v0, angle):
    from stereoloc.corners import saddle_refine

    img = _blurred_corner(u0, v0, angle)
    start = np.array([[round(u0) + 0.7, round(v0) - 0.6]])
    uv = saddle_refine(img, start, np.array([12.0]))
    assert np.hypot(*(uv[0] - [u0, v0])) < 0.02, uv


def test_saddle_refine_leaves_a_flat_patch_alone():
    from stereoloc.corners import saddle_refine

    flat = np.full((41, 41), 128, np.uint8)
    assert np.allclose(saddle_refine(flat, np.array([[20.2, 19.9]]), np.array([12.0])), [[20.2, 19.9]])


def test_detection_carries_every_refinement_and_pairing_keeps_them_aligned():
    from stereoloc.corners import REFINEMENTS

    board = Board("chessboard", 7, 11, 0.04)        # symmetric: pairing may renumber the right image
    tex, m = chessboard_texture(board)
    H = np.array([[1.0, 0.05, 90.0], [0.02, 1.0, 60.0], [0.0, 0.0, 1.0]])
    img = warp(tex, H)
    c = detect_corners(img, board)
    assert c.found and set(c.candidates) == set(REFINEMENTS) and c.refinement == "detector"
    assert np.array_equal(c.uv_px, c.candidates["detector"])
    sub = c.subset(c.ids[::-1][:10])
    assert np.array_equal(sub.refined("saddle").uv_px, c.candidates["saddle"][::-1][:10])
    flipped = Corners(c.uv_px[::-1], c.ids, c.image_size, c.method,
                      candidates={k: v[::-1] for k, v in c.candidates.items()})
    p = pair_corners(c, flipped, board)
    assert np.allclose(p.right.uv_px, c.uv_px)
    for k in REFINEMENTS:
        assert np.allclose(p.right.candidates[k], c.candidates[k])
    assert np.array_equal(p.refined("saddle").uv_right_px, c.candidates["saddle"])


def test_candidates_must_match_the_corners():
    with pytest.raises(ValidationError, match="candidate"):
        Corners(np.zeros((3, 2)), np.arange(3), ImageSize(10, 10), "sb", candidates={"x": np.zeros((2, 2))})


def test_refine_corners_rejects_an_unknown_method():
    from stereoloc.corners import refine_corners

    with pytest.raises(ValidationError, match="refinement"):
        refine_corners(np.zeros((20, 20), np.uint8), np.zeros((4, 2)), (2, 2), "magic")
