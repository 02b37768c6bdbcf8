"""stereoloc: where the tree trunks are, from a calibrated stereo camera.

Values (``CameraModel``, ``StereoRig``, ``Detection``, ``Board``, ...) are imported eagerly;
the stages' entry points are re-exported lazily (on first attribute access), in the order the
data flows, so ``import stereoloc`` stays light and OpenCV, open3d and onnxruntime load only
when a stage is used::

    import stereoloc as sl
    rig = sl.load_rig("rig.yaml")
    fixes = sl.locate_pair(rig, left, right, sl.read_boxes("boxes.xml"))
"""
from importlib import import_module

from .errors import (CalibrationError, DetectorError, FileFormatError, LocalisationError,
                     StereolocError, ValidationError)
from .rig import CalibrationQuality, CameraModel, ImageSize, Mount, RejectedView, StereoRig
from .detection import Detection
from .board import Board

__version__ = "0.2.0"

#: Lazily re-exported stage entry points: name -> module (data-flow order).
_LAZY = {
    # rig files and boxes (I/O)
    "load_rig": "stereoloc.io.rig", "save_rig": "stereoloc.io.rig",
    "read_boxes": "stereoloc.io.boxes", "find_pairs": "stereoloc.io.pairs",
    # calibration
    "detect_corners": "stereoloc.corners", "pair_corners": "stereoloc.corners",
    "calibrate_stereo": "stereoloc.calibration",
    # rectification and disparity
    "rectify": "stereoloc.rectification", "Rectification": "stereoloc.rectification",
    "sgbm_preset": "stereoloc.disparity", "compute_disparity": "stereoloc.disparity",
    # detection
    "load_detector": "stereoloc.detectors",
    # localisation and ground
    "locate_pair": "stereoloc.localisation", "TrunkFix": "stereoloc.fixes",
    "LocateOptions": "stereoloc.locate_options",
    "ground_from_mount": "stereoloc.ground", "fit_ground_plane": "stereoloc.ground",
    # evaluation and navigation
    "evaluate": "stereoloc.evaluation", "navline_ground": "stereoloc.navline",
    "navline_image": "stereoloc.navline",
}

__all__ = [
    "StereolocError", "ValidationError", "FileFormatError", "CalibrationError", "DetectorError",
    "LocalisationError", "CameraModel", "ImageSize", "Mount", "CalibrationQuality", "RejectedView",
    "StereoRig", "Detection", "Board", "__version__", *_LAZY,
]


def __getattr__(name):
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'stereoloc' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
