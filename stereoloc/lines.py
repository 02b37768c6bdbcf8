"""Lines in a plane: the value :class:`Line2D` and the fits the navigation methods are built of.

* :func:`fit_line`: total least squares (the principal axis of the scatter), as well-posed for a
  row that is vertical in the image as for any other.
* :func:`fit_line_ransac`: robust to outliers (MSAC scoring, total-least-squares refit).
* :func:`fit_parallel_lines`: two parallel lines through two point sets, optionally a known
  distance apart.
* :func:`bisector` (the angle bisector of two lines, the seed's eq. 14 from direction vectors),
  :func:`bisector_slope_seed` (the seed's slope form, an independent reference for it) and
  :func:`deviation_deg` (the angle between two lines).

A line lives in one of two frames (:data:`FRAMES`): ``"image"`` is ``(u, v)`` pixels (u right,
v down) and "forward" along a row is up the image (-v); ``"ground"`` is ``(x, z)`` metres of the
orchard ground frame G seen from above (x right, z forward, docs/conventions.md) and "forward" is
+z. No function here knows about tree rows: :mod:`stereoloc.navline` builds the rows and the
centre line from these.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ValidationError

__all__ = [
    "FRAMES",
    "Line2D",
    "fit_line",
    "fit_line_ransac",
    "fit_parallel_lines",
    "bisector",
    "bisector_slope_seed",
    "deviation_deg",
    "rms_distance",
    "right_normal",
    "as_points_2d",
    "check_frame",
]

FRAMES = ("image", "ground")

_FORWARD = {"image": np.array([0.0, -1.0]), "ground": np.array([0.0, 1.0])}


def check_frame(frame: str) -> str:
    """``frame`` if it is one of :data:`FRAMES`, else a :class:`ValidationError`."""
    if frame not in FRAMES:
        raise ValidationError(f"unknown frame {frame!r}; known: {', '.join(FRAMES)}", field="frame")
    return frame


def right_normal(d: np.ndarray, frame: str) -> np.ndarray:
    """The unit normal pointing to the right of direction ``d`` (..., 2), as seen by someone
    looking along ``d`` (from above on the ground; in the image, with v down)."""
    d = np.asarray(d, dtype=float)
    if frame == "ground":   # x right, z forward: right of (0, 1) is (1, 0)
        return np.stack([d[..., 1], -d[..., 0]], axis=-1)
    return np.stack([-d[..., 1], d[..., 0]], axis=-1)   # u right, v down: right of (0, -1) is (1, 0)


def as_points_2d(points, name: str = "points") -> np.ndarray:
    """``points`` as an (N, 2) float array ((0, 2) when empty); a :class:`ValidationError`
    naming ``name`` for any other shape. Non-finite values pass through."""
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return np.zeros((0, 2))
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValidationError(f"expected an (N, 2) array, got shape {p.shape}", field=name)
    return p


@dataclass(frozen=True)
class Line2D:
    """An infinite line as a point and a unit direction.

    Parameters
    ----------
    point : (2,) float
        A point on the line: ``(u_px, v_px)`` in the image frame, ``(x_m, z_m)`` on the ground.
    direction : (2,) float
        Unit direction, normalised on construction and turned to point *forward* (up the image,
        or +z on the ground; a line across the forward axis points right).
    frame : {"image", "ground"}
    """

    point: tuple[float, float]
    direction: tuple[float, float]
    frame: str = "ground"

    def __post_init__(self):
        check_frame(self.frame)
        p = np.asarray(self.point, dtype=float).reshape(-1)
        d = np.asarray(self.direction, dtype=float).reshape(-1)
        if p.shape != (2,) or d.shape != (2,):
            raise ValidationError("point and direction must have 2 coordinates", field="line")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(d))):
            raise ValidationError("line has non-finite point or direction", field="line")
        n = float(np.hypot(d[0], d[1]))
        if n == 0.0:
            raise ValidationError("line direction is the zero vector", field="line.direction")
        d = d / n
        f = float(d @ _FORWARD[self.frame])
        if f < 0.0 or (f == 0.0 and d[0] < 0.0):
            d = -d
        object.__setattr__(self, "point", (float(p[0]), float(p[1])))
        object.__setattr__(self, "direction", (float(d[0]), float(d[1])))

    # -- derived values ---------------------------------------------------------------------
    @property
    def p(self) -> np.ndarray:
        return np.array(self.point)

    @property
    def d(self) -> np.ndarray:
        return np.array(self.direction)

    @property
    def normal(self) -> np.ndarray:
        """Unit normal (2,) pointing to the right of the forward direction."""
        return right_normal(self.d, self.frame)

    @property
    def angle_deg(self) -> float:
        """Angle of the forward direction from the frame's forward axis, > 0 turned right
        (clockwise seen from above on the ground; leaning right at the top in the image)."""
        d = self.direction
        if self.frame == "ground":
            return math.degrees(math.atan2(d[0], d[1]))
        return math.degrees(math.atan2(d[0], -d[1]))

    def signed_distance(self, points) -> np.ndarray:
        """Perpendicular distances (N,) of ``points`` (N, 2), > 0 right of the line."""
        p = as_points_2d(points)
        return (p - self.p) @ self.normal

    def foot(self, points) -> np.ndarray:
        """Closest points (N, 2) on the line to ``points`` (N, 2)."""
        p = as_points_2d(points)
        return self.p + np.outer((p - self.p) @ self.d, self.d)

    def at(self, t) -> np.ndarray:
        """Points ``point + t * direction`` (N, 2) for ``t`` (N,) in the frame's unit."""
        return self.p + np.outer(np.atleast_1d(np.asarray(t, dtype=float)), self.d)

    def u_at_v(self, v_px) -> np.ndarray:
        """Image lines: the column ``u`` (N,) where the line crosses rows ``v_px`` (N,)
        (NaN for a horizontal line)."""
        v = np.asarray(v_px, dtype=float)
        a, b = self.u_of_v() or (np.nan, np.nan)
        return a * v + b

    def u_of_v(self) -> tuple[float, float] | None:
        """``(a, b)`` of ``u = a * v + b`` (x as a function of the row, well-posed for rows
        that are vertical in the image); ``None`` for a horizontal line."""
        du, dv = self.direction
        if abs(dv) < 1e-12:
            return None
        a = du / dv
        return a, self.point[0] - a * self.point[1]

    def v_of_u(self) -> tuple[float, float] | None:
        """``(m, b)`` of the seed's ``y = m * x + b`` (v as a function of u); ``None`` for a
        vertical line, where the seed's form has no finite slope."""
        du, dv = self.direction
        if abs(du) < 1e-12:
            return None
        m = dv / du
        return m, self.point[1] - m * self.point[0]

    def transformed(self, R2: np.ndarray, t2: np.ndarray) -> "Line2D":
        """The line mapped by the 2D rigid motion ``p' = R2 @ p + t2`` (R2 (2, 2), t2 (2,))."""
        R2 = np.asarray(R2, dtype=float)
        return Line2D(R2 @ self.p + np.asarray(t2, dtype=float), R2 @ self.d, self.frame)

    def to_dict(self) -> dict:
        out = {"point": list(self.point), "direction": list(self.direction),
               "angle_deg": self.angle_deg}
        if self.frame == "image":
            uv = self.u_of_v()
            vu = self.v_of_u()
            out["u_of_v"] = None if uv is None else {"slope": uv[0], "intercept_px": uv[1]}
            out["v_of_u"] = None if vu is None else {"slope": vu[0], "intercept_px": vu[1]}
        return out



def fit_line(points, *, frame: str = "ground") -> Line2D | None:
    """Total-least-squares line through ``points`` (N, 2).

    The line through the centroid along the principal axis of the scatter: it minimises the
    perpendicular residuals, so it is as well-posed for a row that is vertical in the image
    as for any other (the seed's ``y = m x + b`` is not). ``None`` when there are fewer than
    two points or all of them coincide.
    """
    check_frame(frame)
    p = as_points_2d(points)
    if len(p) < 2 or not np.all(np.isfinite(p)):
        return None
    c = p.mean(axis=0)
    q = p - c
    scale = float(np.max(np.abs(q)))
    if scale == 0.0:
        return None
    _, s, vt = np.linalg.svd(q / scale, full_matrices=False)
    if s[0] == 0.0:
        return None
    return Line2D(c, vt[0], frame)


def rms_distance(line: Line2D | None, points: np.ndarray) -> float:
    """RMS perpendicular distance of ``points`` (N, 2) from ``line``, in the frame's unit; NaN
    without a line or points."""
    if line is None or len(points) == 0:
        return math.nan
    r = line.signed_distance(points)
    return float(np.sqrt(np.mean(r * r)))


def fit_line_ransac(points, threshold: float, *, frame: str = "ground", max_trials: int = 500,
                    rng: np.random.Generator | int | None = 0) -> tuple[Line2D | None, np.ndarray]:
    """Line through ``points`` (N, 2) robust to outliers (MSAC + total-least-squares refit).

    Every pair of points is tried when there are at most ``max_trials`` pairs, otherwise
    ``max_trials`` random pairs drawn with ``rng``. A hypothesis is scored by the truncated
    squared residual (MSAC: inliers count by how well they fit, outliers a constant), the best
    one's inliers (``|residual| <= threshold``, in the frame's unit) are refitted by total
    least squares, and the inlier set is recomputed until it no longer changes.

    Returns
    -------
    line : Line2D or None
        ``None`` when fewer than two points (or inliers) remain.
    inliers : (N,) bool
    """
    check_frame(frame)
    p = as_points_2d(points)
    n = len(p)
    if not (threshold > 0 and math.isfinite(threshold)):
        raise ValidationError(f"RANSAC threshold must be > 0, got {threshold}", field="threshold")
    if n < 2:
        return None, np.zeros(n, bool)
    if n * (n - 1) // 2 <= max_trials:
        i, j = np.triu_indices(n, 1)
    else:
        g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        i = g.integers(0, n, max_trials)
        j = (i + g.integers(1, n, max_trials)) % n
    d = p[j] - p[i]
    ln = np.hypot(d[:, 0], d[:, 1])
    keep = ln > 0
    if not np.any(keep):
        return None, np.zeros(n, bool)
    i, d, ln = i[keep], d[keep], ln[keep]
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / ln[:, None]
    res = np.abs(((p[None, :, :] - p[i][:, None, :]) * nrm[:, None, :]).sum(-1))   # (T, N)
    cost = np.minimum(res, threshold) ** 2
    best = int(np.argmin(cost.sum(axis=1)))
    inl = res[best] <= threshold
    line = None
    for _ in range(10):
        line = fit_line(p[inl], frame=frame)
        if line is None:
            return None, inl
        new = np.abs(line.signed_distance(p)) <= threshold
        if np.array_equal(new, inl) or np.count_nonzero(new) < 2:
            break
        inl = new
    return line, inl


def fit_parallel_lines(points_a, points_b, *, frame: str = "ground",
                       spacing: float | None = None) -> tuple[Line2D, Line2D] | None:
    """Two parallel lines, one through each point set (Na, 2) and (Nb, 2), least squares.

    Without ``spacing``: the common direction is the principal axis of the two sets' scatter
    about their own centroids, and each line passes through its centroid (the exact minimiser
    of the summed squared perpendicular residuals). With ``spacing`` (the frame's unit), the
    lines are also held that far apart (``b`` to the right of ``a``) and the direction is the
    1D minimiser of the residuals around the unconstrained one. ``None`` when there is not
    enough to fix a direction.
    """
    check_frame(frame)
    a, b = as_points_2d(points_a), as_points_2d(points_b)
    if len(a) < 1 or len(b) < 1 or len(a) + len(b) < 3:
        return None
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    q = np.concatenate([a - ca, b - cb])
    if len(q) < 2 or float(np.max(np.abs(q))) == 0.0:
        return None
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    d0 = vt[0]
    if spacing is None:
        return Line2D(ca, d0, frame), Line2D(cb, d0, frame)
    if not (spacing > 0 and math.isfinite(spacing)):
        raise ValidationError(f"row spacing must be > 0, got {spacing}", field="row_spacing")
    d0 = Line2D((0.0, 0.0), d0, frame).d
    theta0 = math.atan2(d0[1], d0[0])
    allp = np.concatenate([a, b])
    shift = np.concatenate([np.zeros(len(a)), np.full(len(b), float(spacing))])

    def cost_and_c(theta):
        d = np.array([math.cos(theta), math.sin(theta)])
        nrm = right_normal(d, frame)
        s = allp @ nrm - shift          # n.p - S*[in b] = c for every point
        c = float(s.mean())
        return float(np.sum((s - c) ** 2)), c, d

    from scipy.optimize import minimize_scalar

    r = minimize_scalar(lambda t: cost_and_c(t)[0], bounds=(theta0 - 0.5, theta0 + 0.5),
                        method="bounded", options={"xatol": 1e-10})
    _, c, d = cost_and_c(float(r.x))
    nrm = right_normal(d, frame)
    # feet of the centroids on the two constrained lines n.p = c and n.p = c + S
    pa = ca - (ca @ nrm - c) * nrm
    pb = cb - (cb @ nrm - c - spacing) * nrm
    return Line2D(pa, d, frame), Line2D(pb, d, frame)



def bisector(left: Line2D, right: Line2D, *, anchor=None) -> Line2D:
    """The angle bisector between the two rows: the points equidistant from both lines, on the
    side between them (the seed's eq. 14, built from direction vectors).

    With both directions pointing forward, the bisector's normal is the sum of the rows' right
    normals, whose length is ``2 cos(angle / 2)`` and never zero; for parallel rows it is the
    mid-line. The returned point is the foot of ``anchor`` (2,) (default: the middle of the two
    rows' points) on the bisector.
    """
    if left.frame != right.frame:
        raise ValidationError("rows are in different frames", field="frame")
    n1, n2 = left.normal, right.normal
    N = n1 + n2
    c = float(n1 @ left.p + n2 @ right.p)
    NN = float(N @ N)
    if NN < 1e-24:   # opposite directions cannot happen after canonicalisation; be safe anyway
        N, c, NN = n1, float(n1 @ (left.p + right.p) / 2), 1.0
    q = (left.p + right.p) / 2 if anchor is None else np.asarray(anchor, dtype=float)
    p0 = q - N * (float(N @ q) - c) / NN
    d = np.array([N[1], -N[0]]) if left.frame == "ground" else np.array([-N[1], N[0]])
    # direction = the rotation of N back to "forward" (inverse of right_normal)
    return Line2D(p0, d, left.frame)


def bisector_slope_seed(m1: float, m2: float) -> tuple[float, float]:
    """The two solutions ``m`` of the seed's eq. 14,
    ``(m - m1) / (1 + m m1) = (m2 - m) / (1 + m m2)``, i.e. the slopes of both angle bisectors of
    lines with slopes ``m1`` and ``m2`` (an independent reference for :func:`bisector`; it fails
    where the seed's slope form does, e.g. ``m1 + m2 = 0`` gives a vertical bisector, returned
    as ``inf``)."""
    a = m1 + m2
    b = 2.0 * (1.0 - m1 * m2)
    if abs(a) < 1e-15:
        return (0.0, math.inf) if b != 0 else (math.nan, math.nan)
    disc = math.sqrt(b * b + 4.0 * a * a)
    return ((-b + disc) / (2 * a), (-b - disc) / (2 * a))


def deviation_deg(a: Line2D, b: Line2D) -> float:
    """The angle between two lines in degrees, in [0, 90] (the seed's row-direction
    deviation: lines have no sense, so 179 degrees is a 1 degree deviation)."""
    if a.frame != b.frame:
        raise ValidationError("lines are in different frames", field="frame")
    c = abs(float(a.d @ b.d))
    s = abs(float(a.d[0] * b.d[1] - a.d[1] * b.d[0]))
    return math.degrees(math.atan2(s, c))

