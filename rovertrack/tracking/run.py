"""Track the designated target through a traverse: the stages of a run, in order.

:func:`track_traverse` (or :func:`iter_track_traverse`, one result at a time) runs a tracker
(``"rovertrack"`` or a baseline of :mod:`rovertrack.tracking.baselines`) over the images of a
:class:`~rovertrack.datasets.Traverse` as the rover would have, one
:class:`~rovertrack.tracking.result.TrackResult` per image of the tracked cameras:

1. **designation** of the pixel in 3D (:mod:`~rovertrack.tracking.run_designation`);
2. **mast approach** (:mod:`~rovertrack.tracking.run_approach`): each image predicted from the
   3D target, the pose estimate and the joint angles, tracked, and checked in 3D with the
   stereo partner (:mod:`~rovertrack.tracking.run_state`: a rejected answer is a
   ``"fallback"`` at the prediction, ``"check_3d_failed"``; only verified ``"tracked"``
   answers move the 3D target);
3. **near the rock** (:mod:`~rovertrack.tracking.run_near`): the approach tracked again once
   with the near relief, and the answers corrected for their chain's relief;
4. **body cameras** (:mod:`~rovertrack.tracking.run_body`): each left camera of a body pair
   started at the handoff (:mod:`~rovertrack.tracking.handoff_start`), then tracked through
   base placement.

Without a stereo partner the designation is made from one camera and a range source and the
steps that need the partner are skipped (:func:`checks_skipped`); on a rover without a mast the
designation camera is a body camera, tracked from the designation on.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

from rovertrack.errors import ConfigError, DatasetError, ShapeError
from rovertrack.tracking.params import TrackerParams
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run_approach import ApproachStream
from rovertrack.tracking.run_body import BodyStream
from rovertrack.tracking.run_designation import designate, designated_result, designation_source
from rovertrack.tracking.run_state import Runner, Target, partner, read_image
from rovertrack.tracking.tracker import Tracker, TrackerLike

if TYPE_CHECKING:
    from rovertrack.datasets import Traverse
    from rovertrack.datasets.schema import RangeSpec

__all__ = ["checks_skipped", "iter_track_traverse", "make_method", "track_traverse"]


def make_method(method: str, params: TrackerParams) -> TrackerLike:
    """A new tracker: ``"rovertrack"`` itself, any other name from the baselines' registry.

    Raises
    ------
    ConfigError
        For an unknown name, listing the available methods (only ``rovertrack`` when the
        baselines module is missing).
    """
    if method == "rovertrack":
        return Tracker(params, method_name="rovertrack")
    try:
        from rovertrack.tracking import baselines
    except ImportError as err:
        msg = f"unknown tracking method {method!r}; available: rovertrack (no baselines: {err})"
        raise ConfigError(msg) from err
    tracker: TrackerLike = baselines.make_tracker(method, params)
    return tracker


def iter_track_traverse(
    traverse: Traverse,
    *,
    method: str = "rovertrack",
    params: TrackerParams | None = None,
    joint_sigma_rad: float = 0.012,
    camera_streams: Sequence[str] | None = None,
    check_3d: bool | None = None,
    range_source: RangeSpec | None = None,
) -> Iterator[TrackResult]:
    """Track the designated target through every image of the tracked cameras, one result at
    a time (as each image is done).

    An image that cannot be read (missing or corrupt file) gives a ``"missing_image"`` result
    whose reason names the file; the tracker's state is kept and the next image goes on.

    Parameters
    ----------
    traverse : Traverse
        With a designation in the left camera of a stereo pair.
    method : str
        ``"rovertrack"`` or a baseline name (:data:`rovertrack.tracking.baselines.METHODS`).
    params : TrackerParams, optional
        Also given to the baselines (they use the keys they share with it).
    joint_sigma_rad : float
        Pointing accuracy of the mast head per joint, radians (prediction and 3D covariances).
    camera_streams : sequence of str, optional
        Cameras to track: the designation camera and any left cameras of body stereo pairs.
        Default: the designation camera and the left camera of every body pair.
    check_3d : bool, optional
        Whether the 3D check may reject answers; default True for ``"rovertrack"``, False for
        the baselines.
    range_source : RangeSpec, optional
        Designate from the designation camera alone with this range source
        (:mod:`rovertrack.pointing.one_camera`); default: the manifest's
        ``designation.range``, else stereo with the camera's partner, else the capture's
        range map. Without a partner the designation camera's answers get no 3D check, no
        rerun near the rock and no relief correction, and the body cameras no image handoff
        (:func:`checks_skipped` lists them).

    Yields
    ------
    TrackResult
        In frame order: the designation image (``"designated"``), then one per image of each
        tracked camera.

    Raises
    ------
    DatasetError
        No designation, or a designation camera with neither a stereo partner nor a range
        source.
    ConfigError
        Unknown method or camera stream, a bad range source.
    """
    params = TrackerParams() if params is None else params
    if not (math.isfinite(joint_sigma_rad) and joint_sigma_rad >= 0):
        msg = f"joint_sigma_rad: expected a number >= 0, got {joint_sigma_rad!r}"
        raise ShapeError(msg)
    tr, rig = traverse, traverse.rig
    des = tr.designation
    if des is None:
        msg = f"{tr.path}: the traverse has no designation to track"
        raise DatasetError(msg)
    spec = designation_source(tr, range_source)
    stereo_des = partner(tr, des.camera) is not None
    mast_des = des.camera in rig.mast_cameras  # else a rover without a mast: body cameras only
    body = [left for left, _ in rig.stereo_pairs.values() if left in rig.body_cameras]
    body = [c for c in body if c != des.camera]
    streams = [des.camera, *body] if camera_streams is None else list(camera_streams)
    allowed = {des.camera, *body}
    bad = [c for c in streams if c not in allowed]
    if bad or des.camera not in streams:
        msg = (
            f"camera_streams: expected the designation camera {des.camera!r} and any of "
            f"{sorted(body)}, got {streams}"
        )
        raise ConfigError(msg)
    run = Runner(
        tr, params, joint_sigma_rad, method == "rovertrack" if check_3d is None else bool(check_3d)
    )

    cap0 = tr.capture(des.frame, des.camera)
    pixel0 = np.asarray(des.pixel, dtype=np.float64)
    later = sorted(
        (c for c in tr.captures if c.camera in streams and c.frame > des.frame),
        key=lambda c: (c.frame, streams.index(c.camera)),
    )
    image0, problem = read_image(tr, cap0)
    if image0 is None:
        first = TrackResult.create(
            frame=cap0.frame,
            camera=cap0.camera,
            method=method,
            status="missing_image",
            reason=problem,
            predicted_pixel=pixel0,
        )
        d0 = None
    else:
        d0 = designate(run, cap0, pixel0, image0, spec)
        first = designated_result(cap0, pixel0, method, d0)
    yield first
    if d0 is None or not d0.ok:
        reason = "designation_failed:missing_image" if image0 is None else first.reason
        for c in later:
            yield TrackResult.create(
                frame=c.frame, camera=c.camera, method=method, status="lost", reason=reason
            )
        return
    run.target = Target(
        np.asarray(d0.point_world), np.asarray(d0.cov_world), cap0.pose_cov_est, cap0, pixel0
    )
    assert image0 is not None
    start = (cap0, image0, pixel0)
    approach = ApproachStream(
        run, make_method(method, params), start, mast=mast_des, stereo=stereo_des
    )
    bodies = {
        c: BodyStream(run, lambda: make_method(method, params), method)
        for c in streams
        if c != des.camera
    }
    for cap in later:
        image, problem = read_image(tr, cap)
        if image is None:
            yield TrackResult.create(
                frame=cap.frame,
                camera=cap.camera,
                method=method,
                status="missing_image",
                reason=problem,
            )
            continue
        if cap.camera == des.camera:
            yield approach.step(cap, image)
        else:
            yield bodies[cap.camera].step(cap, image)


def checks_skipped(traverse: Traverse, range_source: RangeSpec | None = None) -> list[str]:
    """What :func:`iter_track_traverse` cannot check on this traverse, one line each.

    Empty for a designation camera with a stereo partner on a mast (every check runs).

    Raises
    ------
    DatasetError
        As :func:`iter_track_traverse` (no designation, no range source).
    """
    tr, rig = traverse, traverse.rig
    des = tr.designation
    if des is None:
        msg = f"{tr.path}: the traverse has no designation to track"
        raise DatasetError(msg)
    spec = designation_source(tr, range_source)
    cam = des.camera
    out: list[str] = []
    if spec is not None:
        out.append(f"stereo_designation: designated in {cam} from {spec.describe()}")
    if partner(tr, cam) is None:
        why = f"no stereo partner for {cam}"
        out += [
            f"3d_check: {why} (its answers are not verified; the 3D target stays where "
            "it was designated until the body cameras' handoff re-locates it)",
            f"relief_rerun: {why}",
            f"relief_correction: {why}",
        ]
        body = [left for left, _ in rig.stereo_pairs.values() if left in rig.body_cameras]
        if cam in rig.mast_cameras and body:
            out.append(
                f"handoff_image: {why} (no mast stereo to render into {body}: the mast range "
                "map is rendered where its capture has one, else the geometric handoff is used)"
            )
    if not rig.mast:
        out.append(
            f"mast_pointing: the rover has no pointable mast (tracked in the body cameras "
            f"from {cam}; no handoff)"
        )
    elif cam not in rig.mast_cameras:
        out.append(f"relief_rerun: {cam} is a body camera (no mast approach)")
    return out


def track_traverse(
    traverse: Traverse,
    *,
    method: str = "rovertrack",
    params: TrackerParams | None = None,
    joint_sigma_rad: float = 0.012,
    camera_streams: Sequence[str] | None = None,
    check_3d: bool | None = None,
    range_source: RangeSpec | None = None,
) -> list[TrackResult]:
    """All of :func:`iter_track_traverse`'s results, in frame order (same arguments)."""
    return list(
        iter_track_traverse(
            traverse,
            method=method,
            params=params,
            joint_sigma_rad=joint_sigma_rad,
            camera_streams=camera_streams,
            check_3d=check_3d,
            range_source=range_source,
        )
    )
