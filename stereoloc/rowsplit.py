"""Splitting trunk positions into the left and the right tree row.

The split works on a lateral coordinate (N,): ``u_px`` in the image, or metres across the rows'
direction on the ground, where :func:`lateral_direction` finds that direction.

* :func:`classify_reference`: the seed's Fig. 8 rule, a reference point and a threshold.
* :func:`classify_kmeans`: 2-means on the lateral coordinate, solved exactly on the sorted values.
* :func:`split_rows`: the one entry point :mod:`stereoloc.navline` calls, choosing among those
  and the ``"side"`` split (left or right of the camera, the sign of the lateral coordinate in G).
"""
from __future__ import annotations

import math

import numpy as np

from .errors import ValidationError
from .lines import as_points_2d

__all__ = ["CLASSIFIERS", "classify_reference", "classify_kmeans", "lateral_direction", "split_rows"]

#: Row splits: ``side`` (ground only: which side of the camera, across the rows' direction),
#: ``kmeans`` (2-means on the lateral coordinate), ``reference`` (the seed's Fig. 8 rule).
CLASSIFIERS = ("side", "kmeans", "reference")


def classify_reference(lateral, reference: float, threshold: float) -> np.ndarray:
    """The seed's Fig. 8 rule: a point whose lateral coordinate is within ``threshold`` of the
    reference point's (``|x_r - x_i| <= x_th``) joins the reference's row L1, the others L2.

    Parameters
    ----------
    lateral : (N,) float
        Lateral coordinate of each point (u_px in the image, metres across the rows on the
        ground).
    reference, threshold : float
        Same unit as ``lateral``; ``threshold`` > 0.

    Returns
    -------
    (N,) int : 0 for the left row, 1 for the right row (L1 is whichever side the reference
    point's group lies on).
    """
    x = np.asarray(lateral, dtype=float).reshape(-1)
    if not (threshold > 0 and math.isfinite(threshold)):
        raise ValidationError(f"classification threshold must be > 0, got {threshold}",
                              field="threshold")
    if not math.isfinite(reference):
        raise ValidationError("reference point must be finite", field="reference")
    in_l1 = np.abs(reference - x) <= threshold
    if not np.any(in_l1) or np.all(in_l1):
        return np.zeros(len(x), int)
    l1_left = x[in_l1].mean() <= x[~in_l1].mean()
    return np.where(in_l1, 0 if l1_left else 1, 1 if l1_left else 0).astype(int)


def classify_kmeans(lateral) -> np.ndarray:
    """2-means on the lateral coordinate (N,): the split of the sorted values that minimises the
    within-group sum of squares (exact, no iterations or seeds). Returns (N,) int, 0 = left
    (smaller lateral), 1 = right; all 0 for fewer than two distinct values."""
    x = np.asarray(lateral, dtype=float).reshape(-1)
    labels = np.zeros(len(x), int)
    cost, k = _best_split(x)
    if k is None:
        return labels
    order = np.argsort(x, kind="stable")
    labels[order[k:]] = 1
    return labels


def _best_split(x: np.ndarray) -> tuple[float, int | None]:
    """Within-group sum of squares of the best 2-split of ``x`` and the split index into the
    sorted values (``None`` when ``x`` has fewer than two distinct values)."""
    n = len(x)
    if n < 2:
        return 0.0, None
    s = np.sort(x)
    if s[0] == s[-1]:
        return 0.0, None
    c1, c2 = np.cumsum(s), np.cumsum(s * s)
    k = np.arange(1, n)                      # left group = s[:k]
    sl, ql = c1[k - 1], c2[k - 1]
    sr, qr = c1[-1] - sl, c2[-1] - ql
    sse = (ql - sl * sl / k) + (qr - sr * sr / (n - k))
    # ties: a split must fall between distinct values
    sse = np.where(s[k] > s[k - 1], sse, np.inf)
    j = int(np.argmin(sse))
    return float(sse[j]), int(k[j])


def _best_split_sse_many(x: np.ndarray) -> np.ndarray:
    """:func:`_best_split`'s sum of squares for each row of ``x`` (A, N) at once (A,)."""
    n = x.shape[1]
    if n < 2:
        return np.zeros(len(x))
    s = np.sort(x, axis=1)
    c1, c2 = np.cumsum(s, axis=1), np.cumsum(s * s, axis=1)
    k = np.arange(1, n)
    sl, ql = c1[:, :-1], c2[:, :-1]
    sr, qr = c1[:, -1:] - sl, c2[:, -1:] - ql
    sse = (ql - sl * sl / k) + (qr - sr * sr / (n - k))
    sse = np.where(s[:, 1:] > s[:, :-1], sse, np.inf)
    best = sse.min(axis=1)
    return np.where(np.isfinite(best), best, 0.0)      # all values equal: one group, no scatter


def lateral_direction(points, *, max_angle_deg: float = 45.0, step_deg: float = 0.5) -> np.ndarray:
    """The forward direction (2,) of parallel ground rows through ``points`` (N, 2): the angle
    (searched within ``±max_angle_deg`` of +z, then refined) at which the 1D 2-means split of
    the lateral coordinate leaves the least within-group scatter."""
    p = as_points_2d(points)
    ang = np.radians(np.arange(-max_angle_deg, max_angle_deg + 1e-9, step_deg))

    def score(a):
        lat = p[:, 0] * math.cos(a) - p[:, 1] * math.sin(a)
        return _best_split(lat)[0]

    scores = _best_split_sse_many(p[:, 0][None, :] * np.cos(ang)[:, None]
                                  - p[:, 1][None, :] * np.sin(ang)[:, None])
    a0 = float(ang[int(np.argmin(scores))])
    from scipy.optimize import minimize_scalar

    h = math.radians(step_deg)
    r = minimize_scalar(score, bounds=(a0 - h, a0 + h), method="bounded",
                        options={"xatol": 1e-6})
    a = float(r.x) if r.fun <= score(a0) else a0
    return np.array([math.sin(a), math.cos(a)])



def split_rows(lateral, classify: str, *, frame: str, reference: float | None = None,
               threshold: float | None = None, row_spacing: float | None = None) -> np.ndarray:
    """Labels (N,) int, 0 = left row, 1 = right row, for the lateral coordinates (N,).

    ``classify`` is one of :data:`CLASSIFIERS`. ``"side"`` needs ``frame == "ground"`` (the
    camera is at G's origin, so the sign of the lateral coordinate is its side). ``"reference"``
    defaults ``reference`` to the smallest lateral value and ``threshold`` to half the row
    spacing when known, else half the lateral range (1 when that is 0).
    """
    lat = np.asarray(lateral, dtype=float).reshape(-1)
    if classify == "side":
        if frame != "ground":
            raise ValidationError("the side split needs ground positions (the camera is at G's "
                                  "origin); use kmeans or reference in the image", field="classify")
        return (lat > 0.0).astype(int)
    if classify == "reference":
        ref = float(lat.min()) if reference is None else float(reference)
        thr = threshold
        if thr is None:
            thr = (row_spacing / 2.0) if row_spacing is not None else (lat.max() - lat.min()) / 2.0
            if thr <= 0:
                thr = 1.0
        return classify_reference(lat, ref, thr)
    if classify == "kmeans":
        return classify_kmeans(lat)
    raise ValidationError(f"unknown classifier {classify!r}; known: {', '.join(CLASSIFIERS)}",
                          field="classify")
