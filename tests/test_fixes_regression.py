"""Every TrunkFix field of locate_pair against the stored reference (tests/data/fixes_reference.json).

The comparison is exact for statuses, flags and every non-float; floats agree within a relative
1e-9 (NaN equal to NaN): the inputs are stored images, so what is left between machines is the
order of floating-point operations (see tests/fixes_reference.py). A change
that moves results on purpose regenerates the reference (``python tests/fixes_reference.py
--write``) and says why in its commit; a refactoring never does.

OpenCV runs single-threaded here, as when the reference was written, and the ``ground="auto"``
cases fit their plane with the seeded NumPy RANSAC (tests/fixes_reference.py): open3d's
multi-threaded RANSAC gave different planes from run to run under CPU load.
"""
from __future__ import annotations

import json

import pytest

import fixes_reference as fr


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    import cv2

    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    yield
    cv2.setNumThreads(n)


@pytest.fixture(scope="module")
def stored():
    return json.loads(fr.REFERENCE.read_text())


def test_every_trunkfix_field_matches_the_reference(stored):
    new = fr.encode(fr._cases(fr.committed_pairs()))
    assert set(new["cases"]) == set(stored["cases"])
    diff = fr.differences(stored, new)
    assert not diff, "\n".join(diff)


def test_reference_covers_every_path(stored):
    """The reference is only a guard if it exercises the stage's branches."""
    statuses = {row[-2] for rows in stored["cases"].values() for row in rows}
    flags = {f for rows in stored["cases"].values() for row in rows for f in row[-1].split(";") if f}
    assert statuses >= {"ok", "no_depth", "bad_box"}
    assert flags >= {"partly_occluded", "occluded", "uncertain", "ground_mismatch", "no_ground",
                     "truncated", "inconsistent", "weak", "few_valid"}


def _with_float_changed(stored, rel: float):
    key = sorted(stored["cases"])[0]
    changed = json.loads(json.dumps(stored))
    row = changed["cases"][key][0]
    i = next(k for k, v in enumerate(row) if isinstance(v, float) and v != 0.0)
    row[i] = row[i] * (1.0 + rel)
    return changed


def test_differences_reports_a_changed_value(stored):
    assert fr.differences(stored, _with_float_changed(stored, 1e-8))
    assert not fr.differences(stored, _with_float_changed(stored, 1e-12))
    assert not fr.differences(stored, json.loads(json.dumps(stored)))
    changed = json.loads(json.dumps(stored))
    key = sorted(stored["cases"])[0]
    changed["cases"][key][0][-2] = "no_depth" if changed["cases"][key][0][-2] != "no_depth" else "ok"
    assert fr.differences(stored, changed)
