"""Compatibility re-export: the rig readers and writers moved to :mod:`stereoloc.io.rig`
(one module per format) and ``rig_rectified`` to :mod:`stereoloc.rig`.

Kept so that code written against ``stereoloc.io.rigfiles`` (other branches, users' scripts)
keeps working; new code imports from :mod:`stereoloc.io.rig`. Nothing inside stereoloc imports
this module.
"""
from ..rig import rig_rectified
from .rig import *  # noqa: F401,F403
from .rig import __all__ as _rig_all

__all__ = [*_rig_all, "rig_rectified"]
