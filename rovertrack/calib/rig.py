"""A rover's camera rig: the kinematic frame graph and each camera's model in its own frame.

A :class:`Rig` is what the traverse manifest calls the rover description: a
:class:`~rovertrack.geometry.FrameGraph` rooted at the rover body frame (``rover``: x forward,
y right, z down, origin on the ground under the body), a pan joint and a tilt joint that carry the
mast cameras (optional: a rover without a pointable mast has only fixed cameras), fixed body
(hazard) cameras, an optional arm base frame, and one camera model per camera. Each model is
expressed in its own camera frame, whose name is the camera's name and which is a frame of the
graph; :meth:`Rig.camera_in` re-expresses it in any frame for given joint angles.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from rovertrack.calib.base import CameraModel, FloatArray
from rovertrack.errors import CalibrationError, FrameGraphError
from rovertrack.geometry import FrameGraph

__all__ = ["ArmMount", "Rig"]

_RIG_KEYS = frozenset(
    {"base_frame", "frames", "mast", "cameras", "stereo_pairs", "arm_base", "arm"}
)
_MAST_KEYS = frozenset({"pan_joint", "tilt_joint"})
_ARM_KEYS = frozenset({"urdf", "base_frame", "tool_frame"})


@dataclass(frozen=True)
class ArmMount:
    """The instrument arm of a rig: its URDF, the rig frame its root link is mounted on, and
    the URDF frame of the tool (origin at the contact, +z the approach direction).

    ``urdf`` is a file path (a traverse's is resolved inside its folder by the reader);
    :func:`rovertrack.placement.load_arm` builds the kinematics.
    """

    urdf: str
    base_frame: str
    tool_frame: str = "tool"


@dataclass(frozen=True, eq=False)
class Rig:
    """A rover's cameras and kinematics.

    Attributes
    ----------
    graph : FrameGraph
        Frames and joints; ``base_frame`` is its root.
    cameras : mapping of str to CameraModel
        Camera name -> model in that camera's own frame (a frame of ``graph`` of the same name).
    base_frame : str
        The rover body frame.
    pan_joint, tilt_joint : str
        Names of the mast's joints; tilt rides on pan (unused when ``mast`` is False).
    stereo_pairs : mapping of str to (str, str)
        Pair name -> (left camera, right camera), e.g. ``{"mast": ("mast_left", "mast_right")}``.
    arm_base : str or None
        Frame of the arm's base, when the rover has one.
    mast : bool
        Whether the rover has a pointable (pan/tilt) mast; without one every camera is fixed
        to the body and :attr:`mast_cameras` is empty.
    arm : ArmMount or None
        The instrument arm's URDF mounted on a rig frame (manifest key ``rover.arm``).
    """

    graph: FrameGraph
    cameras: Mapping[str, CameraModel]
    base_frame: str = "rover"
    pan_joint: str = "pan"
    tilt_joint: str = "tilt"
    stereo_pairs: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    arm_base: str | None = None
    mast: bool = True
    arm: ArmMount | None = None

    def __post_init__(self) -> None:
        g = self.graph
        if self.base_frame not in g:
            msg = f"rig: base_frame {self.base_frame!r} is not a frame; frames: {list(g.frames)}"
            raise FrameGraphError(msg)
        if self.mast:
            self._check_mast()
        self._check_cameras()

    def _check_mast(self) -> None:
        g = self.graph
        for role, joint in (("pan_joint", self.pan_joint), ("tilt_joint", self.tilt_joint)):
            if joint not in g.joint_names:
                msg = f"rig: mast.{role} {joint!r} is not a joint; joints: {list(g.joint_names)}"
                raise FrameGraphError(msg)
        pan, tilt = g.joint(self.pan_joint), g.joint(self.tilt_joint)
        if self.pan_joint not in g.joints_on_path(self.base_frame, tilt.child):
            msg = (
                f"rig: the tilt joint {self.tilt_joint!r} must ride on the pan joint "
                f"{self.pan_joint!r} (pan's child {pan.child!r} must lie between "
                f"{self.base_frame!r} and tilt's child {tilt.child!r})"
            )
            raise FrameGraphError(msg)

    def _check_cameras(self) -> None:
        g = self.graph
        for name, model in self.cameras.items():
            if not isinstance(model, CameraModel):
                msg = f"rig: cameras.{name}: expected a CameraModel, got {type(model).__name__}"
                raise CalibrationError(msg)
            if name not in g:
                msg = f"rig: camera {name!r} has no frame of its name; frames: {list(g.frames)}"
                raise FrameGraphError(msg)
        for pair, cams in self.stereo_pairs.items():
            if len(cams) != 2 or any(c not in self.cameras for c in cams):
                msg = (
                    f"rig: stereo_pairs.{pair}: expected two camera names out of "
                    f"{sorted(self.cameras)}, got {list(cams)}"
                )
                raise CalibrationError(msg)
        if self.arm_base is not None and self.arm_base not in g:
            msg = f"rig: arm_base {self.arm_base!r} is not a frame; frames: {list(g.frames)}"
            raise FrameGraphError(msg)
        if self.arm is not None and self.arm.base_frame not in g:
            frames = list(g.frames)
            msg = f"rig: arm.base_frame {self.arm.base_frame!r} is not a frame; frames: {frames}"
            raise FrameGraphError(msg)
        object.__setattr__(self, "cameras", dict(self.cameras))
        object.__setattr__(
            self, "stereo_pairs", {k: (str(v[0]), str(v[1])) for k, v in self.stereo_pairs.items()}
        )

    # ------------------------------------------------------------------ queries
    @property
    def mast_cameras(self) -> tuple[str, ...]:
        """Cameras carried by both mast joints, in the order of :attr:`cameras` (none without
        a mast)."""
        if not self.mast:
            return ()
        need = {self.pan_joint, self.tilt_joint}
        return tuple(
            n for n in self.cameras if need <= set(self.graph.joints_on_path(self.base_frame, n))
        )

    @property
    def body_cameras(self) -> tuple[str, ...]:
        """Cameras fixed to the body (no joint between them and the base frame)."""
        return tuple(n for n in self.cameras if not self.graph.joints_on_path(self.base_frame, n))

    def check_camera(self, name: str, *, mast: bool = False) -> CameraModel:
        """The model of camera ``name``, or a :class:`CalibrationError` listing the cameras.

        With ``mast=True`` the camera must also ride on both mast joints.
        """
        if name not in self.cameras:
            msg = f"rig: no camera {name!r}; cameras: {sorted(self.cameras)}"
            raise CalibrationError(msg)
        if mast and not self.mast:
            msg = f"rig: camera {name!r} is not on a mast: this rover has no pointable mast"
            raise CalibrationError(msg)
        if mast and name not in self.mast_cameras:
            msg = (
                f"rig: camera {name!r} is not on the mast (joints {self.pan_joint!r} and "
                f"{self.tilt_joint!r}); mast cameras: {list(self.mast_cameras)}"
            )
            raise CalibrationError(msg)
        return self.cameras[name]

    def T_from_camera(
        self, name: str, frame: str | None = None, joints: Mapping[str, float] | None = None
    ) -> FloatArray:
        """``T_<frame>_from_<camera name>`` for the joint angles (rad); frame defaults to base."""
        self.check_camera(name)
        return self.graph.transform(frame or self.base_frame, name, joints=joints or {})

    def camera_in(
        self, name: str, frame: str | None = None, joints: Mapping[str, float] | None = None
    ) -> CameraModel:
        """Camera ``name``'s model expressed in ``frame`` (default: base) for the joint angles."""
        T = self.T_from_camera(name, frame, joints)
        return self.cameras[name].transformed(T, frame=frame or self.base_frame)

    def with_cameras(self, cameras: Mapping[str, CameraModel]) -> Rig:
        """A copy with some camera models replaced (same kinematics)."""
        return Rig(
            self.graph,
            {**self.cameras, **cameras},
            self.base_frame,
            self.pan_joint,
            self.tilt_joint,
            self.stereo_pairs,
            self.arm_base,
            self.mast,
            self.arm,
        )

    # ------------------------------------------------------------------ serialisation
    def to_dict(self, model_paths: Mapping[str, str]) -> dict[str, Any]:
        """The rig as plain values for a manifest; ``model_paths`` names each camera's file."""
        missing = sorted(set(self.cameras) - set(model_paths))
        if missing:
            msg = f"rig.to_dict: no model path for cameras {missing}"
            raise CalibrationError(msg)
        out: dict[str, Any] = {
            "base_frame": self.base_frame,
            "frames": self.graph.to_dict()["frames"],
            "mast": {"pan_joint": self.pan_joint, "tilt_joint": self.tilt_joint},
            "cameras": {n: {"model": model_paths[n]} for n in self.cameras},
            "stereo_pairs": {k: list(v) for k, v in self.stereo_pairs.items()},
            "arm_base": self.arm_base,
        }
        if not self.mast:
            out["mast"] = None
        if self.arm is not None:  # only then: traverses without an arm keep their bytes
            a = self.arm
            out["arm"] = {"urdf": a.urdf, "base_frame": a.base_frame, "tool_frame": a.tool_frame}
        return out

    @classmethod
    def from_dict(
        cls,
        d: Mapping[str, Any],
        *,
        load_model: Callable[[str, str], CameraModel],
        where: str = "rover",
    ) -> Rig:
        """Build a rig from :meth:`to_dict`'s layout.

        Parameters
        ----------
        d : mapping
            The ``rover`` section of a manifest. ``mast: null`` (or no ``mast`` key in a
            graph without the default ``pan`` and ``tilt`` joints) is a rover without a
            pointable mast.
        load_model : callable (camera name, model path) -> CameraModel
            Reads a camera's model file (the dataset reader resolves the path).
        where : str
            Prefix of key names in error messages (``"traverse.yaml: rover"``).
        """
        if not isinstance(d, Mapping):
            msg = f"{where}: expected a mapping, got {d!r:.80}"
            raise CalibrationError(msg)
        unknown = sorted(set(d) - _RIG_KEYS)
        if unknown:
            msg = f"{where}: unknown keys {unknown}; expected keys out of {sorted(_RIG_KEYS)}"
            raise CalibrationError(msg)
        for key in ("frames", "cameras"):
            if key not in d:
                msg = f"{where}.{key}: missing"
                raise CalibrationError(msg)
        graph = FrameGraph.from_dict({"frames": d["frames"]}, where=where)
        has_mast = d.get("mast") is not None or (
            "mast" not in d and {"pan", "tilt"} <= set(graph.joint_names)
        )
        mast = d.get("mast") or {}
        if not isinstance(mast, Mapping) or set(mast) - _MAST_KEYS:
            msg = f"{where}.mast: expected a mapping with keys {sorted(_MAST_KEYS)}, got {mast!r}"
            raise CalibrationError(msg)
        cams_in = d["cameras"]
        if not isinstance(cams_in, Mapping) or not cams_in:
            msg = f"{where}.cameras: expected a mapping of camera name to {{model: path}}"
            raise CalibrationError(msg)
        cameras: dict[str, CameraModel] = {}
        for name, entry in cams_in.items():
            if not isinstance(entry, Mapping) or not isinstance(entry.get("model"), str):
                msg = f"{where}.cameras.{name}: expected a mapping with a 'model' path"
                raise CalibrationError(msg)
            cameras[str(name)] = load_model(str(name), entry["model"])
        pairs_in = d.get("stereo_pairs") or {}
        if not isinstance(pairs_in, Mapping):
            msg = f"{where}.stereo_pairs: expected a mapping of pair name to [left, right]"
            raise CalibrationError(msg)
        pairs: dict[str, tuple[str, str]] = {}
        for k, v in pairs_in.items():
            if not isinstance(v, (list, tuple)) or len(v) != 2:
                msg = f"{where}.stereo_pairs.{k}: expected [left, right], got {v!r}"
                raise CalibrationError(msg)
            pairs[str(k)] = (str(v[0]), str(v[1]))
        arm = d.get("arm_base")
        mount = _arm_mount(d.get("arm"), arm, where)
        try:
            return cls(
                graph,
                cameras,
                str(d.get("base_frame", "rover")),
                str(mast.get("pan_joint", "pan")),
                str(mast.get("tilt_joint", "tilt")),
                pairs,
                None if arm is None else str(arm),
                has_mast,
                mount,
            )
        except (CalibrationError, FrameGraphError) as err:
            msg = str(err).replace("rig:", f"{where}:", 1)
            raise type(err)(msg) from err


def _arm_mount(d: Any, arm_base: Any, where: str) -> ArmMount | None:
    """``rover.arm`` as an :class:`ArmMount` (``base_frame`` defaults to ``arm_base``)."""
    if d is None:
        return None
    if not isinstance(d, Mapping) or set(d) - _ARM_KEYS or not isinstance(d.get("urdf"), str):
        msg = f"{where}.arm: expected a mapping with a 'urdf' path and keys {sorted(_ARM_KEYS)}"
        raise CalibrationError(msg)
    base = d.get("base_frame", arm_base)
    if not isinstance(base, str) or not base:
        msg = f"{where}.arm.base_frame: missing (and no rover.arm_base to default to)"
        raise CalibrationError(msg)
    return ArmMount(str(d["urdf"]), base, str(d.get("tool_frame", "tool")))
