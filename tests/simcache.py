"""Simulator renders shared by the test files, made once per test session.

Renders are cached with ``functools.lru_cache`` (so arguments must be hashable: pass ranges
as tuples). Other test files may APPEND helpers here.
"""
from __future__ import annotations

from functools import lru_cache

#: small image size for tests whose property does not depend on the resolution
SMALL = (320, 180)


@lru_cache(maxsize=None)
def rig(rig_name: str = "example", size: tuple | None = None):
    """A built-in rig, optionally scaled to ``size`` (W, H)."""
    from stereoloc.sim.rigs import rig_by_name

    r = rig_by_name(rig_name)
    return r.scaled(size) if size is not None else r


@lru_cache(maxsize=None)
def orchard_pair(rig_name: str = "example", seed: int = 0, size: tuple | None = SMALL, light: str = "moderate",
                 supersample: int = 1, noise: bool = True, scene_seed: int | None = None, **kw):
    """An orchard pair. ``kw`` takes CameraPose fields (height_m, pitch_deg, roll_deg, yaw_deg,
    offset_m, forward_m) and OrchardParams fields (row_spacing_m, plant_spacing_m, ...).
    ``scene_seed`` defaults to ``seed``; the sensor noise seed is ``seed``."""
    import dataclasses

    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_pair

    pose_keys = {f.name for f in dataclasses.fields(CameraPose)}
    pose = CameraPose(**{k: v for k, v in kw.items() if k in pose_keys})
    params = OrchardParams(**{k: v for k, v in kw.items() if k not in pose_keys})
    scene = orchard_scene(params, seed=seed if scene_seed is None else scene_seed)
    return render_pair(rig(rig_name, size), scene, pose, light=light, supersample=supersample,
                       noise=noise, seed=seed)


@lru_cache(maxsize=None)
def orchard_pair_full(rig_name: str = "example", seed: int = 0, **kw):
    """An orchard pair at the rig's full resolution."""
    return orchard_pair(rig_name, seed, None, **kw)


BOARDS = {
    # 9x6 inner corners = 10x7 squares: not 180-degree symmetric, so the corner order is unique
    "chess9x6": ("chessboard", 9, 6, 0.04, None, "5X5_100"),
    "charuco8x6": ("charuco", 8, 6, 0.04, 0.03, "5X5_100"),
}


def board(board_key: str):
    from stereoloc.board import Board

    kind, cols, rows, sq, mk, dic = BOARDS[board_key]
    return Board(kind, cols, rows, sq, mk, dic)


@lru_cache(maxsize=None)
def calib_views(rig_name: str = "example", board_key: str = "chess9x6", n: int = 4, seed: int = 0,
                partial: bool = False, size: tuple | None = (640, 360), supersample: int = 2,
                images: bool = True, noise: bool = True):
    """Rendered calibration views (a list; do not modify). ``size=None`` = full resolution."""
    from stereoloc.sim import calibration_views

    return calibration_views(rig(rig_name, size), board(board_key), n, seed=seed, partial=partial,
                             supersample=supersample, images=images, noise=noise)


@lru_cache(maxsize=None)
def sequence(rig_name: str = "example", seed: int = 0, n_frames: int = 3, size: tuple | None = SMALL,
             speed_mps: float = 1.5, fps: float = 5.0, sway: bool = True):
    """A short driving sequence (a RenderedSequence: list of pairs with ``.poses``)."""
    from stereoloc.sim import OrchardParams, orchard_scene, render_sequence

    scene = orchard_scene(OrchardParams(), seed=seed)
    return render_sequence(rig(rig_name, size), scene, speed_mps=speed_mps, fps=fps, n_frames=n_frames,
                           seed=seed, sway=sway)


# calibration tests: the seed paper's board (8 x 12 squares = 7 x 11 inner corners, 40 mm),
# symmetric under a 180-degree turn
BOARDS["seed7x11"] = ("chessboard", 7, 11, 0.04, None, "5X5_100")


def simd_platform() -> str:
    """What the renders' bits depend on besides the code: the numpy and OpenCV builds and whether
    numpy dispatches AVX-512 kernels (its transcendental functions differ in the last bits)."""
    import cv2
    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
    except ImportError:                                        # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as feats
    avx512 = bool(feats.get("AVX512F") or feats.get("X86_V4"))
    return f"numpy {np.__version__}, OpenCV {cv2.__version__}, {'AVX-512' if avx512 else 'no AVX-512'}"
