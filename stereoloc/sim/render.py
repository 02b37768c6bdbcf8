"""The renderer: ray casting (:mod:`.raycast`) with shading (:mod:`.shading`), then the sensor
(:mod:`.sensor`).

:func:`trace` casts every sample ray of a camera into the scene and, given a shading context,
shades the hits; :func:`expose` turns the linear radiance into the 8-bit image. The names of the
three stage modules are re-exported here, so ``from stereoloc.sim import render as rd`` keeps
working for the scene builders (orchard, calibration views).
"""
from __future__ import annotations

from functools import partial

import numpy as np

from . import raycast
from .raycast import (BAND_RAYS, BLOCK_COLS, GEOM_CYL, GEOM_ELL, GEOM_RECT, GEOM_TRUNK, GROUND,  # noqa: F401
                      MAT_BARK, MAT_BOARD, MAT_LEAF, MAT_STONE, MAT_WALL, MAT_WEED, MAT_WOOD, NEAR_M, Prims,
                      TraceStats, _grid_bounds, _hit_prim, _normalised_cached, normalised_grid, pixel_grid)
from .sensor import SENSOR_LEFT, SENSOR_RIGHT, SensorModel, downsample, expose  # noqa: F401
from .shading import LIGHTS, LightPreset, shade, shading_context, sun_direction  # noqa: F401

__all__ = ["LightPreset", "LIGHTS", "SensorModel", "SENSOR_LEFT", "SENSOR_RIGHT", "Prims",
           "trace", "expose", "downsample", "pixel_grid", "normalised_grid", "shading_context"]


def trace(cam, T_alley_cam: np.ndarray, prims: Prims, *, ss: int = 1, shade: dict | None = None,
          ground: bool = True, track: dict | None = None):
    """Cast every sample ray of ``cam`` into the scene (:func:`stereoloc.sim.raycast.trace`),
    shading the hits with the context ``shade`` (:func:`shading_context`) when given.

    Returns ``(radiance or None, depth, obj, stats)`` as :func:`stereoloc.sim.raycast.trace`.
    """
    shader = None if shade is None else partial(_shade_band, shade, prims, cam, ss)
    return raycast.trace(cam, T_alley_cam, prims, ss=ss, shader=shader, ground=ground, track=track)


def _shade_band(ctx, prims, cam, ss, o, dx, dy, dz, tb, ob):
    return shade(ctx, prims, o, dx, dy, dz, tb, ob, cam, ss)
