"""Camera models, their files, and stereo geometry.

Models (all :class:`CameraModel`): :class:`CAHV`, :class:`CAHVOR`, :class:`CAHVORE` (JPL) and
:class:`PinholeModel` and :class:`FisheyeModel` (OpenCV). Files: :func:`read_camera_model`
picks the format by content (.cahv/.cahvor/.cahvore, PDS3 and VICAR labels, Mars 2020 JSON,
OpenCV and ROS YAML);
:func:`write_camera_model` writes any format that can hold the model. Stereo:
:func:`rectify_pair`, :func:`triangulate` and the disparity conversions.
"""

from rovertrack.calib.base import CameraModel
from rovertrack.calib.cahv import CAHV
from rovertrack.calib.cahvor import CAHVOR
from rovertrack.calib.cahvore import CAHVORE, MODEL_TYPES
from rovertrack.calib.fisheye import FisheyeModel
from rovertrack.calib.io import read_camera_model, write_camera_model
from rovertrack.calib.pinhole import DISTORTION_COUNTS, PinholeModel
from rovertrack.calib.stereo import (
    RectifiedPair,
    Triangulation,
    depth_to_disparity,
    disparity_to_depth,
    disparity_to_points,
    disparity_to_range,
    rectify_pair,
    triangulate,
)

__all__ = [
    "CAHV",
    "CAHVOR",
    "CAHVORE",
    "DISTORTION_COUNTS",
    "MODEL_TYPES",
    "CameraModel",
    "FisheyeModel",
    "PinholeModel",
    "RectifiedPair",
    "Triangulation",
    "depth_to_disparity",
    "disparity_to_depth",
    "disparity_to_points",
    "disparity_to_range",
    "read_camera_model",
    "rectify_pair",
    "triangulate",
    "write_camera_model",
]
