"""The handoff at a stop of a simulated traverse (rovertrack/handoff/handoff.py, core.py)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from rovertrack.datasets import Traverse
from rovertrack.errors import ConfigError, DatasetError
from rovertrack.handoff import handoff as handoff_module
from rovertrack.handoff.calib_error import with_body_extrinsic_error
from rovertrack.handoff.core import image_handoff
from rovertrack.handoff.handoff import handoff
from rovertrack.handoff.stereo import StereoCloud


@pytest.mark.parametrize("seed", [1, 2])
def test_image_handoff_sees_through_a_calibration_error(
    small: Traverse, handoff_stop: int, seed: int
) -> None:
    bad = with_body_extrinsic_error(small, angle_deg=1.0, translation_m=0.02, seed=seed)
    geo = handoff(bad, handoff_stop, method="geometric")
    img = handoff(bad, handoff_stop, method="image")
    assert geo.ok and img.ok, (geo.reason, img.reason)
    assert geo.error_px > 2.0  # px at 256 px: what the logged extrinsic gets wrong
    assert img.error_px < 1.0 and img.error_px < 0.25 * geo.error_px  # px
    assert np.allclose(img.prior_pixel, geo.pixel)
    assert img.synthetic is not None and img.synthetic.coverage > 0.01
    assert img.notes == "mast_pixel=truth" and img.camera == "hazcam_front_left"
    assert {"designate", "stereo", "render", "match", "total"} <= set(img.timings_ms)
    assert img.score > 0.8
    json.dumps(img.to_dict(), allow_nan=False)


def test_without_error_the_image_handoff_is_sub_pixel(small: Traverse, handoff_stop: int) -> None:
    r = handoff(small, handoff_stop, method="image")
    assert r.ok and r.error_px < 0.5  # px


@pytest.mark.parametrize("method", ["registration", "combined"])
def test_registration_methods_give_a_result(
    small: Traverse, handoff_stop: int, method: str
) -> None:
    bad = with_body_extrinsic_error(small, seed=1)
    r = handoff(bad, handoff_stop, method=method)
    if r.ok:
        assert math.isfinite(r.error_px)
        if method == "combined":
            assert r.error_px < 1.0
    else:
        assert r.reason  # a failed registration says why
    json.dumps(r.to_dict(), allow_nan=False)


def test_a_missing_stereo_partner_is_a_result(
    small: Traverse, handoff_stop: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = Traverse.image

    def image(self: Traverse, capture: Any, **kw: Any) -> Any:
        cap = self._get(capture)
        if cap.camera == "mast_right":
            msg = f"{self.where(cap)}: image: file not found"
            raise DatasetError(msg)
        return real(self, capture, **kw)

    monkeypatch.setattr(Traverse, "image", image)
    r = handoff(small, handoff_stop)
    assert (r.status, r.reason) == ("failed", "no_stereo_partner") and np.isnan(r.pixel).all()


def test_all_invalid_disparity_is_a_result(
    small: Traverse, handoff_stop: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_disparity(*a: Any, **k: Any) -> StereoCloud:
        e = np.zeros(0)
        return StereoCloud("failed", "all_invalid_disparity", e.reshape(0, 3),
                           e.astype(np.float32), e.reshape(0, 2), e.astype(bool),
                           np.zeros((0, 0), np.float32), (0, 0, 0, 0))  # fmt: skip

    monkeypatch.setattr(handoff_module, "dense_stereo", no_disparity)
    r = handoff(small, handoff_stop)
    assert (r.status, r.reason) == ("failed", "all_invalid_disparity")
    assert np.all(np.isfinite(r.prior_pixel))  # the geometric prior is still reported


def test_empty_overlap_is_a_result(small: Traverse, handoff_stop: int) -> None:
    cap = next(
        c for c in small.captures if c.stop == handoff_stop and c.camera == "hazcam_front_left"
    )
    model = small.camera_model(cap, "rover")
    behind = np.array([[-5.0, 0.0, -1.0], [-5.0, 0.1, -1.0]])  # behind the rover
    r = image_handoff(behind, np.ones(2), model, small.image(cap), [1.0, 0.0, 0.0],
                      [128.0, 128.0], (10.0, 10.0))  # fmt: skip
    assert r.match.status == "failed" and r.match.reason == "empty_overlap"


def test_bad_requests_raise(small: Traverse, handoff_stop: int) -> None:
    with pytest.raises(ConfigError, match="method: expected one of image, geometric"):
        handoff(small, handoff_stop, method="icp")
    with pytest.raises(DatasetError, match="no captures at stop 999"):
        handoff(small, 999)
    with pytest.raises(ConfigError, match="camera: expected a body camera"):
        handoff(small, handoff_stop, camera="mast_left")


def test_a_stop_without_a_body_image_is_a_result(small: Traverse) -> None:
    first = min(c.stop for c in small.captures)
    r = handoff(small, first)
    assert (r.status, r.reason) == ("failed", "no_body_image_at_stop")
