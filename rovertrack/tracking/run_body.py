"""Base placement: a body camera's images, from its tracker's start at the handoff on.

Until a start is verified every image of the camera is a start attempt
(:func:`~rovertrack.tracking.handoff_start.start_body_tracker`: the mast's dense stereo
rendered into the body image and matched there; without mast stereo its range map, else the
geometric handoff); after it, each image is predicted from the
estimated rover motion, tracked and checked with the body pair
(:func:`~rovertrack.tracking.run_state.update_image`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from numpy.typing import NDArray

from rovertrack.tracking.handoff_start import start_body_tracker
from rovertrack.tracking.result import TrackResult
from rovertrack.tracking.run_state import Runner, update_image, with_total
from rovertrack.tracking.tracker import TrackerLike

if TYPE_CHECKING:
    from rovertrack.datasets import Capture

__all__ = ["BodyStream"]


class BodyStream:
    """One body camera's tracker: started at the handoff, then tracked.

    Parameters
    ----------
    run : Runner
    new_tracker : callable
        Makes the camera's tracker (asked at each start attempt; the first one made is kept).
    method : str
        The method's name, for the start's results.
    """

    def __init__(self, run: Runner, new_tracker: Callable[[], TrackerLike], method: str) -> None:
        self.run, self.new_tracker, self.method = run, new_tracker, method
        self.tracker: TrackerLike | None = None
        self.started = False
        self.last_model: Any = None
        self.last_range = math.nan

    def step(self, cap: Capture, image: NDArray[Any]) -> TrackResult:
        """A start attempt or, once started, one tracked image (its image read already)."""
        run = self.run
        if not self.started:
            made = self.new_tracker()
            self.tracker = made if self.tracker is None else self.tracker
            res, ok = start_body_tracker(run, self.tracker, cap, self.method, image=image)
            if ok:
                self.started = True
                self.last_model = run.tr.camera_model(cap, "world")
                self.last_range = run.range_to_target(self.last_model)
            return res
        assert self.tracker is not None
        up = update_image(run, self.tracker, cap, image, self.last_model, self.last_range)
        self.last_range, self.last_model = up.range_m, up.model
        return with_total(up.result, up.predict_ms)
