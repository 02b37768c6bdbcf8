"""Driving sequences: the rig moving down the alley, one rendered pair per frame."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError
from .orchard import RenderedPair, render_pair
from .scenes import CameraPose, Scene

__all__ = ["FramePose", "RenderedSequence", "render_sequence", "sequence_poses", "DRIVES", "TreeTruth",
           "PoseTruth", "drive_poses", "render_drive", "true_map", "true_trajectory"]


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

    return invert_T(first.T_alley_ground())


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
        T = T_M_A @ fp.pose.T_alley_ground()
        out.append(PoseTruth(int(fp.frame), float(T[0, 3]), float(T[2, 3]),
                             float(fp.pose.yaw_deg - poses[0].pose.yaw_deg)))
    return tuple(out)
