"""Scene descriptions: the camera pose in the alley and procedurally generated orchards.

World frame: the alley frame A of docs/conventions.md (origin on the ground on the alley's
centre line, x right, y DOWN, z along the rows, metres). A point's height is ``-y``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError
from ..frames import T_alley_G, T_G_cam_from_mount
from ..rig import Mount

__all__ = ["CameraPose", "OrchardParams", "Trunk", "Ellipsoid", "Stake", "Scene", "orchard_scene",
           "parse_range"]


def _num(obj, name, lo=-np.inf, hi=np.inf, *, prefix=""):
    v = getattr(obj, name)
    try:
        v = float(v)
    except (TypeError, ValueError):
        raise ValidationError(f"must be a number, got {v!r}", field=f"{prefix}{name}") from None
    if not (np.isfinite(v) and lo <= v <= hi):
        raise ValidationError(f"must be in [{lo:g}, {hi:g}], got {v!r}", field=f"{prefix}{name}")
    object.__setattr__(obj, name, v)
    return v


def _range(obj, name, lo, hi, *, prefix=""):
    v = getattr(obj, name)
    try:
        a, b = (float(x) for x in v)
    except (TypeError, ValueError):
        raise ValidationError(f"must be a (min, max) pair, got {v!r}", field=f"{prefix}{name}") from None
    if not (np.isfinite(a) and np.isfinite(b) and lo <= a <= b <= hi):
        raise ValidationError(f"must satisfy {lo:g} <= min <= max <= {hi:g}, got {v!r}",
                              field=f"{prefix}{name}")
    object.__setattr__(obj, name, (a, b))
    return a, b


def parse_range(text: str, *, field: str) -> tuple[float, float]:
    """``"MIN:MAX"`` (or a single number) -> ``(min, max)``, for the CLI."""
    parts = str(text).split(":")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ValidationError(f"expected MIN:MAX such as 1.4:1.8, got {text!r}", field=field) from None
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2 or vals[0] > vals[1]:
        raise ValidationError(f"expected MIN:MAX with MIN <= MAX, got {text!r}", field=field)
    return (vals[0], vals[1])


@dataclass(frozen=True)
class CameraPose:
    """The LEFT camera in the alley, with the signs of docs/conventions.md.

    ``height_m`` above the ground; ``pitch_deg`` > 0 looks down; ``roll_deg`` > 0 right side
    down; ``yaw_deg`` > 0 turned right of the rows; ``offset_m`` > 0 right of the alley's
    centre line; ``forward_m`` along the rows (alley z).
    """

    height_m: float = 1.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    offset_m: float = 0.0
    forward_m: float = 0.0

    def __post_init__(self):
        _num(self, "height_m", 0.05, 10.0, prefix="pose.")
        _num(self, "pitch_deg", -60.0, 60.0, prefix="pose.")
        _num(self, "roll_deg", -45.0, 45.0, prefix="pose.")
        _num(self, "yaw_deg", -90.0, 90.0, prefix="pose.")
        _num(self, "offset_m", -50.0, 50.0, prefix="pose.")
        _num(self, "forward_m", -1e4, 1e4, prefix="pose.")

    def mount(self) -> Mount:
        return Mount(self.height_m, self.pitch_deg, self.roll_deg)

    def T_G_cam(self) -> np.ndarray:
        """Left camera frame -> ground frame G (4, 4)."""
        return T_G_cam_from_mount(self.height_m, self.pitch_deg, self.roll_deg)

    def T_alley_G(self) -> np.ndarray:
        """Ground frame G -> alley frame A (4, 4)."""
        return T_alley_G(self.yaw_deg, self.offset_m, self.forward_m)

    def T_alley_cam(self) -> np.ndarray:
        """Left camera frame -> alley frame A (4, 4)."""
        return self.T_alley_G() @ self.T_G_cam()

    # Deprecated since 0.2.0 (the ground frame is ``G`` in names); removed in 0.3.0.
    def T_ground_cam(self) -> np.ndarray:
        """Deprecated alias of :meth:`T_G_cam`."""
        return self.T_G_cam()

    def T_alley_ground(self) -> np.ndarray:
        """Deprecated alias of :meth:`T_alley_G`."""
        return self.T_alley_G()

    def replace(self, **changes) -> "CameraPose":
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class OrchardParams:
    """Orchard layout. Defaults follow the seed's pear orchard (3.0 m rows, 1.4-1.8 m plants).

    Parameters
    ----------
    row_spacing_m : distance between the two row lines (rows at x = -/+ row_spacing_m / 2).
    plant_spacing_m : (min, max) distance between consecutive trees of a row.
    radius_m : (min, max) trunk radius at the base.
    trunk_height_m : (min, max) clear trunk height, ground to the canopy's underside.
    canopy : whether trees carry a canopy (an ellipsoid on the trunk).
    canopy_radius_m : (min, max) horizontal semi-axes of the canopy.
    canopy_depth_m : (min, max) vertical semi-axis of the canopy.
    weeds_per_m, stones_per_m : clutter per metre of alley length (over the whole width,
        between the rows as well as under the trees).
    stake_fraction : share of trees that have a thin wooden stake beside them.
    base_weed_fraction : share of trees with a few small weeds right at the trunk's base
        (they can hide the ground contact, as grass does in real orchards).
    missing_fraction : share of planting positions left empty (gaps in a row).
    n_trees_per_row : planting positions per row.
    row_start_m : alley z of the first planting position (rows run from there along +z).
    row_jitter_m : standard deviation of the trunks' lateral offset from the row line.
    """

    row_spacing_m: float = 3.0
    plant_spacing_m: tuple[float, float] = (1.4, 1.8)
    radius_m: tuple[float, float] = (0.05, 0.12)
    trunk_height_m: tuple[float, float] = (0.6, 1.0)
    canopy: bool = True
    canopy_radius_m: tuple[float, float] = (0.55, 0.9)
    canopy_depth_m: tuple[float, float] = (0.6, 1.0)
    weeds_per_m: float = 1.5
    stones_per_m: float = 0.6
    stake_fraction: float = 0.15
    base_weed_fraction: float = 0.25
    missing_fraction: float = 0.03
    n_trees_per_row: int = 30
    row_start_m: float = -4.0
    row_jitter_m: float = 0.04

    def __post_init__(self):
        p = "orchard."
        _num(self, "row_spacing_m", 0.5, 20.0, prefix=p)
        _range(self, "plant_spacing_m", 0.2, 20.0, prefix=p)
        _range(self, "radius_m", 0.005, 1.0, prefix=p)
        _range(self, "trunk_height_m", 0.05, 5.0, prefix=p)
        _range(self, "canopy_radius_m", 0.05, 5.0, prefix=p)
        _range(self, "canopy_depth_m", 0.05, 5.0, prefix=p)
        _num(self, "weeds_per_m", 0.0, 100.0, prefix=p)
        _num(self, "stones_per_m", 0.0, 100.0, prefix=p)
        _num(self, "stake_fraction", 0.0, 1.0, prefix=p)
        _num(self, "base_weed_fraction", 0.0, 1.0, prefix=p)
        _num(self, "missing_fraction", 0.0, 0.9, prefix=p)
        _num(self, "row_start_m", -1e4, 1e4, prefix=p)
        _num(self, "row_jitter_m", 0.0, 1.0, prefix=p)
        n = self.n_trees_per_row
        if isinstance(n, bool) or not float(n).is_integer() or not 1 <= int(n) <= 2000:
            raise ValidationError(f"must be an integer in [1, 2000], got {n!r}", field=p + "n_trees_per_row")
        object.__setattr__(self, "n_trees_per_row", int(n))
        object.__setattr__(self, "canopy", bool(self.canopy))
        if self.radius_m[1] * 2 >= self.plant_spacing_m[0]:
            raise ValidationError("trunks would overlap: 2 * max radius >= min plant spacing",
                                  field=p + "radius_m")

    def replace(self, **changes) -> "OrchardParams":
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class Trunk:
    """A trunk standing on the ground, alley frame: a vertical cylinder by default; with a
    look's trunk shapes it tapers, leans and has an elliptic section.

    ``radius_m`` is the semi-axis of the section at the ground along the direction
    ``section_angle_rad`` (in the alley's (x, z) plane, from +x towards +z); ``minor_radius_m``
    the other semi-axis (None: circular). The axis moves by ``lean_x, lean_z`` metres per metre
    of height; the section shrinks by ``taper_per_m`` of its base size per metre of height.
    """

    id: int
    row: str                 # "left" | "right"
    x_m: float               # axis position on the ground, alley frame
    z_m: float
    radius_m: float
    height_m: float          # clear trunk height (ground to the canopy's underside)
    top_m: float             # the cylinder's top (inside the canopy)
    tint: tuple[float, float, float]
    minor_radius_m: float | None = None
    section_angle_rad: float = 0.0
    lean_x: float = 0.0
    lean_z: float = 0.0
    taper_per_m: float = 0.0

    @property
    def is_cylinder(self) -> bool:
        return (self.minor_radius_m is None and self.lean_x == 0.0 and self.lean_z == 0.0
                and self.taper_per_m == 0.0)

    def axis_at(self, height_m: float) -> tuple[float, float]:
        """The axis's (x, z) in the alley frame at ``height_m`` above the ground."""
        return (self.x_m + self.lean_x * height_m, self.z_m + self.lean_z * height_m)

    def radius_towards(self, dir_x: float, dir_z: float) -> float:
        """Distance from the axis to the surface at the ground along the unit direction
        ``(dir_x, dir_z)`` (alley frame)."""
        if self.minor_radius_m is None:
            return self.radius_m
        c, s = np.cos(self.section_angle_rad), np.sin(self.section_angle_rad)
        l1, l2 = c * dir_x + s * dir_z, -s * dir_x + c * dir_z
        return float(1.0 / np.hypot(l1 / self.radius_m, l2 / self.minor_radius_m))


@dataclass(frozen=True)
class Stake:
    """A thin vertical wooden stake (finite cylinder), alley frame."""

    x_m: float
    z_m: float
    radius_m: float
    top_m: float
    tint: tuple[float, float, float]


@dataclass(frozen=True)
class Ellipsoid:
    """An axis-aligned ellipsoid: ``kind`` is ``canopy``, ``weed`` or ``stone``.

    ``center_m`` is in the alley frame (y down), ``semi_axes_m`` along x, y, z.
    """

    kind: str
    center_m: tuple[float, float, float]
    semi_axes_m: tuple[float, float, float]
    tint: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    """A generated orchard (frozen). Everything the renderer needs besides the camera."""

    params: OrchardParams
    seed: int
    trunks: tuple[Trunk, ...]
    canopies: tuple[Ellipsoid, ...]
    clutter: tuple[Ellipsoid, ...]
    stakes: tuple[Stake, ...]
    texture_seed: int
    sun_azimuth_deg: float   # sun direction about the down axis, 0 = along +z of the alley
    look: object = None      # the Look the scene was made with (None: the default look)

    @property
    def row_x_m(self) -> tuple[float, float]:
        h = self.params.row_spacing_m / 2.0
        return (-h, h)


def _tint(rng, spread):
    g = 1.0 + rng.uniform(-spread, spread)
    c = 1.0 + rng.uniform(-spread / 3, spread / 3, 3)
    return tuple(float(v) for v in g * c)


def orchard_scene(params: OrchardParams | None = None, *, seed: int, look=None) -> Scene:
    """Generate an orchard with two rows along the alley frame's z axis.

    Deterministic: the same ``params``, ``seed`` and ``look`` give the same scene. ``look``
    (:class:`stereoloc.sim.look.Look`) shapes the trunks (taper, lean, elliptic section) from
    a stream of its own, so the layout is the same as without it; its density changes apply
    through ``look.orchard_params(params)`` (pass those params).
    """
    params = params or OrchardParams()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0C4A]))
    trunks, canopies, stakes = [], [], []
    tid = 0
    for row, x_row in (("left", -params.row_spacing_m / 2), ("right", params.row_spacing_m / 2)):
        z = params.row_start_m + rng.uniform(0.0, params.plant_spacing_m[1])
        for _ in range(params.n_trees_per_row):
            gap = rng.uniform(*params.plant_spacing_m)
            missing = rng.uniform() < params.missing_fraction
            r = rng.uniform(*params.radius_m)
            h = rng.uniform(*params.trunk_height_m)
            x = x_row + float(np.clip(rng.normal(0.0, params.row_jitter_m), -0.25, 0.25))
            ca = rng.uniform(*params.canopy_radius_m, size=2)
            cd = rng.uniform(*params.canopy_depth_m)
            has_stake = rng.uniform() < params.stake_fraction
            stake_side = rng.choice([-1.0, 1.0])
            tint_t, tint_c = _tint(rng, 0.25), _tint(rng, 0.2)
            if not missing:
                top = h + cd if params.canopy else h
                trunks.append(Trunk(tid, row, float(x), float(z), float(r), float(h), float(top), tint_t))
                if params.canopy:
                    canopies.append(Ellipsoid("canopy", (float(x), float(-(h + cd)), float(z)),
                                              (float(ca[0]), float(cd), float(ca[1])), tint_c))
                if has_stake:
                    stakes.append(Stake(float(x), float(z + stake_side * (r + 0.06)), 0.018,
                                        float(rng.uniform(1.2, 1.8)), _tint(rng, 0.2)))
                tid += 1
            z += gap
    z0 = params.row_start_m
    z1 = max(t.z_m for t in trunks) + 2.0 if trunks else z0 + 10.0
    half_w = params.row_spacing_m / 2 + 1.2
    clutter = []
    for _ in range(rng.poisson(params.weeds_per_m * (z1 - z0))):
        sx, sz = rng.uniform(0.03, 0.12, 2)
        sy = rng.uniform(0.04, 0.22)
        cx, cz = rng.uniform(-half_w, half_w), rng.uniform(z0, z1)
        clutter.append(Ellipsoid("weed", (float(cx), float(-0.6 * sy), float(cz)),
                                 (float(sx), float(sy), float(sz)), _tint(rng, 0.3)))
    for _ in range(rng.poisson(params.stones_per_m * (z1 - z0))):
        sx, sz = rng.uniform(0.02, 0.12, 2)
        sy = rng.uniform(0.015, 0.06)
        cx, cz = rng.uniform(-half_w, half_w), rng.uniform(z0, z1)
        clutter.append(Ellipsoid("stone", (float(cx), float(0.3 * sy), float(cz)),
                                 (float(sx), float(sy), float(sz)), _tint(rng, 0.3)))
    # weeds at trunk bases come from their own stream, so adding them leaves the rest unchanged
    rng_b = np.random.default_rng(np.random.SeedSequence([int(seed), 0xBA5E]))
    for t in trunks:
        if rng_b.uniform() >= params.base_weed_fraction:
            continue
        for _ in range(int(rng_b.integers(1, 4))):
            a = rng_b.uniform(0, 2 * np.pi)
            rr = t.radius_m + rng_b.uniform(0.01, 0.12)
            sx, sz = rng_b.uniform(0.03, 0.08, 2)
            sy = rng_b.uniform(0.04, 0.15)
            clutter.append(Ellipsoid("weed", (float(t.x_m + rr * np.cos(a)), float(-0.6 * sy),
                                              float(t.z_m + rr * np.sin(a))),
                                     (float(sx), float(sy), float(sz)), _tint(rng_b, 0.3)))
    texture_seed = int(rng.integers(0, 2**31 - 1))
    sun_az = float(rng.uniform(-180.0, 180.0))
    if look is not None and look.shaped_trunks:
        trunks, canopies = _shape_trunks(trunks, canopies, params, look, seed)
    if look is not None and look.sun_azimuth_deg is not None:
        sun_az = float(look.sun_azimuth_deg)
    return Scene(params=params, seed=int(seed), trunks=tuple(trunks), canopies=tuple(canopies),
                 clutter=tuple(clutter), stakes=tuple(stakes), texture_seed=texture_seed,
                 sun_azimuth_deg=sun_az, look=look)


def _shape_trunks(trunks, canopies, params, look, seed):
    """Taper, lean and elliptic sections for every trunk (its own random stream); each canopy
    moves with its trunk's top."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7A9E]))
    out_t, out_c = [], []
    for i, t in enumerate(trunks):
        taper = float(rng.uniform(*look.taper_per_m))
        # never thinner than a third of the base at the top (keeps the cone's apex far above)
        taper = min(taper, 0.66 / max(t.top_m, 1e-6))
        lean = np.radians(rng.uniform(0.0, look.lean_deg))
        az = rng.uniform(0.0, 2 * np.pi)
        ell = float(rng.uniform(*look.ellipticity))
        ang = float(rng.uniform(0.0, np.pi))
        t2 = dataclasses.replace(t, minor_radius_m=None if ell == 1.0 else float(t.radius_m * ell),
                                 section_angle_rad=ang if ell != 1.0 else 0.0,
                                 lean_x=float(np.tan(lean) * np.cos(az)), lean_z=float(np.tan(lean) * np.sin(az)),
                                 taper_per_m=taper)
        out_t.append(t2)
        if params.canopy:
            c = canopies[i]
            h = -c.center_m[1]
            x, z = t2.axis_at(h)
            out_c.append(dataclasses.replace(c, center_m=(float(x), c.center_m[1], float(z))))
    return out_t, (out_c if params.canopy else list(canopies))
