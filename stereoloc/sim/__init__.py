"""The stereo simulator: example rigs, orchard scenes, calibration views, sequences.

See docs/simulator.md. Everything here is deterministic for a given seed.
"""
from .calib import CalibView, calibration_views
from .orchard import TRUTH_COLUMNS, RenderedPair, RenderedTrunk, TrunkTruth, render_pair
from .render import LIGHTS
from .look import DEFAULT_LOOK, Look, look_from_name, sample_look
from .rigs import cheap_rig, example_rig, rig_by_name
from .sequence import FramePose, RenderedSequence, render_sequence, sequence_poses
from .scenes import CameraPose, OrchardParams, Scene, orchard_scene

__all__ = ["example_rig", "cheap_rig", "rig_by_name", "CameraPose", "OrchardParams", "Scene",
           "orchard_scene", "render_pair", "RenderedPair", "RenderedTrunk", "TrunkTruth", "TRUTH_COLUMNS", "LIGHTS",
           "CalibView", "calibration_views", "FramePose",
           "RenderedSequence", "render_sequence", "sequence_poses", "Look", "DEFAULT_LOOK", "sample_look",
           "look_from_name"]
