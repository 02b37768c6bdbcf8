"""Tolerances that more than one test file checks against, stated once.

A tolerance used by one file only stays in that file, beside the test it bounds.
"""

# -- calibration (issue "Done when"; test_calibration.py, test_calibration_sim.py) -----------
#: fx, fy: relative error.
FOCAL_TOL = 0.002
#: cx, cy: pixels at 1280 px image width (scale it with the width: as strict in angle).
PRINCIPAL_TOL_PX_AT_1280 = 1.5
#: baseline: relative error.
BASELINE_TOL = 0.002
#: rotation between the cameras, degrees.
ROTATION_TOL_DEG = 0.05

# -- navigation lines (issue 8 "Done when"; test_navline.py, test_cli_navline.py) ------------
#: ground method on located trunks: heading error, degrees.
HEADING_TOL_DEG = 0.5
#: ground method on located trunks: lateral offset error, metres.
OFFSET_TOL_M = 0.03
