"""Every TrunkFix field of ``locate_pair`` on fixed simulator scenes: the regression reference.

A refactoring that claims to be behaviour-neutral must reproduce these values (statuses, flags
and every other non-float exactly; floats within a relative 1e-9, NaN equal to NaN). A change
that moves results on purpose regenerates the stored reference and says why in its commit.

The inputs are stored too (tests/data/regression/: the first scene of benchmarks/bench_locate.py
per rig as grey JPEG, quality 90, and its labelled boxes), not rendered anew: the renderer's
floating point differs between CPUs (numpy and OpenCV pick SIMD kernels per machine: an
AVX-512 machine and an AVX2 one give renders a few grey levels apart in places, and locate's
values then move by up to ~2 %). JPEG decoding (libjpeg-turbo's integer IDCT) gives the same
pixels everywhere, and on the same pixels what can still differ between machines is the order of
floating-point operations (SIMD reductions, LAPACK kernels): a few units in the last place, not
yet measured on a second machine. The 1e-9 tolerance leaves a wide margin for that and is still
far below any change of behaviour.

The cases cover every code path of the stage: the four methods, ``ground="auto"``, jittered boxes,
a wrong mount (the ground-ray check's pitch/roll/height model), no ground frame, and malformed
boxes (``bad_box``).

As a script::

    python tests/fixes_reference.py --store-inputs      # re-render and store the committed inputs
    python tests/fixes_reference.py --write             # regenerate tests/data/fixes_reference.json
    python tests/fixes_reference.py --scenes 12 --out /tmp/big.json   # the larger local check:
    python tests/fixes_reference.py --scenes 12 --compare /tmp/big.json   # ... before and after

``--scenes N`` uses N fresh scenes per rig (seeds disjoint from the committed ones, varied
camera poses) at the rigs' native sizes.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).resolve().parent / "data" / "fixes_reference.json"
INPUTS = REFERENCE.parent / "regression"
RIGS = ("cheap", "example")
#: the committed reference: the first scene of benchmarks/bench_locate.py per rig
BENCH_SCENES = (0,)
JPEG_QUALITY = 90
#: relative tolerance of a float field (see the module docstring)
REL_TOL = 1e-9
#: variants run on every scene / only on the first scene of each rig (to keep the file small)
EVERY_SCENE = ("match", "match_auto")
FIRST_SCENE = ("band", "band-roi", "naive", "jitter", "wrong_mount", "no_ground", "bad_boxes")


def bench_pair(rig_name: str, s: int):
    """Scene ``s`` of benchmarks/bench_locate.py (scene seed 5000 + s, sensor seed s)."""
    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_pair
    from stereoloc.sim.rigs import rig_by_name

    return render_pair(rig_by_name(rig_name), orchard_scene(OrchardParams(), seed=5000 + s),
                       CameraPose(), seed=s)


def fresh_pair(rig_name: str, s: int):
    """A scene of the larger check: scene seed 7000 + s, a pose varied per seed."""
    from stereoloc.sim import CameraPose, OrchardParams, orchard_scene, render_pair
    from stereoloc.sim.rigs import rig_by_name

    rng = np.random.default_rng(7000 + s)
    pose = CameraPose(height_m=float(rng.uniform(0.8, 1.3)), pitch_deg=float(rng.uniform(-2, 8)),
                      roll_deg=float(rng.uniform(-3, 3)), yaw_deg=float(rng.uniform(-8, 8)),
                      offset_m=float(rng.uniform(-0.4, 0.4)))
    return render_pair(rig_by_name(rig_name), orchard_scene(OrchardParams(), seed=7000 + s), pose,
                       seed=100 + s)


def _jittered(boxes, seed: int):
    from stereoloc.detection import Detection

    rng = np.random.default_rng(seed)
    out = []
    for b in boxes:
        j = rng.integers(-3, 4, 4)
        out.append(Detection(b.xmin + j[0], b.ymin + j[1], b.xmax + j[2], b.ymax + j[3], score=b.score))
    return out


def _without_open3d(fn):
    """``fn()`` with open3d unimportable, so the ground plane comes from the seeded NumPy RANSAC
    of :func:`stereoloc.ground.fit_ground_plane`: open3d's multi-threaded ``segment_plane`` gave
    different planes from run to run under CPU load, even seeded."""
    saved = sys.modules.get("open3d", _MISSING)
    sys.modules["open3d"] = None                   # import open3d -> ImportError
    try:
        return fn()
    finally:
        if saved is _MISSING:
            del sys.modules["open3d"]
        else:
            sys.modules["open3d"] = saved


_MISSING = object()


def run_variant(pr, variant: str, name: str):
    """The fixes of one variant on one rendered pair."""
    from stereoloc.detection import Detection
    from stereoloc.localisation import LocateOptions, locate_pair
    from stereoloc.rig import Mount

    rig, boxes = pr.rig, pr.labelled_boxes()
    kw = dict(image_name=name)
    if variant == "match":
        return locate_pair(rig, pr.left, pr.right, boxes, **kw)
    if variant in ("band", "band-roi", "naive"):
        return locate_pair(rig, pr.left, pr.right, boxes, method=variant, **kw)
    if variant == "match_auto":
        return _without_open3d(lambda: locate_pair(rig, pr.left, pr.right, boxes, ground="auto", **kw))
    if variant == "jitter":
        return locate_pair(rig, pr.left, pr.right, _jittered(boxes, 11), **kw,
                           options=LocateOptions(box_sigma_px=2.0))
    if variant == "wrong_mount":
        m = rig.mount
        wrong = Mount(m.height_m + 0.05, m.pitch_deg + 0.5, m.roll_deg + 1.0)
        return locate_pair(rig, pr.left, pr.right, boxes, mount=wrong, **kw)
    if variant == "no_ground":
        return locate_pair(rig.replace(mount=None), pr.left, pr.right, boxes, **kw)
    if variant == "bad_boxes":
        H, W = pr.left.shape[:2]
        bad = [Detection(W + 10, 5, W + 40, 60), Detection(10, 50, 11, 51), "not a box"]
        return locate_pair(rig, pr.left, pr.right, list(boxes[:2]) + bad, **kw)
    raise KeyError(variant)


def _cases(pairs):
    """(key, fixes) of every variant over ``pairs``: a list of (rig_name, label, pair)."""
    out = {}
    first = set()
    for rig_name, label, pr in pairs:
        variants = EVERY_SCENE + (FIRST_SCENE if rig_name not in first else ())
        first.add(rig_name)
        for v in variants:
            key = f"{rig_name}/{label}/{v}"
            out[key] = run_variant(pr, v, key)
    return out


@dataclass(frozen=True)
class StoredPair:
    """A committed input: the rig by name, grey images and the labelled boxes."""

    rig: object
    left: np.ndarray
    right: np.ndarray
    boxes: tuple

    def labelled_boxes(self):
        return list(self.boxes)


def _input_paths(rig_name: str, s: int):
    stem = INPUTS / f"{rig_name}_bench{s}"
    return Path(f"{stem}_left.jpg"), Path(f"{stem}_right.jpg"), Path(f"{stem}_boxes.json")


def store_inputs() -> None:
    """Render the committed scenes and store them (grey JPEG + boxes)."""
    import cv2

    from stereoloc.sim.rigs import rig_by_name

    INPUTS.mkdir(parents=True, exist_ok=True)
    for r in RIGS:
        for s in BENCH_SCENES:
            pr = bench_pair(r, s)
            left, right, boxes = _input_paths(r, s)
            for path, img in ((left, pr.left), (right, pr.right)):
                grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
                path.write_bytes(cv2.imencode(".jpg", grey, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])[1].tobytes())
            assert pr.rig == rig_by_name(r), "the stored pair is located with rig_by_name's rig"
            boxes.write_text(json.dumps([[b.xmin, b.ymin, b.xmax, b.ymax, b.score, b.class_id, b.class_name]
                                         for b in pr.labelled_boxes()]) + "\n")
            print(f"stored {left.name}, {right.name}, {boxes.name}")


def stored_pair(rig_name: str, s: int) -> StoredPair:
    import cv2

    from stereoloc.detection import Detection
    from stereoloc.sim.rigs import rig_by_name

    left, right, boxes = _input_paths(rig_name, s)
    imgs = [cv2.imdecode(np.fromfile(str(p), np.uint8), cv2.IMREAD_GRAYSCALE) for p in (left, right)]
    dets = tuple(Detection(*b[:4], score=b[4], class_id=b[5], class_name=b[6]) for b in json.loads(boxes.read_text()))
    return StoredPair(rig_by_name(rig_name), imgs[0], imgs[1], dets)


def committed_pairs():
    return [(r, f"bench{s}", stored_pair(r, s)) for r in RIGS for s in BENCH_SCENES]


def fresh_pairs(n: int):
    return [(r, f"fresh{s}", fresh_pair(r, s)) for r in RIGS for s in range(n)]


def _enc(v):
    if isinstance(v, float):
        return None if math.isnan(v) else v       # json writes floats with repr: exact round trip
    return v


def encode(cases) -> dict:
    from stereoloc.localisation import FIELDS

    return {"fields": list(FIELDS),
            "cases": {k: [[_enc(getattr(f, n)) for n in FIELDS] for f in fixes] for k, fixes in cases.items()}}


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= REL_TOL * max(abs(a), abs(b))
    return a == b and type(a) is type(b)


def differences(ref: dict, new: dict, limit: int = 20) -> list[str]:
    """Human-readable differences between two encoded references (empty: identical)."""
    out = []
    if ref["fields"] != new["fields"]:
        return [f"fields differ: {ref['fields']} vs {new['fields']}"]
    names = ref["fields"]
    for key in sorted(set(ref["cases"]) | set(new["cases"])):
        a, b = ref["cases"].get(key), new["cases"].get(key)
        if a is None or b is None or len(a) != len(b):
            out.append(f"{key}: {0 if a is None else len(a)} vs {0 if b is None else len(b)} fixes")
            continue
        for i, (ra, rb) in enumerate(zip(a, b)):
            for n, va, vb in zip(names, ra, rb):
                if not _same(va, vb):
                    out.append(f"{key}[{i}].{n}: {va!r} -> {vb!r}")
    cases = sorted({line.split("[")[0] for line in out})
    return (out[:limit] + ([f"... {len(out) - limit} more"] if len(out) > limit else [])
            + ([f"in {len(cases)} cases: {', '.join(cases)}"] if out else []))


def main(argv=None) -> int:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--store-inputs", action="store_true", help=f"re-render the committed inputs into {INPUTS}")
    ap.add_argument("--write", action="store_true", help=f"regenerate {REFERENCE.name} (committed scenes)")
    ap.add_argument("--scenes", type=int, default=0, help="use N fresh scenes per rig instead")
    ap.add_argument("--out", type=Path, help="write the encoded fixes here")
    ap.add_argument("--compare", type=Path, help="compare against this encoded file")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    if args.store_inputs:
        store_inputs()
    pairs = fresh_pairs(args.scenes) if args.scenes else committed_pairs()
    enc = encode(_cases(pairs))
    n = sum(len(v) for v in enc["cases"].values())
    text = json.dumps(enc, separators=(",", ":"))
    if args.write:
        REFERENCE.parent.mkdir(exist_ok=True)
        REFERENCE.write_text(text + "\n")
        print(f"wrote {REFERENCE} ({len(enc['cases'])} cases, {n} fixes, {len(text)} bytes)")
    if args.out:
        args.out.write_text(text + "\n")
        print(f"wrote {args.out} ({len(enc['cases'])} cases, {n} fixes)")
    if args.compare:
        diff = differences(json.loads(args.compare.read_text()), json.loads(text))
        print(f"{len(enc['cases'])} cases, {n} fixes x {len(enc['fields'])} fields: "
              + ("IDENTICAL" if not diff else f"{len(diff)} DIFFERENCES"))
        print("\n".join(diff))
        return 1 if diff else 0
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    raise SystemExit(main())
