"""Driving sequences: the rig moving down the alley, one rendered pair per frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError
from .orchard import RenderedPair, render_pair
from .scenes import CameraPose, Scene

__all__ = ["FramePose", "RenderedSequence", "render_sequence", "sequence_poses", "DRIVES", "TreeTruth",
           "PoseTruth", "drive_poses", "render_drive", "true_map", "true_trajectory", "DriveScore",
           "score_drive"]


@dataclass(frozen=True)
class FramePose:
    """Where the left camera was at one frame: ``time_s`` after the first frame."""

    frame: int
    time_s: float
    pose: CameraPose


class RenderedSequence(list):
    """A list of :class:`RenderedPair` (one per frame) with ``poses`` (tuple of FramePose)."""

    def __init__(self, pairs, poses):
        super().__init__(pairs)
        self.poses = tuple(poses)


def sequence_poses(start_pose: CameraPose, *, speed_mps: float, fps: float, n_frames: int, seed: int = 0,
                   sway_yaw_deg: float = 0.8, sway_offset_m: float = 0.05, sway_roll_deg: float = 0.5,
                   sway_pitch_deg: float = 0.4) -> list[FramePose]:
    """Poses of a vehicle driving at ``speed_mps`` along its heading, with a slow seeded sway
    (yaw, lateral offset, roll, pitch: sums of two sinusoids of random phase, periods 3-9 s).
    The first frame is ``start_pose`` plus the sway at t = 0."""
    for name, v, lo, hi in (("speed_mps", speed_mps, 0.0, 20.0), ("fps", fps, 0.1, 240.0)):
        if not (np.isfinite(v) and lo <= v <= hi):
            raise ValidationError(f"must be in [{lo:g}, {hi:g}], got {v!r}", field=name)
    if isinstance(n_frames, bool) or not float(n_frames).is_integer() or not 1 <= int(n_frames) <= 100000:
        raise ValidationError(f"must be a positive integer, got {n_frames!r}", field="n_frames")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5E9]))
    periods = rng.uniform(3.0, 9.0, (4, 2))
    phases = rng.uniform(0, 2 * np.pi, (4, 2))

    def sway(k, t, amp):
        return amp * 0.5 * float(np.sum(np.sin(2 * np.pi * t / periods[k] + phases[k])))

    dt = 1.0 / fps
    x, z = start_pose.offset_m, start_pose.forward_m
    out = []
    for f in range(int(n_frames)):
        t = f * dt
        yaw = start_pose.yaw_deg + sway(0, t, sway_yaw_deg)
        pose = start_pose.replace(yaw_deg=yaw, offset_m=x + sway(1, t, sway_offset_m), forward_m=z,
                                  roll_deg=start_pose.roll_deg + sway(2, t, sway_roll_deg),
                                  pitch_deg=start_pose.pitch_deg + sway(3, t, sway_pitch_deg))
        out.append(FramePose(f, t, pose))
        x += speed_mps * dt * np.sin(np.radians(yaw))
        z += speed_mps * dt * np.cos(np.radians(yaw))
    return out


def render_sequence(rig, scene: Scene, *, speed_mps: float = 1.0, fps: float = 5.0, n_frames: int = 10,
                    start_pose: CameraPose = CameraPose(), seed: int = 0, sway: bool = True,
                    progress=None, **render_kw) -> RenderedSequence:
    """Render ``n_frames`` pairs of the rig driving down the alley of ``scene``.

    Each frame has its own truth (in that frame's ground frame G) and independent sensor
    noise (seed ``seed + frame``). ``render_kw`` go to :func:`render_pair` (light,
    supersample, noise, blur, jpeg_quality). ``progress(i, n)`` is called after each frame.
    """
    kw = {} if sway else dict(sway_yaw_deg=0.0, sway_offset_m=0.0, sway_roll_deg=0.0, sway_pitch_deg=0.0)
    poses = sequence_poses(start_pose, speed_mps=speed_mps, fps=fps, n_frames=n_frames, seed=seed, **kw)
    pairs: list[RenderedPair] = []
    for fp in poses:
        pairs.append(render_pair(rig, scene, fp.pose, seed=int(seed) + fp.frame, **render_kw))
        if progress is not None:
            progress(fp.frame + 1, len(poses))
    return RenderedSequence(pairs, poses)


# -- drives for the map (issue 15): steps in metres, sway in metres/degrees, the true map ----------
@dataclass(frozen=True)
class TreeTruth:
    """One true tree in the map frame M (the ground frame G of the drive's first pair):
    ``x_m, z_m`` the trunk axis on the ground, ``diameter_m`` the trunk's diameter."""

    tree_id: int
    row: str
    x_m: float
    z_m: float
    diameter_m: float


@dataclass(frozen=True)
class PoseTruth:
    """The true pose of one pair in M: the left camera's foot point ``x_m, z_m`` and
    ``heading_deg`` relative to the first pair's (> 0 turned right)."""

    frame: int
    x_m: float
    z_m: float
    heading_deg: float


#: The two drives of issue 15's "Done when" (mount heights/angles of the left camera, light).
DRIVES = {
    "level": dict(height_m=1.0, pitch_deg=0.0, roll_deg=0.0, light="moderate"),
    "pitched-low-light": dict(height_m=1.2, pitch_deg=4.0, roll_deg=1.5, light="low"),
}


def drive_poses(start_pose: CameraPose, *, n_pairs: int, step_m: tuple[float, float] = (0.30, 0.35),
                sway_offset_m: float = 0.12, sway_yaw_deg: float = 3.0, period_m: tuple[float, float] = (4.0, 12.0),
                fps: float = 5.0, seed: int = 0) -> list[FramePose]:
    """Poses of a rig driving down the alley, one pair every ``step_m`` (uniform in the range,
    seeded) metres along the rows, swaying across the alley by at most ``sway_offset_m`` and in
    yaw by at most ``sway_yaw_deg`` (each a sum of two sinusoids of the distance driven, periods
    in ``period_m``, random phases). Height, pitch and roll stay those of ``start_pose`` (the
    mount is rigid). ``time_s`` is ``frame / fps``."""
    if isinstance(n_pairs, bool) or not float(n_pairs).is_integer() or not 1 <= int(n_pairs) <= 100000:
        raise ValidationError(f"must be a positive integer, got {n_pairs!r}", field="n_pairs")
    lo, hi = (float(v) for v in step_m)
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo <= hi <= 20.0):
        raise ValidationError(f"must be 0 <= MIN <= MAX <= 20, got {step_m!r}", field="step_m")
    for name, v, vmax in (("sway_offset_m", sway_offset_m, 5.0), ("sway_yaw_deg", sway_yaw_deg, 30.0),
                          ("fps", fps, 240.0)):
        if not (np.isfinite(v) and 0.0 <= v <= vmax):
            raise ValidationError(f"must be in [0, {vmax:g}], got {v!r}", field=name)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD21E]))
    periods = rng.uniform(*period_m, (2, 2))
    phases = rng.uniform(0, 2 * np.pi, (2, 2))
    steps = rng.uniform(lo, hi, int(n_pairs))

    def sway(k, s, amp):
        return amp * 0.5 * float(np.sum(np.sin(2 * np.pi * s / periods[k] + phases[k])))

    out, s = [], 0.0
    for f in range(int(n_pairs)):
        pose = start_pose.replace(yaw_deg=start_pose.yaw_deg + sway(0, s, sway_yaw_deg),
                                  offset_m=start_pose.offset_m + sway(1, s, sway_offset_m),
                                  forward_m=start_pose.forward_m + s)
        out.append(FramePose(f, f / fps if fps > 0 else 0.0, pose))
        s += float(steps[f])
    return out


def render_drive(rig, scene: Scene, poses, *, seed: int = 0, progress=None, **render_kw) -> RenderedSequence:
    """Render one pair per pose of :func:`drive_poses` (sensor noise seeded ``seed + frame``)."""
    pairs: list[RenderedPair] = []
    for fp in poses:
        pairs.append(render_pair(rig, scene, fp.pose, seed=int(seed) + fp.frame, **render_kw))
        if progress is not None:
            progress(fp.frame + 1, len(poses))
    return RenderedSequence(pairs, poses)


def _T_map_alley(first: CameraPose) -> np.ndarray:
    from ..frames import invert_T

    return invert_T(first.T_alley_G())


def true_map(scene: Scene, first: CameraPose) -> tuple[TreeTruth, ...]:
    """Every trunk of ``scene`` in the map frame M = the ground frame G of ``first``."""
    from ..frames import transform_points

    if not scene.trunks:
        return ()
    p_A = np.array([[t.x_m, 0.0, t.z_m] for t in scene.trunks])
    p_M = transform_points(_T_map_alley(first), p_A)
    return tuple(TreeTruth(int(t.id), t.row, float(p[0]), float(p[2]), 2.0 * float(t.radius_m))
                 for t, p in zip(scene.trunks, p_M))


def true_trajectory(poses) -> tuple[PoseTruth, ...]:
    """The foot point and heading of each :class:`FramePose` in M (the first pose's G)."""
    if not poses:
        return ()
    T_M_A = _T_map_alley(poses[0].pose)
    out = []
    for fp in poses:
        T = T_M_A @ fp.pose.T_alley_G()
        out.append(PoseTruth(int(fp.frame), float(T[0, 3]), float(T[2, 3]),
                             float(fp.pose.yaw_deg - poses[0].pose.yaw_deg)))
    return tuple(out)


# -- scoring a map against a simulated drive (issue 15's "Done when" figures) ----------------
@dataclass(frozen=True)
class DriveScore:
    """How a map compares with its simulated drive's truth.

    - ``n_target``: true trees boxed in ≥ 2 pairs within ``max_distance_m``; ``recall``: the
      share of them with an ``ok`` map tree within ``match_m`` of the true axis (one-to-one);
      ``rms_m``: RMS position error of those matches; ``z_rms``: RMS of error/σ over both axes.
    - ``duplicates``: true trees with more than one ``ok`` map tree within ``match_m``;
      ``false_trees``: ``ok`` map trees with no true tree within max(``match_m``, 3σ).
    - ``end_error_rel``: end-of-drive position error / distance driven; ``end_heading_err_deg``.
    - ``rows_true`` / ``rows_map``: per row, the true trees with ≥ 2 usable fixes, and the
      ``ok`` map trees.
    """

    n_target: int
    recall: float
    rms_m: float
    z_rms: float
    duplicates: int
    false_trees: int
    n_ok: int
    false_rate: float
    end_error_rel: float
    end_heading_err_deg: float
    distance_m: float
    rows_true: dict
    rows_map: dict


def score_drive(trees, trajectory, truth, traj_truth, seen, *, max_distance_m: float = 9.0,
                match_m: float = 0.25) -> DriveScore:
    """Score a map (MapTree / MapPose values) against the truth of :func:`true_map` and
    :func:`true_trajectory`. ``seen``: per pair, ``(tree_id, distance_m, usable)`` of every boxed
    trunk (``usable``: locate gave an ``ok``, untruncated fix)."""
    from scipy.optimize import linear_sum_assignment

    T = np.array([[t.x_m, t.z_m] for t in truth]).reshape(-1, 2)
    row_of = {t.tree_id: t.row for t in truth}
    index = {t.tree_id: k for k, t in enumerate(truth)}
    near, usable = {}, {}
    for pl in seen:
        for tid, dist, use in pl:
            if dist <= max_distance_m:
                near[tid] = near.get(tid, 0) + 1
            if use:
                usable[tid] = usable.get(tid, 0) + 1
    target = [index[t] for t, c in near.items() if c >= 2]
    ok = [t for t in trees if t.status == "ok"]
    M = np.array([[t.x_m, t.z_m] for t in ok]).reshape(-1, 2)
    S = np.array([[t.sigma_x_m, t.sigma_z_m] for t in ok]).reshape(-1, 2)
    D = np.linalg.norm(M[:, None] - T[None], axis=2) if len(M) else np.zeros((0, len(T)))
    C = np.where(D < match_m, D, 1e6)
    r, c = linear_sum_assignment(C) if len(M) else (np.zeros(0, int), np.zeros(0, int))
    keep = C[r, c] < 1e6
    match = dict(zip(c[keep].tolist(), r[keep].tolist()))
    hit = [k for k in target if k in match]
    err = np.array([M[match[k]] - T[k] for k in hit]).reshape(-1, 2)
    z = np.array([(M[match[k]] - T[k]) / S[match[k]] for k in hit]).reshape(-1, 2)
    dup = int(np.sum((D < match_m).sum(axis=0) > 1)) if len(M) else 0
    false = int(sum(1 for m in range(len(M)) if not np.any(D[m] < max(match_m, 3 * float(S[m].max())))))
    steps = [np.hypot(b.x_m - a.x_m, b.z_m - a.z_m) for a, b in zip(traj_truth[:-1], traj_truth[1:])]
    dist = float(np.sum(steps))
    end, tt = trajectory[-1], traj_truth[-1]
    rows_true, rows_map = {}, {}
    for tid, cnt in usable.items():
        if cnt >= 2:
            rows_true[row_of[tid]] = rows_true.get(row_of[tid], 0) + 1
    for t in ok:
        rows_map[t.row] = rows_map.get(t.row, 0) + 1
    nan = float("nan")
    return DriveScore(n_target=len(target), recall=len(hit) / len(target) if target else nan,
                      rms_m=float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))) if len(err) else nan,
                      z_rms=float(np.sqrt(np.mean(z ** 2))) if len(z) else nan, duplicates=dup,
                      false_trees=false, n_ok=len(ok), false_rate=false / len(ok) if ok else nan,
                      end_error_rel=float(np.hypot(end.x_m - tt.x_m, end.z_m - tt.z_m)) / dist if dist > 0 else nan,
                      end_heading_err_deg=abs(float(end.heading_deg) - float(tt.heading_deg)), distance_m=dist,
                      rows_true=rows_true, rows_map=rows_map)
