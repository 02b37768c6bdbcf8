"""Calibration-board corner detection, and corner order made consistent within a stereo pair.

Chessboards: ``cv2.findChessboardCornersSB`` with its accuracy flags, falling back to the
classic ``cv2.findChessboardCorners`` + ``cv2.cornerSubPix`` when the sector-based detector
finds nothing. ChArUco boards: ``cv2.aruco.CharucoDetector`` (OpenCV >= 4.7 API); partial
views are allowed and every corner carries its board id.

Corner order. A detector may number a chessboard's corners from either end, and may even
return a mirrored numbering. Every detection is first made *right-handed* in the image (the
board's x axis turned onto its y axis clockwise, as the image's u onto v: the printed face is
seen from the front). For a board whose square counts differ in parity (10x7 squares) the
remaining 180-degree ambiguity is settled in each image by the colour of the squares: the
square diagonal to corner 0 is the dark one. A board that looks the same turned by 180 degrees
(8x12 or 9x7 squares, :attr:`stereoloc.board.Board.is_symmetric_180`; and
square grids, which also look the same turned by 90 degrees) cannot be settled in
one image, so :func:`pair_corners` turns the right image's numbering by the symmetry that best
agrees with the left image's (the in-image rotation between the two corner sets, which for a
stereo rig is small, is compared for each candidate numbering and the smallest wins).

Corner refinement. A detector's own sub-pixel output is not trusted blindly: every chessboard
detection also carries the corners refined by two other methods (:data:`REFINEMENTS`):

- ``"detector"``: what the detector returned (``findChessboardCornersSB`` with
  ``CALIB_CB_ACCURACY``, or classic detection + ``cornerSubPix``);
- ``"subpix"``: ``cv2.cornerSubPix`` started there, half-window a third of the local corner spacing;
- ``"saddle"``: the saddle point of a quadratic fitted (Gaussian-weighted least squares) to the
  Gaussian-smoothed image around each corner, iterated to convergence (:func:`saddle_refine`).

They are kept side by side in :attr:`Corners.candidates`; which one a data set uses is decided by
the calibration on the user's own views (held-out reprojection error, see
:func:`stereoloc.calibration.select_refinement`). Measured on randomised renders
(docs/calibration.md): the saddle fit is the most accurate and the sector-based detector's output
carries a view-dependent bias of a few hundredths of a pixel.

Pixel coordinates are pixel-centre coordinates of the original (distorted) image.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Iterable, Sequence

import numpy as np

from .board import Board
from .errors import StereolocError, ValidationError
from .rig import ImageSize

__all__ = [
    "Corners",
    "CornerPair",
    "detect_corners",
    "detect_corners_many",
    "pair_corners",
    "pairs_from_detections",
    "CHESSBOARD_SB_FLAGS",
    "CHESSBOARD_CLASSIC_FLAGS",
    "MIN_CHARUCO_CORNERS",
    "REFINEMENTS",
    "refine_corners",
    "saddle_refine",
]

#: Corner refinements every chessboard detection carries (see the module docstring).
REFINEMENTS = ("detector", "subpix", "saddle")

#: Sector-based detector attempts (cv2 flag names), tried in order until one finds the board.
#: Measured on OpenCV's 26 sample images and 40 rendered 1280x720 views: ACCURACY alone found
#: 66/66 boards and was the fastest; NORMALIZE_IMAGE lost 4 (uneven light on the board), so it
#: is not used; EXHAUSTIVE is the second try.
CHESSBOARD_SB_FLAGS = (("CALIB_CB_ACCURACY",), ("CALIB_CB_EXHAUSTIVE", "CALIB_CB_ACCURACY"))
#: Classic detector flags (fallback, followed by cornerSubPix).
CHESSBOARD_CLASSIC_FLAGS = ("CALIB_CB_ADAPTIVE_THRESH", "CALIB_CB_NORMALIZE_IMAGE")


def _flags(names) -> int:
    import cv2

    f = 0
    for n in names:
        f |= getattr(cv2, n)
    return f



#: Fewest ChArUco corners a view must have to be used (a homography needs 4; 6 keeps
#: nearly collinear handfuls out).
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True, eq=False)
class Corners:
    """Board corners found in one image.

    Parameters
    ----------
    uv_px : (N, 2) float
        Corner positions, original image, pixel-centre coordinates.
    ids : (N,) int
        Board corner ids: rows of :meth:`stereoloc.board.Board.object_points`.
    image_size : ImageSize
    method : str
        ``"sb"``, ``"classic"``, ``"charuco"``, or ``""`` when nothing was found.
    reason : str
        Why nothing was found (empty when found).
    candidates : dict of str -> (N, 2) float, optional
        The same corners refined by each method of :data:`REFINEMENTS` (chessboards), in the
        order of ``ids``; ``uv_px`` is ``candidates[refinement]``.
    refinement : str
        Which candidate ``uv_px`` is (``"detector"`` unless chosen otherwise).
    """

    uv_px: np.ndarray
    ids: np.ndarray
    image_size: ImageSize
    method: str = ""
    reason: str = ""
    candidates: dict | None = None
    refinement: str = "detector"

    def __post_init__(self):
        uv = np.asarray(self.uv_px, dtype=np.float64).reshape(-1, 2)
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        if uv.shape[0] != ids.shape[0]:
            raise ValidationError(f"{uv.shape[0]} corners but {ids.shape[0]} ids", field="ids")
        if not np.all(np.isfinite(uv)):
            raise ValidationError("corner positions must be finite", field="uv_px")
        uv.setflags(write=False)
        ids.setflags(write=False)
        object.__setattr__(self, "uv_px", uv)
        object.__setattr__(self, "ids", ids)
        if self.candidates is not None:
            cands = {}
            for k, c in self.candidates.items():
                c = np.asarray(c, dtype=np.float64).reshape(-1, 2)
                if c.shape != uv.shape or not np.all(np.isfinite(c)):
                    raise ValidationError(f"candidate {k!r} must be finite and shaped like uv_px",
                                          field="candidates")
                c.setflags(write=False)
                cands[k] = c
            object.__setattr__(self, "candidates", cands)

    @property
    def found(self) -> bool:
        return self.ids.size > 0

    def __len__(self) -> int:
        return int(self.ids.size)

    @classmethod
    def none(cls, image_size: ImageSize, reason: str) -> "Corners":
        return cls(np.zeros((0, 2)), np.zeros(0, dtype=np.int64), image_size, "", reason)

    def subset(self, ids: np.ndarray) -> "Corners":
        """The corners with the given ids, in that order (every id must be present)."""
        pos = {int(i): k for k, i in enumerate(self.ids)}
        idx = np.array([pos[int(i)] for i in ids], dtype=np.int64)
        return self._take(idx)

    def _take(self, idx: np.ndarray) -> "Corners":
        cands = None if self.candidates is None else {k: c[idx] for k, c in self.candidates.items()}
        return Corners(self.uv_px[idx], self.ids[idx], self.image_size, self.method, self.reason, cands,
                       self.refinement)

    def refined(self, refinement: str) -> "Corners":
        """These corners with ``uv_px`` taken from ``candidates[refinement]`` (self when absent)."""
        if self.candidates is None or refinement not in self.candidates or refinement == self.refinement:
            return self
        return Corners(self.candidates[refinement], self.ids, self.image_size, self.method, self.reason,
                       self.candidates, refinement)


@dataclass(frozen=True, eq=False)
class CornerPair:
    """The corners of one stereo view, with ids seen in both images.

    ``left`` and ``right`` hold every corner found in each image (the mono solve uses
    them all); ``ids`` are the ones seen in both, for the stereo step. Names are the image
    files (or any label) the view came from.
    """

    left_name: str
    right_name: str
    left: Corners
    right: Corners
    ids: np.ndarray

    def refined(self, refinement: str) -> "CornerPair":
        """This view with both images' corners from ``refinement`` (see :meth:`Corners.refined`)."""
        return CornerPair(self.left_name, self.right_name, self.left.refined(refinement),
                          self.right.refined(refinement), self.ids)

    @property
    def uv_left_px(self) -> np.ndarray:
        """(M, 2) left corners of :attr:`ids`."""
        return self.left.subset(self.ids).uv_px

    @property
    def uv_right_px(self) -> np.ndarray:
        """(M, 2) right corners of :attr:`ids`."""
        return self.right.subset(self.ids).uv_px


# --------------------------------------------------------------------------------------
# detection
# --------------------------------------------------------------------------------------
def _gray(image: np.ndarray) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.ndim == 2:
        g = img
    elif img.ndim == 3 and img.shape[2] == 3:
        g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    elif img.ndim == 3 and img.shape[2] == 4:
        g = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
    elif img.ndim == 3 and img.shape[2] == 1:
        g = img[:, :, 0]
    else:
        raise ValidationError(f"expected an (H, W) or (H, W, 3) image, got shape {img.shape}", field="image")
    if g.dtype != np.uint8:
        if np.issubdtype(g.dtype, np.floating) and float(np.nanmax(g)) <= 1.0:
            g = g * 255.0
        g = np.clip(g, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(g)


def _subpix_window(uv_grid: np.ndarray) -> int:
    """Half-window for cornerSubPix: a third of the smallest corner spacing, 2..11 px."""
    d_row = np.linalg.norm(np.diff(uv_grid, axis=1), axis=2)
    d_col = np.linalg.norm(np.diff(uv_grid, axis=0), axis=2)
    spacing = float(min(d_row.min() if d_row.size else np.inf, d_col.min() if d_col.size else np.inf))
    if not np.isfinite(spacing):
        return 5
    return int(np.clip(spacing / 3.0, 2, 11))


def _sb_search_then_crop(gray: np.ndarray, board: Board) -> np.ndarray | None:
    """Find the board on a half-size image (fast), then run the accurate detector on a full-size
    crop around it. On 40 rendered 1280x720 views: 2.7x less CPU than the full image, all boards
    found, the same corner RMS (0.046 px)."""
    import cv2

    pattern = board.pattern_size
    h, w = gray.shape
    small = cv2.resize(gray, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
    ok, c = cv2.findChessboardCornersSB(small, pattern, flags=0)
    if not ok or c is None or len(c) != board.n_corners:
        return None
    p = (c.reshape(-1, 2).astype(np.float64) + 0.5) * 2.0 - 0.5
    cols, rows = pattern
    grid = p.reshape(rows, cols, 2)
    spacing = max(np.linalg.norm(np.diff(grid, axis=1), axis=2).max(),
                  np.linalg.norm(np.diff(grid, axis=0), axis=2).max())
    x0, y0 = np.maximum(np.floor(p.min(axis=0) - 2 * spacing), 0).astype(int)
    x1, y1 = np.minimum(np.ceil(p.max(axis=0) + 2 * spacing), [w - 1, h - 1]).astype(int)
    crop = np.ascontiguousarray(gray[y0:y1 + 1, x0:x1 + 1])
    ok, c = cv2.findChessboardCornersSB(crop, pattern, flags=_flags(CHESSBOARD_SB_FLAGS[0]))
    if not ok or c is None or len(c) != board.n_corners:
        return None
    return c.reshape(-1, 2).astype(np.float64) + [x0, y0]


#: Images at least this wide are searched at half size first (see ``_sb_search_then_crop``).
SEARCH_HALF_MIN_WIDTH = 960


def _detect_chessboard(gray: np.ndarray, board: Board) -> tuple[np.ndarray | None, str]:
    import cv2

    pattern = board.pattern_size
    if gray.shape[1] >= SEARCH_HALF_MIN_WIDTH:
        uv = _sb_search_then_crop(gray, board)
        if uv is not None:
            return uv, "sb"
    for names in CHESSBOARD_SB_FLAGS:
        ok, c = cv2.findChessboardCornersSB(gray, pattern, flags=_flags(names))
        if ok and c is not None and len(c) == board.n_corners:
            return c.reshape(-1, 2).astype(np.float64), "sb"
    ok, c = cv2.findChessboardCorners(gray, pattern, flags=_flags(CHESSBOARD_CLASSIC_FLAGS))
    if not ok or c is None or len(c) != board.n_corners:
        return None, "classic"
    cols, rows = pattern
    w = _subpix_window(c.reshape(rows, cols, 2).astype(np.float64))
    c = cv2.cornerSubPix(gray, np.ascontiguousarray(c, dtype=np.float32), (w, w), (-1, -1),
                         (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
    return c.reshape(-1, 2).astype(np.float64), "classic"


def _local_spacing(uv: np.ndarray, pattern_size: tuple[int, int]) -> np.ndarray:
    """(N,) distance from each grid corner to its nearest grid neighbour, px."""
    cols, rows = pattern_size
    g = uv.reshape(rows, cols, 2)
    out = np.full((rows, cols), np.inf)
    dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
    out[:, :-1] = np.minimum(out[:, :-1], dx)
    out[:, 1:] = np.minimum(out[:, 1:], dx)
    out[:-1, :] = np.minimum(out[:-1, :], dy)
    out[1:, :] = np.minimum(out[1:, :], dy)
    return out.ravel()


#: Saddle fit: patch half-size as a fraction of the local corner spacing (2..8 px), smoothing
#: sigma as a fraction of the spacing (at least SADDLE_MIN_SIGMA_PX), iterations.
SADDLE_RADIUS_FRACTION = 0.3
SADDLE_SIGMA_FRACTION = 0.15
SADDLE_MIN_SIGMA_PX = 0.7
SADDLE_ITERATIONS = 5
#: the saddle's curvature times the patch area must reach this many grey levels
SADDLE_MIN_CONTRAST = 2.0


@lru_cache(maxsize=16)
def _saddle_solver(r: int) -> np.ndarray:
    """(6, (2r+1)^2) weighted least-squares solver of the quadratic on a (2r+1)^2 patch."""
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1].astype(np.float64)
    x, y = xx.ravel(), yy.ravel()
    w = np.exp(-(x ** 2 + y ** 2) / (2 * (0.7 * r) ** 2))
    A = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], 1)
    return np.linalg.pinv(A * w[:, None]) * w[None, :]


def saddle_refine(gray: np.ndarray, uv_px: np.ndarray, spacing_px: np.ndarray) -> np.ndarray:
    """Refine chessboard corners to the saddle point of the smoothed image.

    Around each corner the image is resampled (centred on the current estimate), smoothed with a
    Gaussian, and ``a x^2 + b xy + c y^2 + d x + e y + f`` fitted over a patch; the fit's
    stationary point is the new estimate (iterated). A corner whose fit is not a saddle, or whose
    step leaves the patch, keeps its last estimate.

    Parameters
    ----------
    gray : (H, W) uint8
    uv_px : (N, 2) float, starting corners (pixel-centre coordinates)
    spacing_px : (N,) float, distance to the nearest neighbouring corner

    Returns
    -------
    (N, 2) float
    """
    import cv2

    g = np.asarray(gray, dtype=np.float32)
    out = np.asarray(uv_px, dtype=np.float64).copy()
    for k in range(len(out)):
        s = float(spacing_px[k]) if np.isfinite(spacing_px[k]) else 10.0
        r = int(np.clip(round(SADDLE_RADIUS_FRACTION * s), 2, 8))
        sig = max(SADDLE_MIN_SIGMA_PX, SADDLE_SIGMA_FRACTION * s)
        pad = r + int(np.ceil(3 * sig)) + 1
        solver = _saddle_solver(r)
        p = out[k].copy()
        for _ in range(SADDLE_ITERATIONS):
            patch = cv2.getRectSubPix(g, (2 * pad + 1, 2 * pad + 1), (float(p[0]), float(p[1])))
            sm = cv2.GaussianBlur(patch, (0, 0), sig)
            a, b, c, d, e, _f = solver @ sm[pad - r:pad + r + 1, pad - r:pad + r + 1].ravel().astype(np.float64)
            det = 4 * a * c - b * b
            # not a saddle, or too faint to be one (a flat patch fits noise): leave it
            if det >= 0 or np.sqrt(-det) * r * r < SADDLE_MIN_CONTRAST:
                break
            step = np.array([(-2 * c * d + b * e) / det, (b * d - 2 * a * e) / det])
            if not np.all(np.isfinite(step)) or np.hypot(*step) > 0.5 * r:
                break
            p = p + step
            if np.hypot(*step) < 1e-3:
                break
        out[k] = p
    return out


def refine_corners(gray: np.ndarray, uv_px: np.ndarray, pattern_size: tuple[int, int], method: str) -> np.ndarray:
    """Chessboard corners (N, 2), grid order of ``pattern_size``, refined by ``method`` of
    :data:`REFINEMENTS` (``"detector"`` returns them unchanged)."""
    import cv2

    uv = np.asarray(uv_px, dtype=np.float64).reshape(-1, 2)
    if method == "detector":
        return uv.copy()
    sp = _local_spacing(uv, pattern_size)
    if method == "subpix":
        w = int(np.clip(np.median(sp) / 3.0, 2, 11))
        c = cv2.cornerSubPix(gray, np.ascontiguousarray(uv.reshape(-1, 1, 2), dtype=np.float32), (w, w), (-1, -1),
                             (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
        return c.reshape(-1, 2).astype(np.float64)
    if method == "saddle":
        return saddle_refine(gray, uv, sp)
    raise ValidationError(f"must be one of {', '.join(REFINEMENTS)}, got {method!r}", field="refinement")


def _right_handed(grid: np.ndarray) -> np.ndarray:
    """Flip a (rows, cols, 2) corner grid's rows when its numbering is mirrored in the image."""
    ax = (grid[:, -1] - grid[:, 0]).mean(axis=0)      # along the board's x (columns)
    ay = (grid[-1, :] - grid[0, :]).mean(axis=0)      # along the board's y (rows)
    if ax[0] * ay[1] - ax[1] * ay[0] < 0:
        grid = grid[::-1]
    return grid


def _sample(gray: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Mean intensity in a 3x3 patch around each point (N, 2); NaN outside the image."""
    h, w = gray.shape
    out = np.full(len(uv), np.nan)
    for k, (u, v) in enumerate(uv):
        iu, iv = int(round(u)), int(round(v))
        if 1 <= iu < w - 1 and 1 <= iv < h - 1:
            out[k] = gray[iv - 1:iv + 2, iu - 1:iu + 2].mean()
    return out


def _dark_first(grid: np.ndarray, gray: np.ndarray) -> np.ndarray:
    """Turn a right-handed grid by 180 degrees unless the squares of corner 0's colour are dark.

    Squares between corners (i, j)..(i+1, j+1) with even i + j have the colour of the
    outer square diagonal to corner 0. Only meaningful for boards whose 180-degree turn
    swaps the colours (square counts of different parity).
    """
    centres = 0.25 * (grid[:-1, :-1] + grid[1:, :-1] + grid[:-1, 1:] + grid[1:, 1:])
    jj, ii = np.meshgrid(np.arange(centres.shape[0]), np.arange(centres.shape[1]), indexing="ij")
    vals = _sample(gray, centres.reshape(-1, 2))
    even = ((ii + jj) % 2 == 0).ravel()
    a, b = np.nanmean(vals[even]), np.nanmean(vals[~even])
    if np.isfinite(a) and np.isfinite(b) and a > b:
        grid = grid[::-1, ::-1]
    return grid


def _colour_decides(board: Board) -> bool:
    """True when a 180-degree turn of the board swaps its square colours (so one image
    settles the numbering)."""
    sc, sr = board.squares
    return board.kind == "chessboard" and (sc + sr) % 2 == 1


def _aruco_objects(board: Board):
    import cv2

    cb = board.cv2_charuco_board()
    cp = cv2.aruco.CharucoParameters()
    cp.minMarkers = 2
    cp.tryRefineMarkers = True
    dp = cv2.aruco.DetectorParameters()
    dp.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.CharucoDetector(cb, cp, dp, cv2.aruco.RefineParameters())


def detect_corners(image: np.ndarray, board: Board, *, min_corners: int = MIN_CHARUCO_CORNERS) -> Corners:
    """Find the board's corners in one image.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8
        Original (distorted) image, BGR when in colour.
    board : Board
    min_corners : int
        ChArUco only: fewer corners than this count as not found.

    Returns
    -------
    Corners
        ``found`` is False (and ``reason`` says why) when the board is not there; a
        chessboard is either found whole or not at all.
    """
    gray = _gray(image)
    size = ImageSize(gray.shape[1], gray.shape[0])
    if board.kind == "chessboard":
        uv, method = _detect_chessboard(gray, board)
        if uv is None:
            return Corners.none(size, f"no {board.pattern_size[0]}x{board.pattern_size[1]} chessboard found")
        cols, rows = board.pattern_size
        grid = _right_handed(uv.reshape(rows, cols, 2))
        if _colour_decides(board):
            grid = _dark_first(grid, gray)
        uv = grid.reshape(-1, 2)
        cands = {m: refine_corners(gray, uv, board.pattern_size, m) for m in REFINEMENTS}
        return Corners(uv, np.arange(board.n_corners), size, method, candidates=cands)

    det = _aruco_objects(board)
    cc, cids, mcorners, mids = det.detectBoard(gray)
    n_markers = 0 if mids is None else len(mids)
    if cids is None or len(cids) == 0:
        if n_markers > 0:
            hint = ("" if board.legacy_pattern or board.rows % 2 else
                    "; if the board was made with OpenCV < 4.6 or calib.io, try --legacy-pattern")
            return Corners.none(size, f"{n_markers} markers but no ChArUco corners "
                                      f"(wrong board size or dictionary?{hint})")
        return Corners.none(size, f"no {board.dictionary} markers found")
    if len(cids) < min_corners:
        return Corners.none(size, f"only {len(cids)} ChArUco corners (need {min_corners})")
    ids = cids.reshape(-1).astype(np.int64)
    order = np.argsort(ids)
    uv = _refine_charuco(gray, cc.reshape(-1, 2).astype(np.float64)[order], board)
    return Corners(uv, ids[order], size, "charuco")


def _refine_charuco(gray: np.ndarray, uv: np.ndarray, board: Board) -> np.ndarray:
    """Re-refine ChArUco corners with a window that stays clear of the markers.

    OpenCV's interpolation refines with a window that can reach the marker edges next to a
    corner, which pulls corners by tenths of a pixel; a window of 60 % of the corner-to-marker
    gap keeps to the two touching squares.
    """
    import cv2

    if len(uv) < 2:
        return uv
    d = np.linalg.norm(uv[:, None, :] - uv[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    spacing = float(np.median(d.min(axis=1)))
    gap = (board.square_size_m - board.marker_size_m) / (2.0 * board.square_size_m) * spacing
    w = int(np.clip(0.6 * gap, 2, 11))
    out = cv2.cornerSubPix(gray, np.ascontiguousarray(uv.reshape(-1, 1, 2), dtype=np.float32), (w, w), (-1, -1),
                           (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-3))
    return out.reshape(-1, 2).astype(np.float64)


def _detect_one(args):
    source, board, load, min_corners = args
    try:
        image = load(source) if load is not None else source
        return detect_corners(image, board, min_corners=min_corners)
    except StereolocError as e:
        return e


def detect_corners_many(sources: Sequence, board: Board, *, load: Callable | None = None,
                        workers: int | None = None, progress: bool | None = None,
                        desc: str = "corners", min_corners: int = MIN_CHARUCO_CORNERS) -> list:
    """Detect corners in many images in parallel (threads; OpenCV releases the GIL).

    Parameters
    ----------
    sources : sequence
        Images, or anything ``load`` turns into an image (e.g. paths).
    load : callable, optional
        ``load(source) -> image``; raising a :class:`~stereoloc.errors.StereolocError`
        (e.g. an unreadable file) makes that item's result the error.
    workers : int, optional
        Threads; default ``min(2, os.cpu_count())``.
    progress : bool, optional
        Show a tqdm bar (default: only on a terminal).

    Returns
    -------
    list
        One :class:`Corners` or :class:`~stereoloc.errors.StereolocError` per source, in order.
    """
    from concurrent.futures import ThreadPoolExecutor

    from tqdm import tqdm

    workers = workers or min(2, os.cpu_count() or 1)
    jobs = [(s, board, load, min_corners) for s in sources]
    disable = None if progress is None else (not progress)
    if workers <= 1 or len(jobs) <= 1:
        return [_detect_one(j) for j in tqdm(jobs, desc=desc, disable=disable, unit="img")]
    with ThreadPoolExecutor(max_workers=workers) as ex:
        return list(tqdm(ex.map(_detect_one, jobs), total=len(jobs), desc=desc, disable=disable, unit="img"))


# --------------------------------------------------------------------------------------
# pairing
# --------------------------------------------------------------------------------------
def _grid_symmetries(board: Board) -> list[np.ndarray]:
    """Index permutations (for a grid of ``pattern_size``) under which the board looks the
    same, excluding the identity; empty when one image settles the numbering."""
    if board.kind != "chessboard" or _colour_decides(board):
        return []
    cols, rows = board.pattern_size
    idx = np.arange(cols * rows).reshape(rows, cols)
    perms = [idx[::-1, ::-1].ravel()]
    if cols == rows:
        # a square grid turned by 90 degrees keeps its shape; with an even number of squares
        # per side it also keeps its colours only for 180 degrees, but offering the turn is
        # harmless: the angle test picks the numbering that agrees with the other image.
        perms += [np.rot90(idx, 1).ravel(), np.rot90(idx, 3).ravel()]
    return perms


def _inplane_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle (degrees) of the 2D Procrustes fit taking centred ``a`` onto ``b``."""
    a = a - a.mean(axis=0)
    b = b - b.mean(axis=0)
    s = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    c = float(np.sum(a * b))
    return float(np.degrees(np.arctan2(s, c)))


def pair_corners(left: Corners, right: Corners, board: Board, *, left_name: str = "",
                 right_name: str = "") -> CornerPair:
    """Pair one view's corners: consistent numbering, ids seen in both images.

    For boards one image cannot orient (see the module docstring), the right image's
    numbering is replaced by the board symmetry whose in-image rotation relative to the left
    image is smallest; for a stereo rig the true one is a few degrees, a wrong one ~180.
    """
    if not left.found or not right.found:
        return CornerPair(left_name, right_name, left, right, np.zeros(0, dtype=np.int64))
    perms = _grid_symmetries(board)
    if perms:
        best = (abs(_inplane_angle_deg(left.uv_px, right.uv_px)), None)
        for p in perms:
            ang = abs(_inplane_angle_deg(left.uv_px, right.uv_px[p]))
            if ang < best[0]:
                best = (ang, p)
        if best[1] is not None:
            perm = best[1]
            cands = None if right.candidates is None else {k: c[perm] for k, c in right.candidates.items()}
            right = Corners(right.uv_px[perm], right.ids, right.image_size, right.method, right.reason, cands,
                            right.refinement)
    ids = np.intersect1d(left.ids, right.ids)
    return CornerPair(left_name, right_name, left, right, ids)


def pairs_from_detections(names: Iterable[tuple[str, str]], left: Sequence[Corners],
                          right: Sequence[Corners], board: Board) -> list[CornerPair]:
    """:func:`pair_corners` over many views."""
    return [pair_corners(l, r, board, left_name=a, right_name=b)
            for (a, b), l, r in zip(names, left, right)]
