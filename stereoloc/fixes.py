"""The value ``locate`` produces: :class:`TrunkFix`, one located trunk, with its statuses.

Readers and writers of locate's output (stereoloc/io/trunks.py), the evaluation and navigation
stages depend on this module only, not on the localisation stage that fills it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

__all__ = ["TrunkFix", "FIELDS", "STATUSES"]

#: a fix's ``status``: ``ok``, or why it has no usable position
STATUSES = ("ok", "no_depth", "out_of_range", "bad_box")


@dataclass(frozen=True)
class TrunkFix:
    """One located trunk: one row of ``locate``'s output (docs/locating.md).

    ``u_px, v_px``: bottom-midpoint in the ORIGINAL left image; ``disparity_px``: the contact's
    rectified disparity (``Z = f B / (d + doffs)``); ``X_m, Y_m, Z_m``: the front contact point
    in the left camera frame; ``x_m, z_m``: the same point in the ground frame G and
    ``distance_m = sqrt(x^2 + z^2)``; ``sigma_*``: one standard deviation; ``diameter_m`` from
    the box width; ``axis_x_m, axis_z_m``: the trunk's axis in G. ``status`` is one of
    :data:`STATUSES`; ``flags`` holds warnings separated by ``;`` (``truncated``, ...).
    NaN where unknown.

    ``band_offset_m`` is not a column of the output (not in :data:`FIELDS`): it travels with the
    value in the process (``stereoloc map``), for the map's σ. It is how much farther (m) the
    contact would be at the disparity most of the band's columns see
    (:attr:`stereoloc.disparity.TrunkMatch.column_offset_px`) than at the band's fit; NaN when
    the disparity is not the trunk-patch matcher's (SGBM methods, ``ground_ray`` fixes).
    """

    image: str
    det_id: int
    u_px: float
    v_px: float
    score: float
    disparity_px: float
    X_m: float
    Y_m: float
    Z_m: float
    x_m: float
    z_m: float
    distance_m: float
    sigma_x_m: float
    sigma_z_m: float
    sigma_distance_m: float
    diameter_m: float
    axis_x_m: float
    axis_z_m: float
    status: str
    flags: str = ""
    band_offset_m: float = field(default=math.nan, metadata={"column": False})

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def flag_set(self) -> frozenset[str]:
        return frozenset(f for f in self.flags.split(";") if f)


#: the output columns, in order (locate's CSV contract)
FIELDS = tuple(f.name for f in fields(TrunkFix) if f.metadata.get("column", True))
