"""The orchard ground frame G: from the rig's mount, or fitted to ground points per pair.

``GroundModel.T_G_cam`` maps the LEFT camera frame into G (docs/conventions.md: origin on
the ground below the left optical centre, x right, y down, z forward along the heading).

- :func:`ground_from_mount` uses the known mount (height, pitch, roll).
- :func:`fit_ground_plane` fits a plane to 3D points of the ground (left camera frame) with
  RANSAC (open3d's ``segment_plane``, imported lazily) and a least-squares refit on the inliers,
  and derives the height, pitch and roll from it.
- :func:`ground_points` picks candidate ground points from a disparity map: the lower part of
  the image, outside the trunk boxes, triangulated and kept below the camera;
  :func:`ground_for_pair` fits G to one pair that way (``locate --ground auto``).
- :func:`ground_ray_check` compares each located trunk's contact disparity with where its
  contact pixel's ray meets the ground (after removing the pair's shared ground-frame error) and
  inflates the standard deviation of the trunks that disagree.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .errors import LocalisationError, ValidationError
from .frames import T_from_Rt, T_G_cam_from_mount, mount_from_R_G_cam, transform_points
from .rig import Mount

_NAN = float("nan")

__all__ = ["GroundModel", "ground_from_mount", "fit_ground_plane", "ground_from_plane",
           "ground_points", "ground_for_pair", "ground_ray_check"]


@dataclass(frozen=True, eq=False)
class GroundModel:
    """The ground frame of one pair.

    Attributes
    ----------
    T_G_cam : (4, 4) float
        Left camera frame -> G (``T_ground_cam``: its deprecated alias, before 0.2.0).
    height_m, pitch_deg, roll_deg : float
        The mount these correspond to (docs/conventions.md signs).
    source : str
        ``"mount"`` or ``"fit"``.
    n_inliers : int
        Ground points supporting a fit (0 for a mount).
    rms_m : float
        RMS distance of the inliers from the plane (NaN for a mount).
    """

    T_G_cam: np.ndarray
    height_m: float
    pitch_deg: float
    roll_deg: float
    source: str = "mount"
    n_inliers: int = 0
    rms_m: float = float("nan")

    @property
    def T_ground_cam(self) -> np.ndarray:
        """Deprecated alias of :attr:`T_G_cam` (removed in 0.3.0)."""
        return self.T_G_cam

    @property
    def up_cam(self) -> np.ndarray:
        """Unit vector pointing up (against gravity), left camera frame (3,)."""
        return -self.T_G_cam[1, :3]

    def ground_from_cam(self, p_cam: np.ndarray) -> np.ndarray:
        """Points (N, 3) left camera frame -> G."""
        return transform_points(self.T_G_cam, p_cam)

    @property
    def mount(self) -> Mount:
        return Mount(self.height_m, self.pitch_deg, self.roll_deg)


def ground_from_mount(mount: Mount) -> GroundModel:
    """The ground frame of a rig with a known ``mount``."""
    if not isinstance(mount, Mount):
        raise ValidationError("expected a Mount (height_m, pitch_deg, roll_deg)", field="mount")
    T_G_cam = T_G_cam_from_mount(mount.height_m, mount.pitch_deg, mount.roll_deg)
    return GroundModel(T_G_cam, mount.height_m, mount.pitch_deg, mount.roll_deg, "mount")


def ground_from_plane(normal_cam: np.ndarray, offset_m: float, *, n_inliers: int = 0,
                      rms_m: float = float("nan")) -> GroundModel:
    """The ground frame of the plane ``n . p + offset = 0`` (left camera frame).

    ``normal_cam`` (3,) may point either way; it is turned to point up (away from the ground,
    towards the camera, which sits above the plane). The camera's height is the distance of its
    optical centre from the plane; G's y axis is the downward normal, z the optical axis
    projected onto the plane.
    """
    n = np.asarray(normal_cam, dtype=float).reshape(3)
    norm = float(np.linalg.norm(n))
    if not norm > 0:
        raise ValidationError("plane normal is zero", field="normal_cam")
    n, off = n / norm, float(offset_m) / norm
    if off < 0:       # camera origin must be on the positive (upper) side: n . 0 + off > 0
        n, off = -n, -off
    height = off
    if not height > 0:
        raise LocalisationError("the fitted ground plane passes through the camera", field="ground")
    down = -n
    z_opt = np.array([0.0, 0.0, 1.0])
    fwd = z_opt - down * float(down @ z_opt)
    if np.linalg.norm(fwd) < 1e-6:
        raise LocalisationError("the camera looks straight down; heading undefined", field="ground")
    fwd /= np.linalg.norm(fwd)
    right = np.cross(down, fwd)
    R_G_cam = np.stack([right, down, fwd])       # rows: G's axes in camera coordinates
    pitch, roll = mount_from_R_G_cam(R_G_cam)
    T_G_cam = T_from_Rt(R_G_cam, [0.0, -height, 0.0])
    return GroundModel(T_G_cam, height, pitch, roll, "fit", int(n_inliers), float(rms_m))


def fit_ground_plane(points_cam: np.ndarray, *, distance_threshold_m: float = 0.03,
                     ransac_n: int = 3, num_iterations: int = 500, seed: int = 0,
                     min_inliers: int = 200, max_points: int = 20000,
                     prior_mount: Mount | None = None, max_tilt_deg: float = 25.0) -> GroundModel:
    """RANSAC ground plane through ``points_cam`` (N, 3), left camera frame, metres.

    Parameters
    ----------
    distance_threshold_m : float
        Inlier distance for RANSAC (and the refit).
    seed : int
        Random seed (open3d's RANSAC is seeded through ``o3d.utility.random.seed``), so a fit
        is reproducible.
    min_inliers : int
        Fewer inliers raise :class:`LocalisationError`.
    max_points : int
        Points are subsampled (seeded) to this many before RANSAC, for speed.
    prior_mount : Mount, optional
        When given, a plane tilted more than ``max_tilt_deg`` from the prior's ground is rejected.

    Returns
    -------
    GroundModel with ``source == "fit"``.
    """
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] < max(min_inliers, ransac_n):
        raise LocalisationError(f"only {p.shape[0]} ground points; need at least {min_inliers}",
                                field="ground")
    rng = np.random.default_rng(seed)
    if p.shape[0] > max_points:
        p = p[rng.choice(p.shape[0], max_points, replace=False)]
    try:
        import open3d as o3d
    except (ImportError, OSError):  # open3d missing or its libusb: plain numpy RANSAC
        o3d = None
    if o3d is not None:
        try:
            o3d.utility.random.seed(int(seed))
        except AttributeError:  # older open3d
            pass
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
        plane, idx = pc.segment_plane(distance_threshold=float(distance_threshold_m),
                                      ransac_n=int(ransac_n), num_iterations=int(num_iterations))
        inl = np.zeros(p.shape[0], bool)
        inl[np.asarray(idx, dtype=int)] = True
        a = np.asarray(plane, dtype=float)
    else:  # plain numpy RANSAC
        best = None
        for _ in range(int(num_iterations)):
            s = p[rng.choice(p.shape[0], 3, replace=False)]
            n = np.cross(s[1] - s[0], s[2] - s[0])
            if np.linalg.norm(n) < 1e-12:
                continue
            n /= np.linalg.norm(n)
            m = np.abs(p @ n - n @ s[0]) < distance_threshold_m
            if best is None or m.sum() > best[1].sum():
                best = (np.append(n, -n @ s[0]), m)
        a, inl = best
    # least-squares refit on the inliers (RANSAC's plane comes from 3 points only)
    for _ in range(2):
        q = p[inl]
        if q.shape[0] < min_inliers:
            raise LocalisationError(f"only {q.shape[0]} points on the ground plane; need "
                                    f"{min_inliers}", field="ground")
        c = q.mean(axis=0)
        _, _, Vt = np.linalg.svd(q - c, full_matrices=False)
        n = Vt[2]
        a = np.append(n, -n @ c)
        inl = np.abs(p @ a[:3] + a[3]) < distance_threshold_m
    rms = float(np.sqrt(np.mean((p[inl] @ a[:3] + a[3]) ** 2)))
    g = ground_from_plane(a[:3], a[3], n_inliers=int(inl.sum()), rms_m=rms)
    if prior_mount is not None:
        up_prior = -T_G_cam_from_mount(prior_mount.height_m, prior_mount.pitch_deg,
                                            prior_mount.roll_deg)[1, :3]
        tilt = math.degrees(math.acos(float(np.clip(up_prior @ g.up_cam, -1, 1))))
        if tilt > max_tilt_deg:
            raise LocalisationError(f"fitted ground is tilted {tilt:.1f} deg from the mount's "
                                    f"(> {max_tilt_deg})", field="ground")
    return g


def ground_for_pair(rect, left: np.ndarray, right: np.ndarray, *, mount: Mount | None = None,
                    detections=(), preset=None, seed: int = 0, step_px: int = 2) -> GroundModel:
    """Fit the ground frame of one ORIGINAL pair (``locate --ground auto``).

    SGBM (``preset``, default :func:`~stereoloc.disparity.sgbm_preset` for the rectification
    ``rect``) on the lower half of the rectified frame, the boxes ``detections`` (original left
    image) masked out, RANSAC plane (:func:`fit_ground_plane`). ``mount`` (optional) is only a
    sanity prior.

    Raises
    ------
    LocalisationError
        Too few ground points, or a plane tilted too far from the mount's.
    """
    from .disparity import compute_disparity, sgbm_preset

    rl, rr = rect.rectify_images(left, right)
    W, H = rect.size.as_tuple()
    if preset is None:
        preset = sgbm_preset(rect.size, rect=rect)
    disp = compute_disparity(rl, rr, preset, roi=(0, H // 2, W, H - H // 2))
    boxes = []
    for det in detections:
        c = rect.rect_from_original_left(np.array([[det.xmin, det.ymin], [det.xmax, det.ymin],
                                                   [det.xmin, det.ymax], [det.xmax, det.ymax]]))
        m = 0.15 * max(1.0, det.width_px)
        boxes.append((c[:, 0].min() - m, c[:, 1].min() - m, c[:, 0].max() + m, c[:, 1].max() + 3))
    pts = ground_points(rect, disp, exclude_boxes_rect=boxes, step_px=step_px)
    return fit_ground_plane(pts, seed=seed, prior_mount=mount)


def ground_ray_check(rect, ground: GroundModel, uc_px, d_front_px, d_ground_px, sigma_d_px, *,
                     box_sigma_px: float, ground_sigma_m: float, min_trunks: int,
                     model_min: int, chi: float, inlier_chi: float = 3.0,
                     inlier_floor_px: float = 0.1) -> list[tuple[float, bool, float, float]]:
    """Consistency of a pair's measured contacts with the ground (``locate``'s ground-ray check).

    Each trunk's front-surface disparity ``d_front_px`` is compared with ``d_ground_px``, the
    disparity where its contact pixel's ray meets the ground. What the pair's trunks share is a
    ground-frame error, not a measurement error: a pitch error of the mount or vehicle shifts
    every ground disparity alike, a roll error tilts the shift across the image, a height error
    scales it. That shared error is estimated robustly and each trunk is judged against the
    OTHERS only (leave-one-out), so one trunk's verdict does not depend on its own residual, and
    a false or biased box among the others (a truncated box, a finder's box whose bottom is off)
    cannot move it:

    1. hypotheses from minimal sets: the residual of each trunk (common shift) and, with
       ``model_min`` trunks or more, the shift/tilt/scale through every three trunks;
    2. for trunk k, the hypothesis with the largest consensus among the other trunks (residual
       within ``inlier_chi`` combined standard deviations, ``inlier_floor_px`` at least), built
       without k, is refitted by weighted least squares on that consensus set, with a prior on
       the mount error (``_PRIOR_ANGLE_DEG`` pitch and roll, ``_PRIOR_HEIGHT_REL`` height);
    3. the consensus must hold at least half of the other trunks, 2 and ``min_trunks - 1`` of
       them (a breakdown point of 50 %); tilt and scale are used only where they fit the others
       better than the shift alone by a chi-square drop above ``_CHI2_DROP_MIN`` (Akaike);
       without enough support trunk k is not checked.

    The part of trunk k's difference ``r`` from the prediction not explained by the ground ray's
    own uncertainty ``sigma_p`` (box bottom ``box_sigma_px``, ground height irregularity
    ``ground_sigma_m``, the prediction's variance) is taken as evidence of the measurement's
    error: ``sigma_d^2 = max(sigma_d^2, r^2 - sigma_p^2)``, when ``r^2`` exceeds ``chi^2``
    combined variances. With fewer than ``min_trunks`` usable trunks nothing is checked.

    (Re-matching near the ground ray's disparity returns to the same optimum: a biased match,
    not a wrong peak, so the honest answer is the larger sigma.)

    Parameters
    ----------
    rect : Rectification
    ground : GroundModel
    uc_px, d_front_px, d_ground_px, sigma_d_px : sequences of float, one per trunk
        Rectified contact column, front disparity (NaN: not measured), ground-ray disparity
        (NaN: unknown) and the measurement's standard deviation (px).

    Returns
    -------
    list of (sigma_d_px, mismatch, d_ray_px, sigma_ray_px), one per trunk: the (possibly
    inflated) standard deviation, whether it was inflated, and the ground ray's own estimate of
    the contact disparity (``d_ground_px`` plus the shared error predicted from the other
    trunks; NaN without a consensus) with its standard deviation. A trunk whose ``d_front_px``
    is NaN (no measured disparity) gets only the ground ray's estimate.
    """
    out = [(float(s), False, _NAN, _NAN) for s in sigma_d_px]
    idx = [k for k, (df, dg) in enumerate(zip(d_front_px, d_ground_px))
           if math.isfinite(dg) and math.isfinite(df)]
    n = len(idx)
    if n < max(1, min_trunks) or n < 2:
        return out
    h = max(float(ground.height_m), 1e-3)
    s_box = rect.fB_px_m / h * box_sigma_px / rect.fy_px

    def design(ks):
        dg_ = np.array([float(d_ground_px[k]) for k in ks]) + rect.doffs_px
        X_ = np.column_stack([np.ones(len(ks)), (np.array([uc_px[k] for k in ks]) - rect.cx_px) / rect.fx_px, dg_])
        return X_, s_box ** 2 + (dg_ * ground_sigma_m / h) ** 2

    X, s_p2 = design(idx)
    r = np.array([float(d_front_px[k]) - float(d_ground_px[k]) for k in idx])
    s_d = np.array([out[k][0] for k in idx])
    var = s_p2 + s_d ** 2
    tol = np.maximum(inlier_chi * np.sqrt(var), inlier_floor_px)
    # the prior on the shared error (zero mean): pitch and roll of the mount known to
    # ``_PRIOR_ANGLE_DEG``, its height to ``_PRIOR_HEIGHT_REL``; it keeps a fit through a few
    # trunks from extrapolating a tilt or scale the data do not support
    a_sd = rect.fB_px_m / h * math.radians(_PRIOR_ANGLE_DEG)
    prior = 1.0 / np.array([a_sd, a_sd, _PRIOR_HEIGHT_REL]) ** 2
    shift = _consensus(X[:, :1], r, tol, n_min=1)
    full = _consensus(X, r, tol, n_min=3) if n >= model_min else None

    need_min = max(1, min_trunks - 1)
    preds = _shared_error(shift, full, X, r, var, prior, X, np.eye(n, dtype=bool), max(need_min, 2, n // 2))
    _judge_measured(out, idx, r, s_p2, s_d, d_ground_px, preds, chi)
    # trunks without a measured disparity: the ground ray's alone, from all measured ones
    rest = [k for k, dg in enumerate(d_ground_px) if math.isfinite(dg) and k not in set(idx)]
    if rest:
        Xr, s_pr = design(rest)
        p_y, p_var, _, p_ok = _shared_error(shift, full, X, r, var, prior, Xr, np.zeros((len(rest), n), bool),
                                            max(need_min, 2, (n + 1) // 2))
        for j, k in enumerate(rest):
            if p_ok[j]:
                out[k] = out[k][:2] + (float(d_ground_px[k]) + float(p_y[j]), math.sqrt(s_pr[j] + float(p_var[j])))
    return out


def _shared_error(shift, full, X, r, var, prior, Xq, leave_out, need):
    """The pair's shared error at the design rows ``Xq`` (q, 3), each predicted from the
    measured rows of X but those ``leave_out`` (q, n) marks (:func:`_leave_one_out_all`'s
    arrays): the shift alone (``shift``: its consensus), or with tilt and scale (``full``;
    None: fewer trunks than the model needs) where they explain the others better than the
    shift alone by more than they cost (Akaike: a chi-square drop of 2 per parameter)."""
    preds = _leave_one_out_all(*shift, r, var, need, prior[:1], Xq[:, :1], leave_out)
    if full is None:
        return preds
    pf = _leave_one_out_all(*full, r, var, max(need, 4), prior, Xq, leave_out)
    both = pf[3] & preds[3]
    drop = np.zeros(len(Xq))
    if both.any():
        drop[both] = _chi2_drop_all(X, r, var, pf[2][both])
    use = pf[3] & (~preds[3] | (drop > _CHI2_DROP_MIN))
    return tuple(np.where(use[:, None] if a.ndim == 2 else use, b, a) for a, b in zip(preds, pf))


def _judge_measured(out, idx, r, s_p2, s_d, d_ground_px, preds, chi) -> None:
    """Step 2-3 of :func:`ground_ray_check` for the measured trunks ``idx``: each against the
    shared error predicted from the others (``preds``: :func:`_leave_one_out_all`'s);
    ``out[k]`` becomes (sigma, inflated, ground-ray disparity, its sigma)."""
    p_y, p_var, _, p_ok = (a.tolist() for a in preds)
    for i, k in enumerate(idx):
        if not p_ok[i]:
            continue
        e, v_pred = r[i] - p_y[i], p_var[i]
        s_p2k = s_p2[i] + v_pred
        ray = (float(d_ground_px[k]) + p_y[i], math.sqrt(s_p2k))
        excess = e * e - s_p2k
        if e * e > chi ** 2 * (s_p2k + s_d[i] ** 2) and excess > s_d[i] ** 2:
            out[k] = (math.sqrt(excess), True) + ray
        else:
            out[k] = out[k][:2] + ray


_MAX_HYPOTHESES = 2000


def _consensus(X: np.ndarray, y: np.ndarray, tol: np.ndarray, *, n_min: int):
    """Hypotheses of ``X b = y`` through every minimal set of ``n_min`` rows (at most
    ``_MAX_HYPOTHESES``, drawn with a fixed seed beyond that): ``(X, inliers (H, n) bool,
    members (H, n) bool, costs (H, n))``, a row an inlier of a hypothesis when its residual is
    within ``tol``, its cost the squared residual over ``tol^2`` (0 for an outlier)."""
    n, p = X.shape
    if n_min == 1:
        b = y[:, None] / X[:, :1]                              # (H=n, 1)
        member = np.eye(n, dtype=bool)
    else:
        sets = np.array(list(itertools.combinations(range(n), n_min)))
        if len(sets) > _MAX_HYPOTHESES:
            sets = sets[np.random.default_rng(0).choice(len(sets), _MAX_HYPOTHESES, replace=False)]
        A = X[sets]                                             # (H, 3, 3)
        det = np.linalg.det(A)
        good = np.abs(det) > 1e-9 * np.prod(np.abs(A).max(axis=1) + 1e-12, axis=1)
        sets, A = sets[good], A[good]
        if not len(sets):
            return X, np.zeros((0, n), bool), np.zeros((0, n), bool), np.zeros((0, n))
        b = np.linalg.solve(A, y[sets][..., None])[..., 0]      # (H, 3)
        member = np.zeros((len(sets), n), bool)
        np.put_along_axis(member, sets, True, axis=1)
    e = y[None, :] - b @ X.T
    inl = np.abs(e) <= tol[None, :]
    return X, inl, member, np.where(inl, e * e / (tol * tol)[None, :], 0.0)


def _wls(X, w, y, prior=None):
    """Weighted least squares of ``X b = y`` (weights ``w``, an optional prior precision on b)
    by the normal equations: ``(b, inverse normal matrix)``, or None when it is singular. A
    design of one or three columns (the ground check's) makes LAPACK's general solvers cost
    more in their call than in their arithmetic; a one-column design is solved in scalars."""
    Xw = X * w[:, None]
    N = X.T @ Xw
    if prior is not None:
        N = N + np.diag(prior)
    rhs = Xw.T @ y
    if N.shape == (1, 1):
        if not N[0, 0] > 0.0:
            return None
        C = np.array([[1.0 / N[0, 0]]])
    else:
        try:
            C = np.linalg.inv(N)
        except np.linalg.LinAlgError:
            return None
    return C @ rhs, C


def _wchi2(X, y, var, m) -> float:
    """Weighted chi-square of the least-squares fit of ``X b = y`` on the rows ``m``."""
    w = 1.0 / var[m]
    sol = _wls(X[m], w, y[m])
    if sol is None:                                            # a degenerate design: lstsq's minimum norm
        b = np.linalg.lstsq(X[m] * np.sqrt(w)[:, None], y[m] * np.sqrt(w), rcond=None)[0]
    else:
        b = sol[0]
    e = y[m] - X[m] @ b
    return float(e @ (w * e))


def _chi2_drop(X, y, var, keep) -> float:
    """How much better the shift, tilt and scale (all columns of X) fit the rows ``keep`` than
    the shift (first column) alone: the drop in weighted chi-square."""
    return _wchi2(X[:, :1], y, var, keep) - _wchi2(X, y, var, keep)


def _leave_one_out_all(X, inl, member, cost, y, var, need, prior, Xq, leave_out):
    """The shared error at each design row of ``Xq`` (q, p), from the best hypothesis built
    without the rows ``leave_out`` (q, n) bool marks for it (a trunk's own row, or none): the
    largest consensus among the other rows, then the smallest cost over them (MSAC; the first
    such hypothesis), refitted by weighted least squares on that consensus with the prior
    precision ``prior`` (p,) of the parameters (zero mean). All queries as one batch.

    Returns ``(prediction (q,), its variance (q,), consensus rows (q, n) bool, defined (q,)
    bool)``; a query is undefined when its consensus holds fewer than ``need`` rows."""
    q, p = Xq.shape
    n = X.shape[0]
    if not len(inl):
        return np.full(q, np.nan), np.full(q, np.nan), np.zeros((q, n), bool), np.zeros(q, bool)
    lo = leave_out.T.astype(float)                                       # (n, q)
    support = np.where(member.astype(float) @ lo > 0, -1, inl.sum(axis=1)[:, None] - inl.astype(float) @ lo)
    c = cost.sum(axis=1)[:, None] - cost @ lo                            # (H, q)
    top = support.max(axis=0)
    best = np.argmin(np.where(support == top[None, :], c, np.inf), axis=0)
    ok = top >= need
    keep = inl[best] & ~leave_out
    w = np.where(keep, 1.0 / var[None, :], 0.0)                           # (q, n)
    N = np.einsum("ir,rp,rq->ipq", w, X, X) + np.diag(prior)[None]
    rhs = np.einsum("ir,rp->ip", w * y[None, :], X)
    if p == 1:
        good = N[:, 0, 0] > 0.0
        C = 1.0 / np.where(good, N[:, 0, 0], 1.0)
        pred, pvar = Xq[:, 0] * C * rhs[:, 0], Xq[:, 0] * C * Xq[:, 0]
    else:
        Ci, good = np.linalg.inv(N), np.ones(q, bool)     # the prior makes every N positive definite
        pred = np.einsum("ip,ip->i", Xq, np.einsum("ipq,iq->ip", Ci, rhs))
        pvar = np.einsum("ip,ipq,iq->i", Xq, Ci, Xq)
    ok &= good
    return np.where(ok, pred, np.nan), np.where(ok, pvar, np.nan), keep, ok


def _chi2_drop_all(X, y, var, keeps) -> np.ndarray:
    """:func:`_chi2_drop` for each row of ``keeps`` (n_sets, n) bool, as one batch (a set
    whose full design is singular is done alone, as :func:`_wchi2` does it)."""
    w = np.where(keeps, 1.0 / var[None, :], 0.0)
    x0 = X[:, 0]
    b1 = (w @ (x0 * y)) / (w @ (x0 * x0))
    chi_shift = np.einsum("ir,ir->i", w, (y[None, :] - b1[:, None] * x0[None, :]) ** 2)
    N = np.einsum("ir,rp,rq->ipq", w, X, X)
    rhs = np.einsum("ir,rp->ip", w * y[None, :], X)
    try:
        b = np.einsum("ipq,iq->ip", np.linalg.inv(N), rhs)
    except np.linalg.LinAlgError:
        return np.array([_chi2_drop(X, y, var, k) for k in keeps])
    chi_full = np.einsum("ir,ir->i", w, (y[None, :] - b @ X.T) ** 2)
    return chi_shift - chi_full


_CHI2_DROP_MIN = 4.0
_PRIOR_ANGLE_DEG = 1.0      # standard deviation of the mount's pitch and roll errors
_PRIOR_HEIGHT_REL = 0.03    # ... and of its height, relative


def _median(a) -> float:
    """Median of a few finite values (np.median's NaN handling and generality cost ~10x here,
    once per pair)."""
    a = np.sort(np.asarray(a, dtype=float), axis=None)
    m = a.size // 2
    return float(a[m]) if a.size % 2 else 0.5 * float(a[m - 1] + a[m])


def ground_points(rect, disparity_px: np.ndarray, *, exclude_boxes_rect=(), step_px: int = 2,
                  min_row_frac: float = 0.5, max_distance_m: float = 12.0, step: int | None = None) -> np.ndarray:
    """Candidate ground points (N, 3), LEFT camera frame, from a rectified disparity map.

    Takes every ``step_px``-th pixel (``step``: its deprecated spelling before 0.2.0) of the lower ``1 - min_row_frac`` of the image with a valid
    disparity, outside the rectified boxes ``exclude_boxes_rect`` (sequence of
    ``(x0, y0, x1, y1)``), triangulates it, and keeps points below the optical centre
    (camera y > 0) closer than ``max_distance_m``.
    """
    if step is not None:
        step_px = step
    d = np.asarray(disparity_px)
    H, W = d.shape
    r0 = int(H * min_row_frac)
    vv, uu = np.mgrid[r0:H:step_px, 0:W:step_px]
    dd = d[r0:H:step_px, 0:W:step_px].astype(float)
    keep = np.isfinite(dd)
    for (x0, y0, x1, y1) in exclude_boxes_rect:
        keep &= ~((uu >= x0) & (uu <= x1) & (vv >= y0) & (vv <= y1))
    uv = np.stack([uu[keep], vv[keep]], axis=1).astype(float)
    p_rect = rect.points_from_disparity(uv, dd[keep])
    p = rect.left_from_rect(p_rect)
    ok = np.all(np.isfinite(p), axis=1) & (p[:, 1] > 0) & (p[:, 2] > 0) & (p[:, 2] < max_distance_m)
    return p[ok]


# -- pixels on the ground (monocular) ---------------------------------------------------------
# Where a pixel's ray meets the ground plane, and the ground line an image line is the picture
# of: the monocular navigation method (stereoloc navline --method mono) and the cost of the
# image bisector on the ground.
from .lines import Line2D, as_points_2d  # noqa: E402

__all__ += ["ground_from_pixels", "ground_line_from_image"]


def ground_from_pixels(uv_px, camera, T_G_cam: np.ndarray) -> np.ndarray:
    """Where the rays through pixels meet the ground plane: ``(x_m, z_m)`` (N, 2) in G.

    ``uv_px`` (N, 2) in the original image of ``camera`` (a :class:`stereoloc.rig.CameraModel`)
    is undistorted, turned into rays, moved to G with ``T_G_cam`` (4, 4; e.g.
    ``Mount.T_G_cam()``) and intersected with ``y = 0``. Monocular and only as good as the
    flat-ground and mount assumptions; NaN where a ray does not reach the ground ahead (at or
    above the horizon).
    """
    uv = as_points_2d(uv_px, "uv_px")
    out = np.full((len(uv), 2), np.nan)
    fin = np.all(np.isfinite(uv), axis=1)
    if not np.any(fin):
        return out
    T = np.asarray(T_G_cam, dtype=float)
    rays = camera.rays_from_pixels(uv[fin]) @ T[:3, :3].T
    o = T[:3, 3]
    down = rays[:, 1] > 1e-9
    t = np.where(down, -o[1] / np.where(down, rays[:, 1], 1.0), np.nan)
    p = o + rays * t[:, None]
    res = p[:, [0, 2]]
    res[~down | (t <= 0)] = np.nan
    out[fin] = res
    return out


def ground_line_from_image(line: Line2D, camera, T_G_cam: np.ndarray, *,
                           v_px: tuple[float, float]) -> Line2D | None:
    """The ground line (frame G) that an image line is the picture of.

    Two points of ``line`` (at image rows ``v_px``) are put on the ground with
    :func:`ground_from_pixels`. This turns an image line into a heading and offset
    (:func:`heading_offset`), and measures what the image bisector's bias costs on the ground.
    ``None`` when a point's ray does not reach the ground or the line is horizontal.
    """
    if line.frame != "image":
        raise ValidationError("expected an image line", field="frame")
    uv = line.u_of_v()
    if uv is None:
        return None
    v = np.asarray(v_px, dtype=float).reshape(2)
    xz = ground_from_pixels(np.stack([uv[0] * v + uv[1], v], axis=1), camera, T_G_cam)
    if not np.all(np.isfinite(xz)) or float(np.hypot(*(xz[1] - xz[0]))) == 0.0:
        return None
    return Line2D(xz[0], xz[1] - xz[0], "ground")

