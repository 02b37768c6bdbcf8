"""Ground-truth files of an error report: where the trunks really are.

Two forms, chosen by the suffix (``.yaml``/``.yml`` or anything else = CSV).

CSV, one trunk per row; ``x_m, z_m`` (front ground-contact point in the orchard ground frame G)
and/or ``distance_m`` (a laser range) are needed, ``id``, ``group`` (shooting position),
``image`` (the left image taken there) and ``mount_height_m`` are optional, other columns
are ignored. ``# key: value`` lines before the header set ``distance_kind`` and
``mount_height_m`` for the whole file::

    # distance_kind: slant
    # mount_height_m: 1.05
    group,id,x_m,z_m,distance_m
    1,T1,-1.76,4.01,4.50

YAML (validated; unknown keys are errors)::

    schema_version: 1
    distance_kind: horizontal     # or slant (ranges from the left optical centre)
    mount_height_m: 1.05          # needed for slant ranges, per group if it changes
    groups:
      - group: "1"
        image: left_0001.png
        trunks:
          - {id: T1, x_m: -1.76, z_m: 4.01, distance_m: 4.38}
    trunks: []                    # or a flat list, each trunk with its own group/image

A slant range (what a rangefinder held at the camera's optical centre reads to the trunk's
front base) is converted to the horizontal distance from the camera's foot point,
``sqrt(slant^2 - h^2)``, with the mount height ``h``. A simulator ``truth.csv`` carries a
``labelled`` column; rows with ``labelled`` false are not part of the survey and are skipped.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any

from ..errors import FileFormatError, ValidationError
from .csvtable import normalize_id, parse_float, read_csv_table

__all__ = ["DISTANCE_KINDS", "TruthFile", "read_truth", "truth_from_records"]

DISTANCE_KINDS = ("horizontal", "slant")
#: A horizontal ``distance_m`` that differs from ``hypot(x_m, z_m)`` by more than this
#: fraction (and 5 cm) earns a note: likely a slant range labelled horizontal, or a typo.
DISTANCE_MISMATCH_FRACTION = 0.03
DISTANCE_MISMATCH_M = 0.05

_TOP_KEYS = {"schema_version", "distance_kind", "mount_height_m", "groups", "trunks", "note", "notes"}
_GROUP_KEYS = {"group", "image", "mount_height_m", "trunks", "note"}
_TRUNK_KEYS = {"id", "x_m", "z_m", "distance_m", "group", "image", "mount_height_m", "note"}
_TRUE = {"1", "true", "yes", "y", "t"}
_FALSE = {"0", "false", "no", "n", "f"}


@dataclass(frozen=True)
class TruthFile:
    """A read truth file: the trunks (``distance_m`` already horizontal), how the file gave its
    ranges, the mount height used for slant ranges (None when not needed), and ``notes``
    (plausibility warnings, one line each)."""

    path: str
    trunks: tuple
    distance_kind: str = "horizontal"
    mount_height_m: float | None = None
    notes: tuple[str, ...] = ()
    skipped: int = 0


def _text(v: Any) -> str | None:
    if v is None:
        return None
    s = str(v).strip()
    return s or None


def truth_from_records(records: list[dict], *, source: str, distance_kind: str = "horizontal",
                       mount_height_m: float | None = None, fallback_height_m: float | None = None
                       ) -> TruthFile:
    """Validate and convert truth records (dicts with ``id, x_m, z_m, distance_m, group, image,
    mount_height_m`` and ``_where``, the text naming the record in messages).

    Raises
    ------
    FileFormatError
        On a missing position/range, a half position (x without z), a value that is not a
        number, a duplicate id in a group, an unknown ``distance_kind``, a slant range without a
        mount height or shorter than it.
    """
    from ..evaluation import TruthTrunk, horizontal_from_slant

    if distance_kind not in DISTANCE_KINDS:
        raise FileFormatError(f"must be horizontal or slant, got {distance_kind!r}", source=source,
                              field="distance_kind")
    trunks, notes = [], []
    seen: dict[tuple, str] = {}
    used_heights = set()
    for r in records:
        where = r["_where"]
        sep = r.get("_sep", ": ")

        def at(key, where=where, sep=sep):
            return f"{where}{sep}{key}" if where else key

        def num(key, r=r, at=at):
            return parse_float(r.get(key), source=source, field=at(key))

        x, z, d = num("x_m"), num("z_m"), num("distance_m")
        if math.isnan(x) != math.isnan(z):
            have, lack = ("x_m", "z_m") if math.isnan(z) else ("z_m", "x_m")
            raise FileFormatError(f"has {have} but no {lack}", source=source, field=at(lack))
        if math.isnan(x) and math.isnan(d):
            raise FileFormatError("needs x_m and z_m, or distance_m", source=source, field=where)
        tid = normalize_id(r.get("id"))
        group, image = _text(r.get("group")), _text(r.get("image"))
        if tid is not None:
            key = (group, image, tid)
            if key in seen:
                raise FileFormatError(f"duplicate id {tid!r}" + (f" in group {group}" if group else "")
                                      + f" (first at {seen[key]})", source=source, field=at("id"))
            seen[key] = where
        slant = math.nan
        if distance_kind == "slant" and math.isfinite(d):
            h = num("mount_height_m")
            if math.isnan(h):
                h = mount_height_m if mount_height_m is not None else fallback_height_m
            if h is None or not math.isfinite(h):
                raise FileFormatError("distance_kind is slant but no mount height is known: add "
                                      "mount_height_m to the file (or pass the camera's height)",
                                      source=source, field=at("mount_height_m"))
            try:
                slant, d = d, horizontal_from_slant(d, h)
            except ValidationError as e:
                raise FileFormatError(e.message, source=source, field=at("distance_m")) from None
            used_heights.add(float(h))
        elif (distance_kind == "horizontal" and math.isfinite(d) and math.isfinite(x)):
            h = math.hypot(x, z)
            if abs(h - d) > max(DISTANCE_MISMATCH_M, DISTANCE_MISMATCH_FRACTION * d):
                notes.append(f"{source}: {where}: distance_m {d:.3f} differs from hypot(x_m, z_m) = "
                             f"{h:.3f} by {abs(h - d):.3f} m (compared as given; if it is a slant "
                             "range from the optical centre, say distance_kind: slant)")
        trunks.append(TruthTrunk(x_m=x, z_m=z, distance_m=d, id=tid, group=group, image=image,
                                 distance_slant_m=slant, line=r.get("_line")))
    if not trunks:
        raise FileFormatError("no trunks", source=source)
    height = (sorted(used_heights)[0] if len(used_heights) == 1 else
              None if not used_heights else float("nan"))
    return TruthFile(source, tuple(trunks), distance_kind, height, tuple(notes))


def _bool(text: str | None, *, source, field) -> bool:
    s = (text or "").strip().lower()
    if s in _TRUE:
        return True
    if s in _FALSE:
        return False
    raise FileFormatError(f"expected true or false, got {text!r}", source=source, field=field)


def _read_csv(p: Path, distance_kind, fallback_height_m) -> TruthFile:
    t = read_csv_table(p, what="truth file")
    has_xz = t.has("x_m") or t.has("z_m")
    if has_xz and not (t.has("x_m") and t.has("z_m")):
        lack = "z_m" if t.has("x_m") else "x_m"
        raise FileFormatError(f"missing column {lack} (x_m and z_m come together)", source=p, field="header")
    if not has_xz and not t.has("distance_m"):
        raise FileFormatError("missing columns: needs x_m and z_m, or distance_m (the header has: "
                              f"{', '.join(t.columns)})", source=p, field="header")
    kind, height = _file_settings(t.meta, distance_kind, source=p)
    records, skipped = [], 0
    for i, row in enumerate(t.rows):
        if t.has("labelled") and not _bool(t.get(i, "labelled"), source=p,
                                           field=t.where(i, t.key("labelled"))):
            skipped += 1
            continue
        rec = {k: t.get(i, k) for k in ("id", "x_m", "z_m", "distance_m", "group", "image", "mount_height_m")}
        if t.decimal_comma:
            rec.update({k: (v.replace(",", ".") if v and v.count(",") == 1 and "." not in v else v)
                        for k, v in rec.items() if k.endswith("_m")})
        rec["_where"] = t.where(i)
        rec["_sep"] = ", column "
        rec["_line"] = t.lines[i]
        records.append(rec)
    out = truth_from_records(records, source=str(p), distance_kind=kind, mount_height_m=height,
                             fallback_height_m=fallback_height_m)
    return TruthFile(out.path, out.trunks, out.distance_kind, out.mount_height_m, out.notes, skipped)


def _file_settings(meta: dict, distance_kind: str | None, *, source) -> tuple[str, float | None]:
    kind = meta.get("distance_kind")
    if kind is not None:
        kind = str(kind).strip().lower()
        if kind not in DISTANCE_KINDS:
            raise FileFormatError(f"must be horizontal or slant, got {kind!r}", source=source,
                                  field="distance_kind")
        if distance_kind is not None and distance_kind != kind:
            raise FileFormatError(f"the file says {kind} but {distance_kind} was asked for",
                                  source=source, field="distance_kind")
    kind = kind or distance_kind or "horizontal"
    height = None
    if meta.get("mount_height_m") is not None:
        height = parse_float(meta["mount_height_m"], source=source, field="mount_height_m", required=True)
        if height <= 0:
            raise FileFormatError(f"must be positive, got {height:g}", source=source, field="mount_height_m")
    return kind, height


def _yaml_loader():
    import yaml

    class LineLoader(yaml.SafeLoader):
        """SafeLoader that remembers the line of every mapping (for messages)."""

    def construct_mapping(loader, node, deep=False):
        m = yaml.SafeLoader.construct_mapping(loader, node, deep=deep)
        m["__line__"] = node.start_mark.line + 1
        return m

    LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, construct_mapping)
    return LineLoader


def _check_keys(d: dict, allowed: set, *, source, where: str):
    unknown = sorted(str(k) for k in d if k not in allowed and k != "__line__")
    if unknown:
        raise FileFormatError(f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(unknown)} "
                              f"(known: {', '.join(sorted(allowed))})", source=source,
                              field=where or None)


def _read_yaml(p: Path, distance_kind, fallback_height_m) -> TruthFile:
    import yaml

    try:
        doc = yaml.load(p.read_text(encoding="utf-8"), Loader=_yaml_loader())
    except FileNotFoundError:
        raise FileFormatError("truth file not found", source=p) from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else None
        raise FileFormatError(f"not valid YAML: {getattr(e, 'problem', None) or e}", source=p,
                              field=where) from None
    except (OSError, UnicodeDecodeError) as e:
        raise FileFormatError(f"cannot read truth file: {e}", source=p) from None
    if not isinstance(doc, dict):
        raise FileFormatError("expected a mapping with 'trunks' or 'groups'", source=p)
    _check_keys(doc, _TOP_KEYS, source=p, where="")
    if doc.get("schema_version", 1) != 1:
        raise FileFormatError(f"unsupported schema_version {doc.get('schema_version')!r} (this "
                              "version reads 1)", source=p, field="schema_version")
    meta = {k: doc[k] for k in ("distance_kind", "mount_height_m") if doc.get(k) is not None}
    kind, height = _file_settings(meta, distance_kind, source=p)
    records = []

    def add_trunks(items, path: str, defaults: dict):
        if items is None:
            return
        if not isinstance(items, list):
            raise FileFormatError("expected a list of trunks", source=p, field=path)
        for i, tr in enumerate(items):
            where = f"{path}[{i}]"
            if not isinstance(tr, dict):
                raise FileFormatError("expected a mapping with x_m, z_m and/or distance_m", source=p,
                                      field=where)
            _check_keys(tr, _TRUNK_KEYS, source=p, where=where)
            line = tr.get("__line__")
            rec = {**defaults, **{k: v for k, v in tr.items() if k != "__line__"}}
            rec["_where"] = f"line {line} ({where})" if line else where
            rec["_line"] = line
            records.append(rec)

    add_trunks(doc.get("trunks"), "trunks", {})
    groups = doc.get("groups")
    if groups is not None:
        if not isinstance(groups, list):
            raise FileFormatError("expected a list of groups", source=p, field="groups")
        for g_i, g in enumerate(groups):
            where = f"groups[{g_i}]"
            if not isinstance(g, dict):
                raise FileFormatError("expected a mapping with group, image, trunks", source=p, field=where)
            _check_keys(g, _GROUP_KEYS, source=p, where=where)
            name = g.get("group", g_i + 1)
            defaults = {"group": str(name)}
            if g.get("image") is not None:
                defaults["image"] = g["image"]
            if g.get("mount_height_m") is not None:
                defaults["mount_height_m"] = g["mount_height_m"]
            add_trunks(g.get("trunks"), f"{where}.trunks", defaults)
    if doc.get("trunks") is None and groups is None:
        raise FileFormatError("no 'trunks' or 'groups'", source=p)
    return truth_from_records(records, source=str(p), distance_kind=kind, mount_height_m=height,
                              fallback_height_m=fallback_height_m)


def read_truth(path: str | PathLike, *, distance_kind: str | None = None,
               mount_height_m: float | None = None) -> TruthFile:
    """Read a truth CSV or YAML file.

    Parameters
    ----------
    path : file name (``.yaml``/``.yml`` = YAML, anything else = CSV)
    distance_kind : ``"horizontal"`` or ``"slant"``, used when the file does not say (a file that
        says otherwise is an error).
    mount_height_m : float, optional
        Height of the left optical centre for slant ranges, used when the file gives none.

    Raises
    ------
    FileFormatError
        One line naming the file, the line and the column or key at fault.
    """
    p = Path(path)
    if distance_kind is not None and distance_kind not in DISTANCE_KINDS:
        raise ValidationError(f"must be horizontal or slant, got {distance_kind!r}", field="distance_kind")
    if p.suffix.lower() in (".yaml", ".yml"):
        return _read_yaml(p, distance_kind, mount_height_m)
    return _read_csv(p, distance_kind, mount_height_m)
