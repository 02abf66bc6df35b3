"""The mast approach: the designation camera's images after the designation.

Each image is predicted from the current 3D target, tracked and checked in 3D
(:func:`~rovertrack.tracking.run_state.update_image`). Near the rock our tracker's chain is
tracked again once with the near relief and its answers corrected for the relief their chain
left (:mod:`rovertrack.tracking.run_near`); for that the stream keeps the images so far and
the models of the chain's anchors (the images where the templates were cut).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from numpy.typing import NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run_near import Step, relief_corrected, rerun_near
from rovertrack.tracking.run_state import Runner, Update, join_notes, update_image, with_total
from rovertrack.tracking.tracker import Tracker, TrackerLike

if TYPE_CHECKING:
    from rovertrack.datasets import Capture

__all__ = ["ApproachStream"]


class ApproachStream:
    """The designation camera's tracker, started at the designation, and its approach.

    Parameters
    ----------
    run : Runner
        With the 3D target of the designation.
    tracker : TrackerLike
        A new tracker; started here at ``start`` (the designation's capture, image and pixel).
    mast : bool
        Whether the designation camera is a mast camera (the stages near the rock run only
        on a mast approach; on a rover without a mast the stream is a body camera's).
    stereo : bool
        Whether it has a stereo partner (the near stages need one).
    """

    def __init__(
        self,
        run: Runner,
        tracker: TrackerLike,
        start: tuple[Capture, NDArray[Any], FloatArray],
        *,
        mast: bool,
        stereo: bool,
    ) -> None:
        cap0, image0, pixel0 = start
        if isinstance(tracker, Tracker):
            tracker.start(image0, pixel0, geometry=run.view(cap0, image0))
        else:
            tracker.start(image0, pixel0)
        self.run, self.tracker, self.start, self.mast = run, tracker, start, mast
        self.last_model: Any = run.tr.camera_model(cap0, "world")
        self.last_range = run.range_to_target(self.last_model)
        # The anchors' world models (for the relief correction) and the model of the last
        # tracked image (where a retry re-anchors: "reanchored_previous").
        self.anchors: list[Any] = [self.last_model]
        self.last_tracked_model: Any = self.last_model
        # The images so far, for the rerun with the near relief (until it has run).
        self.history: list[Step] = []
        self.relief = isinstance(tracker, Tracker) and mast and stereo
        self.rerun_range = run.params.relief_rerun_range_m if self.relief else 0.0

    def step(self, cap: Capture, image: NDArray[Any]) -> TrackResult:
        """Track one later image of the designation camera (its image read already)."""
        up = update_image(self.run, self.tracker, cap, image, self.last_model, self.last_range)
        self.last_range, self.last_model = up.range_m, up.model
        res = up.result
        if isinstance(self.tracker, Tracker) and self.mast:
            res = self._near_rock(cap, image, up)
        return with_total(res, up.predict_ms)

    def _near_rock(self, cap: Capture, image: NDArray[Any], up: Update) -> TrackResult:
        """The rerun (once, at the first near image) and the relief correction of ``up``."""
        run = self.run
        res, rng, model, lk_tracked = up.result, up.range_m, up.model, up.lk_tracked
        assert up.warp is not None  # our tracker gets the expected warp
        step = Step(cap, model, up.pred, up.scale, up.warp, up.target_before, res)
        if self.rerun_range > 0 and res.status == "tracked" and 0 < rng <= self.rerun_range:
            self.rerun_range = 0.0  # once
            got = rerun_near(run, self.start, self.history, step, image)
            if isinstance(got, str):
                res = dataclasses.replace(res, reason=join_notes(res.reason, got))
            else:
                self.tracker, self.anchors, self.last_tracked_model, res = got
                lk_tracked = True
        if self.rerun_range > 0:
            self.history.append(step)
        notes = res.reason.split("+")
        if "reanchored_previous" in notes:
            self.anchors.append(self.last_tracked_model)
        limit = run.params.relief_correction_max_range_m
        if res.status == "tracked" and 0 < rng <= limit and self.relief:
            res = relief_corrected(run, res, cap, image, self.anchors, model, rng)
        if "reanchored" in notes:
            self.anchors.append(model)
        if lk_tracked and res.reason != "check_3d_failed":  # as the tracker counts it
            self.last_tracked_model = model
        return res
