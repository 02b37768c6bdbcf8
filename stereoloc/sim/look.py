"""Looks: what real orchard data varies in, drawn from a seed and applied to a render.

A :class:`Look` is a frozen value: texture families and scales (bark, soil, grass, leaves),
trunk shape (taper, lean, elliptic section, bark relief, moss), canopy and weed density, light
(sun height and direction, overcast, backlight), the sensors (defocus and motion blur, noise,
JPEG, vignetting, gain mismatch between the cameras) and the lens (distortion strength).
``Look()`` is the simulator's own, original look: renders with it are byte-identical to
renders made before looks existed. :func:`sample_look` draws a random one::

    rng = np.random.default_rng(7)
    look = sample_look(rng)
    scene = orchard_scene(look.orchard_params(OrchardParams()), seed=3, look=look)
    pair = render_pair(rig, scene, pose, look=look)

The truth stays exact whatever the look: tapered, leaning and elliptic trunks are exact
quadrics, and the front ground-contact point is computed on their true section at the ground
(docs/conventions.md); bark relief is a normal perturbation, so the silhouette does not move.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError
from .sensor import SENSOR_LEFT, SENSOR_RIGHT, SensorModel
from .shading import LightPreset

__all__ = ["Look", "DEFAULT_LOOK", "sample_look", "look_from_name"]


@dataclass(frozen=True)
class Look:
    """One look of the simulated world (defaults: the original look).

    Textures: ``bark_scale`` (pattern size multiplier), ``bark_stretch`` (furrow elongation
    along the trunk, 1 = none), ``bark_contrast`` (plates vs furrows), ``bark_colour`` (RGB
    multiplier), ``lichen`` (share of lichen mixed in), ``moss`` (0 = none .. 0.5 = heavy),
    ``ground_scale``, ``grass_cover`` (shift of the grass cover, -0.5 = bare .. +0.5 = grassy),
    ``soil_colour``, ``grass_colour``, ``leaf_scale``.
    Trunks: ``taper_per_m`` (min, max) share of the base radius lost per metre of height,
    ``lean_deg`` largest lean from vertical, ``ellipticity`` (min, max) minor / major semi-axis,
    ``bark_roughness`` normal tilt of the bark relief, rad.
    Density: ``canopy_scale`` (canopy size), ``weed_scale`` (weeds and stones per metre),
    ``base_weed_fraction`` (None = the orchard's).
    Light: ``sun_elevation_deg`` (None = the light preset's), ``sun_azimuth_deg`` (None = the
    scene's; about 0 puts the sun ahead of the camera, i.e. backlight), ``overcast`` (0 clear
    .. 1 fully overcast: the sun's share moves to the sky), ``exposure_scale``.
    Sensors: ``defocus_px`` (Gaussian sigma), ``motion_px`` / ``motion_angle_deg`` (line blur),
    ``noise_scale``, ``jpeg_quality`` (None = lossless), ``vignetting`` (left, right),
    ``gain_right`` and ``offset_right`` (the right camera's gain and black offset; the left's is
    1, 0), ``white_balance_right``.
    Lens: ``distortion_scale`` multiplies the rig's distortion coefficients (the rendered
    pair's ``rig`` is the rig used, so the truth stays exact).
    """

    name: str = "default"
    bark_scale: float = 1.0
    bark_stretch: float = 5.0
    bark_contrast: float = 1.0
    bark_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    lichen: float = 0.35
    moss: float = 0.0
    ground_scale: float = 1.0
    grass_cover: float = 0.0
    soil_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    grass_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    leaf_scale: float = 1.0
    taper_per_m: tuple[float, float] = (0.0, 0.0)
    lean_deg: float = 0.0
    ellipticity: tuple[float, float] = (1.0, 1.0)
    bark_roughness: float = 0.0
    canopy_scale: float = 1.0
    weed_scale: float = 1.0
    base_weed_fraction: float | None = None
    sun_elevation_deg: float | None = None
    sun_azimuth_deg: float | None = None
    overcast: float = 0.0
    exposure_scale: float = 1.0
    defocus_px: float = 0.0
    motion_px: float = 0.0
    motion_angle_deg: float = 0.0
    noise_scale: float = 1.0
    jpeg_quality: int | None = None
    vignetting: tuple[float, float] = (0.25, 0.32)
    gain_right: float = 1.06
    offset_right: float = 0.012
    white_balance_right: tuple[float, float, float] = (0.97, 1.0, 1.04)
    distortion_scale: float = 1.0

    def __post_init__(self):
        def rng_(name, lo, hi):
            a, b = (float(v) for v in getattr(self, name))
            if not lo <= a <= b <= hi:
                raise ValidationError(f"must satisfy {lo:g} <= min <= max <= {hi:g}, got {(a, b)}",
                                      field=f"look.{name}")
            object.__setattr__(self, name, (a, b))

        def num(name, lo, hi):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and lo <= v <= hi):
                raise ValidationError(f"must be in [{lo:g}, {hi:g}], got {v!r}", field=f"look.{name}")
            object.__setattr__(self, name, v)

        for name, lo, hi in (("bark_scale", 0.2, 5.0), ("bark_stretch", 1.0, 20.0), ("bark_contrast", 0.2, 3.0),
                             ("lichen", 0.0, 1.0), ("moss", 0.0, 0.6), ("ground_scale", 0.2, 5.0),
                             ("grass_cover", -1.0, 1.0), ("leaf_scale", 0.2, 5.0), ("lean_deg", 0.0, 20.0),
                             ("bark_roughness", 0.0, 1.0), ("canopy_scale", 0.1, 3.0), ("weed_scale", 0.0, 10.0),
                             ("overcast", 0.0, 1.0), ("exposure_scale", 0.2, 5.0), ("defocus_px", 0.0, 10.0),
                             ("motion_px", 0.0, 30.0), ("motion_angle_deg", -180.0, 180.0),
                             ("noise_scale", 0.0, 10.0), ("gain_right", 0.5, 2.0), ("offset_right", -0.1, 0.1),
                             ("distortion_scale", 0.0, 2.0)):
            num(name, lo, hi)
        rng_("taper_per_m", 0.0, 0.6)
        rng_("ellipticity", 0.3, 1.0)
        vig = tuple(float(v) for v in self.vignetting)
        if len(vig) != 2 or not all(0.0 <= v <= 0.9 for v in vig):
            raise ValidationError(f"must be (left, right) in [0, 0.9], got {self.vignetting}", field="look.vignetting")
        object.__setattr__(self, "vignetting", vig)
        for name in ("bark_colour", "soil_colour", "grass_colour", "white_balance_right"):
            v = tuple(float(c) for c in getattr(self, name))
            if len(v) != 3 or not all(0.2 <= c <= 3.0 for c in v):
                raise ValidationError(f"must be 3 multipliers in [0.2, 3], got {v}", field=f"look.{name}")
            object.__setattr__(self, name, v)
        if self.sun_elevation_deg is not None:
            num("sun_elevation_deg", 3.0, 90.0)
        if self.sun_azimuth_deg is not None:
            num("sun_azimuth_deg", -180.0, 180.0)
        if self.base_weed_fraction is not None:
            num("base_weed_fraction", 0.0, 1.0)
        if self.jpeg_quality is not None:
            q = self.jpeg_quality
            if isinstance(q, bool) or not float(q).is_integer() or not 1 <= int(q) <= 100:
                raise ValidationError(f"must be an integer in [1, 100], got {q!r}", field="look.jpeg_quality")
            object.__setattr__(self, "jpeg_quality", int(q))

    # -- what the look changes -----------------------------------------------------------------
    @property
    def is_default(self) -> bool:
        return dataclasses.replace(self, name="default") == DEFAULT_LOOK

    @property
    def shaped_trunks(self) -> bool:
        """Whether trunks are drawn with taper, lean or an elliptic section."""
        return self.taper_per_m != (0.0, 0.0) or self.lean_deg > 0 or self.ellipticity != (1.0, 1.0)

    @property
    def texture_style(self):
        """The style handed to the textures and the shading (None for the original textures)."""
        fields = ("bark_scale", "bark_stretch", "bark_contrast", "bark_colour", "lichen", "moss", "ground_scale",
                  "grass_cover", "soil_colour", "grass_colour", "leaf_scale", "bark_roughness")
        if all(getattr(self, f) == getattr(DEFAULT_LOOK, f) for f in fields):
            return None
        return self

    def orchard_params(self, params):
        """``params`` (OrchardParams) with this look's canopy size and clutter density."""
        if self.canopy_scale == 1.0 and self.weed_scale == 1.0 and self.base_weed_fraction is None:
            return params
        ch = dict(canopy_radius_m=tuple(v * self.canopy_scale for v in params.canopy_radius_m),
                  canopy_depth_m=tuple(v * self.canopy_scale for v in params.canopy_depth_m),
                  weeds_per_m=params.weeds_per_m * self.weed_scale,
                  stones_per_m=params.stones_per_m * self.weed_scale)
        if self.base_weed_fraction is not None:
            ch["base_weed_fraction"] = self.base_weed_fraction
        return params.replace(**ch)

    def light_preset(self, base: LightPreset) -> LightPreset:
        """``base`` with this look's sun height, overcast sky and exposure."""
        if self.sun_elevation_deg is None and self.overcast == 0.0 and self.exposure_scale == 1.0:
            return base
        k = self.overcast
        sun = base.sun_irradiance * (1.0 - 0.85 * k)
        # an overcast sky gives back about half of the sun's light as diffuse light
        amb = base.ambient + 0.5 * (base.sun_irradiance - sun)
        sky = base.sky_radiance * (1.0 + 0.8 * k)
        elev = base.sun_elevation_deg if self.sun_elevation_deg is None else self.sun_elevation_deg
        return dataclasses.replace(base, name=f"{base.name}+{self.name}", sun_elevation_deg=float(elev),
                                   sun_irradiance=float(sun), ambient=float(amb), sky_radiance=float(sky),
                                   exposure=float(base.exposure * self.exposure_scale))

    def sensors(self) -> tuple[SensorModel, SensorModel]:
        """Left and right sensor models."""
        if (self.vignetting, self.gain_right, self.offset_right, self.white_balance_right) == \
                (DEFAULT_LOOK.vignetting, DEFAULT_LOOK.gain_right, DEFAULT_LOOK.offset_right,
                 DEFAULT_LOOK.white_balance_right):
            return SENSOR_LEFT, SENSOR_RIGHT
        return (SensorModel(1.0, 0.0, (1.0, 1.0, 1.0), self.vignetting[0]),
                SensorModel(self.gain_right, self.offset_right, self.white_balance_right, self.vignetting[1]))

    def lens_rig(self, rig):
        """``rig`` with its distortion coefficients scaled by ``distortion_scale``."""
        if self.distortion_scale == 1.0:
            return rig
        cams = [c.replace(dist=np.asarray(c.dist, float) * self.distortion_scale) for c in (rig.left, rig.right)]
        return rig.replace(left=cams[0], right=cams[1])

    def replace(self, **changes) -> "Look":
        return dataclasses.replace(self, **changes)


DEFAULT_LOOK = Look()


def sample_look(rng: np.random.Generator, *, name: str | None = None) -> Look:
    """A random look across the range real orchard data covers (see :class:`Look`).

    ``rng`` is used in a fixed order, so the same generator state gives the same look.
    """
    u = rng.uniform

    def colour(spread):
        g = u(1 - spread, 1 + spread)
        return tuple(float(g * c) for c in u(1 - spread / 2, 1 + spread / 2, 3))

    family = int(rng.integers(0, 4))        # bark: furrowed (pear), smooth (cherry), plated (apple), flaky
    bark_scale, stretch, contrast = [(1.0, 5.0, 1.0), (0.6, 1.5, 0.45), (1.6, 2.5, 1.3), (0.8, 1.2, 1.6)][family]
    taper_hi = float(u(0.0, 0.25))
    e_lo = float(u(0.7, 1.0))
    backlight = u() < 0.2
    overcast = float(u(0.6, 1.0)) if u() < 0.3 else 0.0
    motion = float(u(0.0, 3.0)) if u() < 0.4 else 0.0
    jpeg = int(rng.integers(55, 96)) if u() < 0.5 else None
    return Look(
        name=name or f"random-{family}",
        bark_scale=float(bark_scale * u(0.7, 1.4)), bark_stretch=float(stretch * u(0.8, 1.25)),
        bark_contrast=float(contrast * u(0.8, 1.2)), bark_colour=colour(0.35), lichen=float(u(0.0, 0.6)),
        moss=float(u(0.0, 0.45)) if u() < 0.5 else 0.0,
        ground_scale=float(u(0.6, 1.7)), grass_cover=float(u(-0.4, 0.4)), soil_colour=colour(0.3),
        grass_colour=colour(0.3), leaf_scale=float(u(0.6, 1.6)),
        taper_per_m=(0.0, taper_hi), lean_deg=float(u(0.0, 6.0)), ellipticity=(e_lo, 1.0),
        bark_roughness=float(u(0.0, 0.5)),
        canopy_scale=float(u(0.7, 1.25)), weed_scale=float(u(0.3, 2.5)), base_weed_fraction=float(u(0.0, 0.5)),
        sun_elevation_deg=float(u(8.0, 70.0)),
        sun_azimuth_deg=float(u(-30.0, 30.0)) if backlight else None,
        overcast=overcast, exposure_scale=float(u(0.75, 1.3)),
        defocus_px=float(u(0.0, 1.2)), motion_px=motion, motion_angle_deg=float(u(-20.0, 20.0)),
        noise_scale=float(u(0.6, 2.5)), jpeg_quality=jpeg,
        vignetting=(float(u(0.05, 0.45)), float(u(0.05, 0.45))),
        gain_right=float(u(0.85, 1.15)), offset_right=float(u(-0.01, 0.03)),
        white_balance_right=colour(0.06), distortion_scale=float(u(0.6, 1.25)))


def look_from_name(name: str, seed: int) -> Look:
    """``"default"`` -> the original look; ``"random"`` -> :func:`sample_look` of ``seed``'s stream."""
    if name == "default":
        return DEFAULT_LOOK
    if name == "random":
        return sample_look(np.random.default_rng(np.random.SeedSequence([int(seed), 0x100C])), name=f"random-{seed}")
    raise ValidationError(f"must be 'default' or 'random', got {name!r}", field="look")
