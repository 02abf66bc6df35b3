"""A MER / Rocky 8 like rover: mast stereo on an offset pan/tilt head, fish-eye body hazard cameras.

Defaults follow ``../shared/reference.md``: mast navigation cameras 1024x1024 with a ~45 deg field
of view and a 0.2 m baseline about 1.4 m above the ground, on a pan/tilt head whose camera centres
sit off both axes; front hazard cameras 1024x1024, ~120 deg fish-eye (CAHVORE), 0.1 m baseline,
about 0.55 m above the ground, tilted 45 deg down.

Frames (``docs/conventions.md``): ``rover`` has x forward, y right, z down, with its origin on the
ground under the middle of the body. Joint frames ``pan`` and ``tilt`` share the rover's axis
directions at zero angles; positive pan turns right (about +z, down), positive tilt looks up
(about +y). Camera frames are x right, y down, z forward. The cameras' models are built in their
own frames and re-expressed in the rover frame for given joint angles.

:class:`RigErrors` is a rover's calibration error: the rig that really took the images differs
from the calibrated one by a rotation and offset of the mast head as a whole, a small rotation
of each mast camera against its partner and a rotation and offset of the hazard pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.calib.cahvor import CAHVOR
from rovertrack.calib.cahvore import CAHVORE
from rovertrack.calib.rig import Rig
from rovertrack.geometry import FrameGraph, make_T
from rovertrack.geometry.rotations import R_from_rotvec

__all__ = ["HAZ_CAMERAS", "MAST_CAMERAS", "REAR_HAZ_CAMERAS", "RigErrors", "default_rig"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class RigErrors:
    """How the true rig differs from the calibrated one (all zero: not at all).

    Attributes
    ----------
    mast_head_rotation_rad : (3,) rotation vector
        Rotation of the mast head as a whole (both cameras, about their midpoint), in the tilt
        frame (x forward, y right, z down at zero angles).
    mast_head_offset_m : (3,)
        Translation of the mast head, tilt frame, metres.
    mast_stereo_rotation_rad : (3,) rotation vector
        Rotation of the right mast camera against the left one, in camera axes (x right,
        y down, z forward): each turns by half of it, in opposite senses, about its own centre.
    haz_rotation_rad : (3,) rotation vector
        Rotation of the front hazard pair (about its midpoint) in the rover frame.
    haz_offset_m : (3,)
        Translation of the front hazard pair, rover frame, metres.
    """

    mast_head_rotation_rad: Vec3 = (0.0, 0.0, 0.0)
    mast_head_offset_m: Vec3 = (0.0, 0.0, 0.0)
    mast_stereo_rotation_rad: Vec3 = (0.0, 0.0, 0.0)
    haz_rotation_rad: Vec3 = (0.0, 0.0, 0.0)
    haz_offset_m: Vec3 = (0.0, 0.0, 0.0)


def _moved(
    Ts: list[FloatArray], rotvec: Vec3, offset: Vec3, own: list[Vec3] | None = None
) -> list[FloatArray]:
    """Parent-from-camera transforms moved as one body about their centres' midpoint by
    ``rotvec`` and ``offset`` (parent frame), each first turned by its ``own`` rotation vector
    (camera axes, about its own centre)."""
    mid = np.mean([T[:3, 3] for T in Ts], axis=0)
    R = R_from_rotvec(np.asarray(rotvec, dtype=np.float64))
    out = []
    for k, T in enumerate(Ts):
        R_cam = T[:3, :3]
        if own is not None:
            R_cam = R_cam @ R_from_rotvec(np.asarray(own[k], dtype=np.float64))
        t = mid + R @ (T[:3, 3] - mid) + np.asarray(offset, dtype=np.float64)
        out.append(make_T(R @ R_cam, t))
    return out


MAST_CAMERAS = ("mast_left", "mast_right")
HAZ_CAMERAS = ("hazcam_front_left", "hazcam_front_right")
REAR_HAZ_CAMERAS = ("hazcam_rear_left", "hazcam_rear_right")

# Columns are the camera axes (x right, y down, z forward) in a rover-like frame (x fwd, y right,
# z down): camera x = +y, camera y = +z, camera z = +x.
_R_FWD_FROM_CAM = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def _R_pitch_down(angle_rad: float) -> FloatArray:
    """Rotation of a forward-looking camera pitched down by ``angle_rad`` (about the rover's y)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    # About +y with z down: a positive angle turns +x towards -z (up), so pitch down is -angle.
    R_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return R_y.T @ _R_FWD_FROM_CAM


def navcam_model(*, width: int = 1024, height: int = 1024, hfov_deg: float = 45.0) -> CAHVOR:
    """A Navcam-like CAHVOR in its own camera frame (C at the origin, A = +z).

    The radial terms are of the size of MSL Navcam's flight calibration (its PDS label's
    MODEL_COMPONENT_6), with the distortion axis O tilted 2 mrad from A.
    """
    f = (width / 2.0) / np.tan(np.radians(hfov_deg) / 2.0)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    a = np.array([0.0, 0.0, 1.0])
    o = np.array([0.002, -0.001, 1.0])
    return CAHVOR(
        np.zeros(3),
        a,
        np.array([f, 0.0, cx]),
        np.array([0.0, f, cy]),
        o / np.linalg.norm(o),
        np.array([1.4e-5, 1.8e-3, -5.8e-3]),
        width=width,
        height=height,
        frame="cam",
    )


def hazcam_model(*, width: int = 1024, height: int = 1024, hfov_deg: float = 124.0) -> CAHVORE:
    """A fish-eye hazard camera as CAHVORE type 2 (fish-eye) in its own camera frame.

    Equidistant to first order (image radius ~ f * angle) with mild radial terms and a pupil that
    moves by about a millimetre towards the edge of the field.
    """
    f = (width / 2.0) / (np.radians(hfov_deg) / 2.0)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    a = np.array([0.0, 0.0, 1.0])
    o = np.array([-0.003, 0.002, 1.0])
    return CAHVORE(
        np.zeros(3),
        a,
        np.array([f, 0.0, cx]),
        np.array([0.0, f, cy]),
        o / np.linalg.norm(o),
        np.array([0.0, 0.012, -0.003]),
        np.array([0.0, 0.0012, -0.0004]),
        model_type=2,
        linearity=0.0,
        width=width,
        height=height,
        frame="cam",
    )


def default_rig(
    *,
    mast_baseline_m: float = 0.2,
    haz_baseline_m: float = 0.1,
    rear_hazcams: bool = False,
    arm: bool = False,
    mast_size: tuple[int, int] = (1024, 1024),
    haz_size: tuple[int, int] = (1024, 1024),
    errors: RigErrors | None = None,
) -> Rig:
    """The default rover: offset pan/tilt mast with a Navcam pair, front (and rear) Hazcam pairs.

    The pan axis stands 0.45 m ahead of the body centre; the tilt axis is 0.05 m ahead of and
    0.25 m above the pan joint; the cameras sit 0.08 m ahead of and 0.05 m above the tilt axis,
    so both axes miss every camera centre. The arm base is 0.40 m ahead of the body centre,
    0.45 m above the ground. ``mast_size`` and ``haz_size`` are (width, height) in pixels; the
    fields of view stay the same. ``errors`` gives the true rig of a rover whose calibration
    (the rig without them) is that far off. ``arm``: the rig carries the packaged instrument
    arm (:class:`~rovertrack.calib.rig.ArmMount` of ``rocky8_arm.urdf`` on ``arm_base``).
    """
    g = FrameGraph()
    g.add_frame("rover")
    g.add_revolute(
        "rover",
        "pan",
        "pan",
        [0.0, 0.0, 1.0],
        origin=[0.45, 0.0, -1.10],
        T_parent_from_child_at_zero=make_T(np.eye(3), [0.45, 0.0, -1.10]),
        limits=(np.radians(-175.0), np.radians(175.0)),
    )
    g.add_revolute(
        "pan",
        "tilt",
        "tilt",
        [0.0, 1.0, 0.0],
        origin=[0.05, 0.0, -0.25],
        T_parent_from_child_at_zero=make_T(np.eye(3), [0.05, 0.0, -0.25]),
        limits=(np.radians(-80.0), np.radians(80.0)),
    )
    b = mast_baseline_m / 2.0
    mast_T = [make_T(_R_FWD_FROM_CAM, [0.08, y, -0.05]) for y in (-b, b)]
    hb = haz_baseline_m / 2.0
    R_haz = _R_pitch_down(np.radians(45.0))
    haz_T = [make_T(R_haz, [0.55, y, -0.55]) for y in (-hb, hb)]
    if errors is not None:
        e = errors
        half = 0.5 * np.asarray(e.mast_stereo_rotation_rad, dtype=np.float64)
        own: list[Vec3] = [
            (float(-half[0]), float(-half[1]), float(-half[2])),
            (float(half[0]), float(half[1]), float(half[2])),
        ]
        mast_T = _moved(mast_T, e.mast_head_rotation_rad, e.mast_head_offset_m, own)
        haz_T = _moved(haz_T, e.haz_rotation_rad, e.haz_offset_m)
    for name, T in zip(MAST_CAMERAS, mast_T, strict=True):
        g.add_fixed("tilt", name, T)
    for name, T in zip(HAZ_CAMERAS, haz_T, strict=True):
        g.add_fixed("rover", name, T)
    if rear_hazcams:
        R_z180 = np.diag([-1.0, -1.0, 1.0])
        for name, y in zip(REAR_HAZ_CAMERAS, (hb, -hb), strict=True):
            g.add_fixed("rover", name, make_T(R_z180 @ R_haz, [-0.55, y, -0.55]))
    g.add_fixed("rover", "arm_base", make_T(np.eye(3), [0.40, 0.0, -0.45]))
    nav = navcam_model(width=mast_size[0], height=mast_size[1])
    haz = hazcam_model(width=haz_size[0], height=haz_size[1])
    cams: dict[str, CameraModel] = dict.fromkeys(MAST_CAMERAS, nav)
    cams.update(dict.fromkeys(HAZ_CAMERAS, haz))
    pairs = {"mast": MAST_CAMERAS, "hazcam_front": HAZ_CAMERAS}
    if rear_hazcams:
        cams.update(dict.fromkeys(REAR_HAZ_CAMERAS, haz))
        pairs["hazcam_rear"] = REAR_HAZ_CAMERAS
    mount = None
    if arm:  # the packaged Rocky 8 / MER IDD-like arm on the arm_base frame
        from importlib import resources

        from rovertrack.calib.rig import ArmMount

        urdf = resources.files("rovertrack.placement").joinpath("data", "rocky8_arm.urdf")
        mount = ArmMount(str(urdf), "arm_base", "tool")
    return Rig(g, cams, stereo_pairs=pairs, arm_base="arm_base", arm=mount)
