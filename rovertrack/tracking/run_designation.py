"""The designation stage of a run: the designated pixel located in 3D.

By stereo with the designation camera's partner (:meth:`Runner.measure
<rovertrack.tracking.run_state.Runner.measure>`: :func:`~rovertrack.pointing.designate` plus
the mast head's pointing accuracy, :func:`~rovertrack.pointing.with_joint_uncertainty`), or
without a partner from one camera and a range source (the capture's range map, a terrain mesh
or DEM, a stated range: :mod:`rovertrack.pointing.one_camera`). :func:`designation_source`
says which, :func:`designate` measures, :func:`designated_result` is the first result.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import DatasetError
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run_state import Runner, joints_of, partner

if TYPE_CHECKING:
    from rovertrack.datasets import Capture, Traverse
    from rovertrack.datasets.schema import RangeSpec
    from rovertrack.pointing import Designation3D

__all__ = ["designate", "designated_result", "designation_source"]


def designation_source(tr: Traverse, given: RangeSpec | None) -> RangeSpec | None:
    """The range source of the designation (None: stereo with the partner).

    Raises
    ------
    DatasetError
        The designation camera has neither a partner nor a range source.
    """
    from rovertrack.pointing.one_camera import range_source_for

    des = tr.designation
    assert des is not None
    cap = tr.capture(des.frame, des.camera)
    if given is None and des.range is None and partner(tr, des.camera) is not None:
        return None
    spec = range_source_for(tr, cap, given)
    if spec is None:
        msg = (
            f"{tr.path}: designation camera {des.camera!r} has no stereo partner and no range "
            "source: give designation.range in the manifest, a depth column for its capture, "
            "or --range-m R --range-sigma-m S, --mesh FILE or --dem FILE"
        )
        raise DatasetError(msg)
    return spec


def designate(
    run: Runner, cap: Capture, pixel: FloatArray, image: NDArray[Any], spec: RangeSpec | None
) -> Designation3D | None:
    """The designation: by stereo (``spec`` None), else from one camera and ``spec``
    (:func:`~rovertrack.pointing.one_camera.designate_one_camera`), with the mast head's
    joint uncertainty for a mast camera."""
    from rovertrack.pointing import with_joint_uncertainty
    from rovertrack.pointing.one_camera import designate_one_camera

    if spec is None:
        return run.measure(cap, pixel, image)[0]
    d = designate_one_camera(run.tr, cap, pixel, spec)
    joints = joints_of(run.tr, cap)
    if joints is not None and d.ok:
        d = with_joint_uncertainty(
            d, run.tr.rig, cap.camera, joints, run.joint_cov,
            T_world_from_rover=cap.T_world_from_rover_est,
        )  # fmt: skip
    return d


def designated_result(
    cap: Capture, pixel: FloatArray, method: str, d: Designation3D | None
) -> TrackResult:
    """The designation image's result: ``"designated"`` at ``pixel``, or ``"lost"`` with
    ``designation_failed:WHY``."""
    ok = d is not None and d.ok
    return TrackResult.create(
        frame=cap.frame,
        camera=cap.camera,
        method=method,
        status="tracked" if ok else "lost",
        reason="designated" if ok else f"designation_failed:{'none' if d is None else d.reason}",
        pixel=pixel if ok else None,
        warp=np.hstack([np.eye(2), pixel[:, None]]) if ok else None,
        predicted_pixel=pixel,
        point_world=None if d is None else d.point_world,
        check_3d_m=0.0 if ok else math.nan,
    )
