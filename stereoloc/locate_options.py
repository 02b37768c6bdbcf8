"""The tuning options of :func:`stereoloc.localisation.locate_pair`: one frozen value, every field
validated when it is made (a wrong value is a one-line :class:`~stereoloc.errors.ValidationError`
naming the option)."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from .disparity import SgbmPreset
from .errors import ValidationError

__all__ = ["LocateOptions"]


@dataclass(frozen=True)
class LocateOptions:
    """Tuning of :func:`locate_pair` (defaults are the measured ones of docs/locating.md).

    Distances in metres, pixel quantities in px of the rectified left image.

    - ``min_distance_m, max_distance_m``: working range; estimates outside are ``out_of_range``
      (and set the disparity search range).
    - ``central_frac``: fraction of the box width used (centred), avoiding the silhouette edges.
    - ``band_frac``: fraction of the box height above the contact used; ``band_max_px`` caps it;
      ``match`` uses at most ``max_rows`` of those rows (evenly spaced) and the central
      ``max_cols`` columns, for speed;
      ``gap_px``: rows skipped just above the contact (where trunk and ground meet).
    - ``min_score``: lowest ZNCC accepted by ``match``; ``uniqueness``: required margin of the
      best peak over any peak 3+ px away; ``min_texture``: lowest grey-level standard
      deviation of a band worth matching; ``lr_check``: ``match`` matches back from the right
      image and rejects a disparity that does not come back (``lr_mismatch``), whenever the
      best ZNCC peak is less than ``lr_check_margin`` above the best one 3+ px away.
    - ``min_valid_frac`` / ``min_valid``: minimum share / count of valid SGBM pixels in a band.
    - ``box_sigma_px``: standard deviation of the box edges (exact boxes: pixel quantisation);
      ``sigma_d_floor_px``, ``sigma_d_scale``, ``sigma_surface_frac``: disparity precision model
      ``sigma_d^2 = (scale * spread)^2 + (frac * r * f B / Z^2)^2 + floor^2`` (spread: of the
      band's blocks; the middle term: the trunk-surface model, a fraction of the radius r in
      depth), calibrated on simulator scenes disjoint from the tests (docs/locating.md).
    - ``prior_factor``: ``match`` searches depths within this factor of where the contact
      pixel's ray meets the ground (mount or fitted plane); 1 or less searches the whole range.
    - ``column_check_px``: when > 0, ``match`` gives ``no_depth`` (``occluded``) when the left,
      centre and right thirds of the band disagree by more than this (0.75 px: lower values
      also remove good trunks with one dark, flat side; 0 turns the check off), or ``column_check_rel`` of
      ``d + doffs`` if larger (a stake in front of the trunk).
    - ``block_passes``: rounds of rejecting blocks of the band whose shift disagrees.
    - ``robust_passes``, ``robust_k``, ``robust_min_frac``: re-alignments of ``match`` without
      the pixels whose residual exceeds ``robust_k`` robust standard deviations (occluders),
      when at least ``robust_min_frac`` of the pixels are such outliers.
    - ``max_sigma_rel``: a contact whose measured disparity precision gives a relative depth
      precision ``sigma_d / (d + doffs)`` worse than this is ``no_depth`` (flag ``uncertain``):
      a failed estimate is a status, not a wrong number.
    - ``ground_check``, ``ground_sigma_m``, ``ground_check_min``: consistency of each trunk's
      measured contact disparity with the disparity where its contact pixel's ray meets the
      ground (G from the mount or the fitted plane). The difference the pair's trunks share (a
      pitch error of the mount or of the vehicle shifts every trunk's ground disparity alike) is
      removed when at least ``ground_check_min`` trunks were measured (with ``ground_model_min``
      or more, also a tilt across the image and a scale: roll and height errors), estimated
      from a consensus of the OTHER trunks (:func:`stereoloc.ground.ground_ray_check`); the part
      of a trunk's remaining difference ``r`` not explained by the ground ray's own uncertainty ``sigma_p`` (box bottom
      ``box_sigma_px``, ground height irregularity ``ground_sigma_m``) is taken as evidence of
      the measurement's error: ``sigma_d^2 = max(sigma_d^2, r^2 - sigma_p^2)``. A wrong peak
      (a stake, a look-alike neighbour, an ambiguous low-disparity match) then gets an honest
      sigma, and ``no_depth`` (``uncertain;ground_mismatch``) when that exceeds ``max_sigma_rel``.
      ``ground_check_chi`` > 0 inflates only disagreements beyond that many combined standard
      deviations (0: every unexplained disagreement counts). Fewer measured trunks, no ground
      frame, or ``naive``: no check. The shared error is a consensus of the pair's trunks
      (at least half of the others agree), each trunk judged against the others only.
    - ``ground_ray_fallback``: a trunk whose stereo disparity failed (``occluded``, ``weak``,
      ...) or is too uncertain takes the ground ray's estimate instead (where its contact
      pixel's ray meets the ground, corrected by the shared error the pair's other trunks
      agree on), when that is within ``max_sigma_rel`` (its sigma: box bottom
      ``box_sigma_px``, ``ground_sigma_m``, the shared error's uncertainty); flag
      ``ground_ray`` beside the stereo failure's. A narrow far trunk on a small rig then gets a
      depth with an honest sigma. It trusts the box's bottom edge as far as ``box_sigma_px``
      says, and needs a consensus of measured trunks in the pair.
    - ``preset``: SGBM preset for the SGBM methods and ``ground="auto"`` (default:
      :func:`~stereoloc.disparity.sgbm_preset` for the rig).
    """

    min_distance_m: float = 1.5
    max_distance_m: float = 40.0
    central_frac: float = 0.6
    band_frac: float = 0.6
    band_max_px: int = 120
    max_rows: int = 40
    max_cols: int = 16
    gap_px: float = 2.0
    min_score: float = 0.6
    uniqueness: float = 0.02
    min_texture: float = 1.0
    lr_check: bool = True
    lr_check_margin: float = 0.15
    min_valid_frac: float = 0.3
    min_valid: int = 8
    box_sigma_px: float = 0.5
    sigma_d_floor_px: float = 0.03
    sigma_d_scale: float = 0.5
    sigma_surface_frac: float = 0.2
    sigma_stat_scale: float = 2.0
    sigma_sgbm_floor_px: float = 0.1
    preset: SgbmPreset | None = None
    ground_step_px: int = 2
    prior_factor: float = 1.3
    max_sigma_rel: float = 0.03
    robust_passes: int = 2
    block_passes: int = 1
    column_check_px: float = 0.75
    column_check_rel: float = 0.03
    robust_k: float = 3.0
    robust_min_frac: float = 0.0
    ground_check: bool = True
    ground_sigma_m: float = 0.02
    ground_check_min: int = 3
    ground_model_min: int = 6
    ground_check_chi: float = 0.0
    ground_ray_fallback: bool = True

    def __post_init__(self):
        if not (_is_number(self.min_distance_m) and _is_number(self.max_distance_m)
                and 0 < self.min_distance_m < self.max_distance_m and math.isfinite(self.min_distance_m)):
            raise ValidationError(f"need 0 < min_distance_m < max_distance_m, got "
                                  f"{self.min_distance_m}, {self.max_distance_m}", field="min_distance_m")
        for name, (kind, ok, want) in _RULES.items():
            v = getattr(self, name)
            if not (_KINDS[kind](v) and ok(v)):
                raise ValidationError(f"must be {want}, got {v!r}", field=name)
        if self.preset is not None and not isinstance(self.preset, SgbmPreset):
            raise ValidationError(f"must be an SgbmPreset or None, got {self.preset!r}", field="preset")

    def replace(self, **changes) -> "LocateOptions":
        return replace(self, **changes)

    def for_detector(self, detector) -> "LocateOptions":
        """These options for the boxes of ``detector`` (an instance or its class): without the
        ground-ray fallback when the detector puts a box's bottom at its own depth estimate
        (``box_bottom_from_depth``: the stereo finder), since the fallback would return that
        estimate as a measured ``ok`` row."""
        if getattr(detector, "box_bottom_from_depth", False):
            return self.replace(ground_ray_fallback=False)
        return self


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


_KINDS = {"num": lambda v: _is_number(v) and math.isfinite(v),
          "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "bool": lambda v: isinstance(v, bool)}
_POS, _NONNEG = (lambda v: v > 0), (lambda v: v >= 0)
_FRAC = lambda v: 0 < v <= 1           # noqa: E731
_UNIT = lambda v: 0 <= v <= 1          # noqa: E731
_ANY = lambda v: True                  # noqa: E731
#: option -> (kind, check, what it must be); min/max distance are checked together
_RULES = {
    "central_frac": ("num", _FRAC, "in (0, 1]"), "band_frac": ("num", _FRAC, "in (0, 1]"),
    "band_max_px": ("int", _POS, "an integer >= 1"), "max_rows": ("int", _POS, "an integer >= 1"),
    "max_cols": ("int", _POS, "an integer >= 1"), "gap_px": ("num", _NONNEG, "a number >= 0"),
    "min_score": ("num", lambda v: -1 <= v <= 1, "in [-1, 1]"),
    "uniqueness": ("num", _NONNEG, "a number >= 0"), "min_texture": ("num", _NONNEG, "a number >= 0"),
    "lr_check": ("bool", _ANY, "True or False"), "lr_check_margin": ("num", _NONNEG, "a number >= 0"),
    "min_valid_frac": ("num", _UNIT, "in [0, 1]"), "min_valid": ("int", _NONNEG, "an integer >= 0"),
    **{name: ("num", _NONNEG, "a non-negative number") for name in (
        "box_sigma_px", "sigma_d_floor_px", "sigma_surface_frac", "sigma_stat_scale", "sigma_sgbm_floor_px")},
    "sigma_d_scale": ("num", _POS, "a positive number"),
    "ground_step_px": ("int", _POS, "an integer >= 1"),
    "prior_factor": ("num", _NONNEG, "a number >= 0 (1 or less: no prior)"),
    "max_sigma_rel": ("num", _POS, "a positive number"),
    "robust_passes": ("int", _NONNEG, "an integer >= 0"), "block_passes": ("int", _NONNEG, "an integer >= 0"),
    "column_check_px": ("num", _NONNEG, "a number >= 0 (0: no check)"),
    "column_check_rel": ("num", _NONNEG, "a number >= 0"),
    "robust_k": ("num", _POS, "a positive number"), "robust_min_frac": ("num", _UNIT, "in [0, 1]"),
    "ground_check": ("bool", _ANY, "True or False"), "ground_sigma_m": ("num", _NONNEG, "a number >= 0"),
    "ground_check_min": ("int", _NONNEG, "an integer >= 0"),
    "ground_model_min": ("int", lambda v: v >= 3, "an integer >= 3 (three parameters are fitted)"),
    "ground_check_chi": ("num", _NONNEG, "a number >= 0"),
    "ground_ray_fallback": ("bool", _ANY, "True or False"),
}
