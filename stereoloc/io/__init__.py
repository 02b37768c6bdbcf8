"""All reading and writing of files, one module per format. Stages never import from here, and
nothing here imports :mod:`stereoloc.plots` (figures are drawn there and written here);
``tests/test_layering.py`` checks both.

* ``rig/``: stereo rigs, one module per format (``stereoloc_yaml``, ``opencv``, ``ros``,
  ``kalibr``, ``matlab``, ``middlebury``) and ``dispatch`` (``load_rig``, ``export_rig``,
  format detection); ``rigfiles`` re-exports them for old imports.
* ``boardfiles``: board definitions; ``boardprint``: a printable board's page (SVG, PDF, PNG).
* ``images``, ``pairs``: images and stereo pairs (folders, lists, side-by-side videos).
* ``boxes``: detection boxes (VOC, YOLO, COCO, CSV).
* ``trunks``: THE reader and writer of ``locate``'s output (CSV, JSON); ``tables`` (the report's
  measured positions and writers) and ``navfiles`` (``navline``'s inputs) read trunks through it.
* ``csvtable``: the forgiving CSV reader and the one parser of numbers and NaN tokens;
  ``truth``: survey files.
* ``calibreport``, ``simfiles``: what ``calibrate`` and ``sim`` write.
* ``atomic``, ``jsonio``: atomic writes, JSON with ``null`` for NaN.
"""
