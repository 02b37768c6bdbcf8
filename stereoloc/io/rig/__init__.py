"""Rig files: stereoloc YAML, and the calibrations users bring from other tools.

One module per format, one dispatcher:

==================  =====================  ===================================================  ==========
format              module                 files                                                direction
==================  =====================  ===================================================  ==========
stereoloc YAML      ``stereoloc_yaml``     ``rig.yaml`` (``schema_version: 1``)                  read/write
OpenCV FileStorage  ``opencv``             ``intrinsics.yml`` (M1 D1 M2 D2) + ``extrinsics.yml``  read/write
                                           (R T; R1 R2 P1 P2 Q on export); .yml, .yaml or .xml
ROS camera_info     ``ros``                ``left.yaml`` + ``right.yaml``                        read/write
Kalibr              ``kalibr``             ``camchain.yaml`` (pinhole-radtan / equidistant)       read/write
MATLAB              ``matlab``             ``stereoParameters`` saved as a struct in a ``.mat``   read
Middlebury          ``middlebury``         ``calib.txt`` (already rectified)                      read
==================  =====================  ===================================================  ==========

:mod:`.dispatch` detects the format of a file or folder (:func:`detect_rig_format`), loads any
of them (:func:`load_rig`) and exports (:func:`export_rig`); :mod:`.common` holds what the
formats share. An already-rectified rig from explicit numbers is built by
:func:`stereoloc.rig.rig_rectified` (no file involved).

Everything becomes a :class:`~stereoloc.rig.StereoRig` in the conventions of
docs/conventions.md (metres, OpenCV pixel-centre coordinates, ``T_right_left``). Conversions
from other conventions (MATLAB's transposed matrices and 1-based principal point, millimetres,
ROS's rectification matrices) happen in the format's module, once.

Faults in a file raise :class:`~stereoloc.errors.FileFormatError` or
:class:`~stereoloc.errors.ValidationError` with ``source`` = the file and ``field`` = the key;
a bad argument names the parameter (``translation_unit``, ``to``), never a CLI flag (the CLI
maps parameters to its flags). Recoverable oddities (a baseline outside 2 cm - 1 m, a rotation
stored with few digits and re-orthonormalised) are reported as :class:`RigFileWarning` via
:mod:`warnings`.
"""
from .common import BASELINE_PLAUSIBLE_M, REORTHONORMALISE_TOL, RigFileWarning
from .dispatch import EXPORT_FORMATS, detect_rig_format, export_rig, load_rig
from .kalibr import read_kalibr_rig, write_kalibr_rig
from .matlab import read_matlab_rig
from .middlebury import rig_from_middlebury_calib
from .opencv import read_opencv_rig, write_opencv_rig
from .ros import read_ros_rig, write_ros_rig
from .stereoloc_yaml import RIG_SCHEMA_VERSION, read_stereoloc_rig, rig_from_dict, rig_to_dict, save_rig

__all__ = [
    "RIG_SCHEMA_VERSION",
    "RigFileWarning",
    "load_rig",
    "save_rig",
    "rig_to_dict",
    "rig_from_dict",
    "read_stereoloc_rig",
    "detect_rig_format",
    "read_opencv_rig",
    "write_opencv_rig",
    "read_ros_rig",
    "write_ros_rig",
    "read_kalibr_rig",
    "write_kalibr_rig",
    "read_matlab_rig",
    "rig_from_middlebury_calib",
    "export_rig",
    "EXPORT_FORMATS",
    "BASELINE_PLAUSIBLE_M",
    "REORTHONORMALISE_TOL",
]
