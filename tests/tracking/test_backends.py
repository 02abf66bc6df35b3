"""Tests of rovertrack.tracking.backends: the torch backend against the numpy backend.

Synthetic scenes: a smooth random texture and its copy moved by a known affine map
(``cv2.warpAffine(first, M)``: ``second(M p) = first(p)``), K targets at distinct pixels. The
numpy backend is the single-target code in a loop; the torch backend must give the same
answers within stated tolerances: pyramid levels 1e-5, template warps 1e-5, NCC statuses and
integer peaks identical with scores within 1e-4 (sub-pixel peaks 1e-3 px), Lucas-Kanade warps
within 0.01 px (float64) / 0.05 px (float32) at the template's corners.
"""

from __future__ import annotations

import builtins
import subprocess
import sys
from typing import Any

import cv2
import numpy as np
import pytest

from rovertrack.errors import ConfigError, ShapeError
from rovertrack.tracking.backends import BACKENDS, NumpyBackend, get_backend
from rovertrack.tracking.lk import make_template
from rovertrack.tracking.ncc import ncc_search
from rovertrack.tracking.pyramid import to_level

SIZE = 320
M_TRUE = np.array([[1.012, 0.006, 1.35], [-0.005, 0.992, -0.85]])
LK_TOL = {"float64": 0.01, "float32": 0.05}  # px, corner displacement between the backends


def scene(seed: int = 0, size: int = SIZE) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (0, 0), 2.0)
    img = (img - img.min()) / (img.max() - img.min())
    moved = cv2.warpAffine(img, M_TRUE, (size, size), flags=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_REFLECT)  # fmt: skip
    return img.astype(np.float32), moved.astype(np.float32)


def targets(k: int, seed: int = 1, margin: float = 40.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(margin, SIZE - margin, (k, 2))


def truth(points: np.ndarray) -> np.ndarray:
    return np.asarray((M_TRUE[:, :2] @ points.T).T + M_TRUE[:, 2])


@pytest.fixture(scope="module")
def torch_backends() -> dict[str, Any]:
    pytest.importorskip("torch")
    pytest.importorskip("kornia")
    return {dt: get_backend("torch", device="cpu", dtype=dt) for dt in ("float64", "float32")}


@pytest.fixture(scope="module")
def images() -> tuple[np.ndarray, np.ndarray]:
    return scene()


# --------------------------------------------------------------------------- selection
def test_get_backend_names() -> None:
    assert BACKENDS == ("numpy", "torch")
    assert isinstance(get_backend("numpy"), NumpyBackend)
    with pytest.raises(ConfigError, match=r"backend: expected one of numpy, torch, got 'jax'"):
        get_backend("jax")
    with pytest.raises(ConfigError, match="options of the torch backend"):
        get_backend("numpy", device="cpu")


def test_torch_backend_options(torch_backends: dict[str, Any]) -> None:
    import torch

    assert str(torch_backends["float32"].device) == "cpu"
    assert torch_backends["float64"].dtype == torch.float64
    with pytest.raises(ConfigError, match="dtype: expected one of"):
        get_backend("torch", dtype="float16")
    with pytest.raises(ConfigError, match="device: expected 'cpu', 'cuda'"):
        get_backend("torch", device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            get_backend("torch", device="cuda")
        assert str(get_backend("torch").device) == "cpu"  # the default falls back


def test_missing_torch_is_a_one_line_error(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def fake_import(name: str, *args: Any, **kwargs: Any) -> Any:
        if name.split(".")[0] in ("torch", "kornia"):
            err = ImportError(f"No module named {name!r}")
            err.name = name
            raise err
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(ConfigError) as info:
        get_backend("torch")
    msg = str(info.value)
    assert "\n" not in msg
    assert "pip install torch==2.13.0 kornia" in msg and "rovertrack[torch]" in msg


def test_numpy_path_never_imports_torch() -> None:
    code = (
        "import sys, rovertrack.tracking, rovertrack.tracking.backends as b; "
        "b.get_backend('numpy'); "
        "print(sorted(m for m in ('torch', 'kornia') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# --------------------------------------------------------------------------- pyramid
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_pyramid_matches_numpy(torch_backends: dict[str, Any], dtype: str) -> None:
    rng = np.random.default_rng(3)
    img = rng.random((301, 257)).astype(np.float32)  # odd sizes: the borders and ceil sizes
    img[10, 20] = np.nan
    mask = np.ones(img.shape, dtype=bool)
    mask[100:130, 60:90] = False
    ref_i, ref_m = NumpyBackend().pyramid(img, 4, mask=mask).numpy()
    got = torch_backends[dtype].pyramid(img, 4, mask=mask)
    assert got.levels == 4 and got.shapes == tuple(im.shape for im in ref_i)
    imgs, masks = got.numpy()
    for k in range(4):
        assert np.abs(imgs[k] - ref_i[k]).max() < 1e-5
        assert np.array_equal(masks[k], ref_m[k])
    # A ramp keeps the pixel mapping p_k = p_0 / 2**k (away from the reflected border).
    ramp = np.tile(np.arange(64, dtype=np.float32), (40, 1))
    lv = torch_backends[dtype].pyramid(ramp, 3).numpy()[0]
    assert np.allclose(lv[2][5, 2:-2], 4.0 * np.arange(2, 14), atol=1e-4)


def test_pyramid_bad_input(torch_backends: dict[str, Any]) -> None:
    b = torch_backends["float32"]
    with pytest.raises(ShapeError, match="expected a non-empty 2-D numeric image"):
        b.pyramid(np.zeros((3, 4, 5)), 2)
    with pytest.raises(ShapeError, match=r"mask: expected shape \(20, 20\)"):
        b.pyramid(np.zeros((20, 20)), 2, mask=np.ones((10, 10), bool))
    with pytest.raises(ValueError, match="levels: expected an integer >= 1"):
        b.pyramid(np.zeros((20, 20)), 0)
    with pytest.raises(ShapeError, match="too small for 4 pyramid levels"):
        b.pyramid(np.zeros((10, 10)), 4)


# --------------------------------------------------------------------------- template warps
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_warp_templates_match_cv2(torch_backends: dict[str, Any], dtype: str) -> None:
    rng = np.random.default_rng(4)
    sources = [
        cv2.GaussianBlur(rng.random((40 + i, 50 - i)).astype(np.float32), (0, 0), 1.5)
        for i in range(6)
    ]
    valid = [np.ones(s.shape, dtype=bool) for s in sources]
    valid[2][5:9, 5:9] = False
    maps = np.stack(
        [
            np.hstack([np.eye(2) * 1.04 + rng.normal(0, 0.03, (2, 2)), rng.uniform(0, 22, (2, 1))])
            for _ in sources
        ]
    )
    ref_t, ref_m = NumpyBackend().warp_templates(sources, valid, maps, 25)
    got_t, got_m = torch_backends[dtype].warp_templates(sources, valid, maps, 25)
    assert got_t.shape == (6, 25, 25) and got_t.dtype == np.float32
    assert np.abs(got_t - ref_t).max() < 1e-5
    assert np.array_equal(got_m, ref_m) and not ref_m.all()  # some samples leave a source
    same = [src[:38, :44] for src in sources]  # one shape: the stacked path
    same_valid = [v[:38, :44] for v in valid]
    ref_t, ref_m = NumpyBackend().warp_templates(same, same_valid, maps, 25)
    got_t, got_m = torch_backends[dtype].warp_templates(same, same_valid, maps, 25)
    assert np.abs(got_t - ref_t).max() < 1e-5 and np.array_equal(got_m, ref_m)
    with pytest.raises(ShapeError, match=r"maps: expected \(6, 2, 3\)"):
        torch_backends[dtype].warp_templates(sources, valid, maps[:5], 25)
    with pytest.raises(ShapeError, match=r"valid\[1\]: expected shape"):
        NumpyBackend().warp_templates(sources, [valid[0]] * 6, maps, 25)


# --------------------------------------------------------------------------- NCC
def _ncc_inputs(
    k: int, images: tuple[np.ndarray, np.ndarray], level: int = 2, h: int = 6
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray]:
    first, second = images
    pts = targets(k)
    lv1 = NumpyBackend().pyramid(first, level + 1).images[level]
    c = np.rint(to_level(pts, level)).astype(int)
    tpls = np.stack([lv1[v - h : v + h + 1, u - h : u + h + 1] for u, v in c])
    rng = np.random.default_rng(k)
    pred = to_level(truth(pts), level) + rng.normal(0.0, 0.8, (k, 2))
    return second, tpls, pred, to_level(truth(c * 2.0**level), level)


@pytest.mark.parametrize("k", [1, 8, 64])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_ncc_matches_numpy(torch_backends: dict[str, Any], images: Any, k: int, dtype: str) -> None:
    second, tpls, pred, true = _ncc_inputs(k, images)
    ref = NumpyBackend().ncc_search(NumpyBackend().pyramid(second, 3), 2, tpls, pred, (4.0, 4.0))
    b = torch_backends[dtype]
    got = b.ncc_search(b.pyramid(second, 3), 2, tpls, pred, (4.0, 4.0))
    assert [m.status for m in got] == [m.status for m in ref]
    assert sum(m.ok for m in ref) >= 0.9 * k
    for r, g in zip(ref, got, strict=True):
        assert abs(g.score - r.score) < 1e-4 or (np.isnan(g.score) and np.isnan(r.score))
        if r.ok:
            assert np.abs(g.pixel - r.pixel).max() < 1e-3
            assert np.array_equal(np.floor(g.pixel), np.floor(r.pixel))
    ok = [i for i, m in enumerate(ref) if m.ok]
    err = np.abs(np.array([ref[i].pixel for i in ok]) - true[ok]).max()
    assert err < 0.5  # level-2 pixels: against the known motion


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_ncc_masked_matches_numpy(torch_backends: dict[str, Any], images: Any, dtype: str) -> None:
    second, tpls, pred, _ = _ncc_inputs(8, images)
    mask = np.ones(second.shape, dtype=bool)
    for u, v in truth(targets(8))[::2]:  # occlude a corner of every second target
        mask[int(v) - 10 : int(v), int(u) - 10 : int(u)] = False
    tmask = np.ones(tpls.shape, dtype=bool)
    tmask[1, :3, :] = False
    tpls = tpls.copy()
    tpls[3, 0, 0] = np.nan
    ref_p = NumpyBackend().pyramid(second, 3, mask=mask)
    ref = NumpyBackend().ncc_search(ref_p, 2, tpls, pred, (4.0, 3.0), template_masks=tmask)
    b = torch_backends[dtype]
    got = b.ncc_search(b.pyramid(second, 3, mask=mask), 2, tpls, pred, (4.0, 3.0),
                       template_masks=tmask)  # fmt: skip
    assert [m.status for m in got] == [m.status for m in ref]
    for r, g in zip(ref, got, strict=True):
        if r.ok:
            assert abs(g.score - r.score) < 1e-4 and np.abs(g.pixel - r.pixel).max() < 1e-3


def test_ncc_failures_match(torch_backends: dict[str, Any], images: Any) -> None:
    second, tpls, pred, _ = _ncc_inputs(4, images)
    tpls = tpls.copy()
    tpls[0] = 0.5  # flat: no texture
    pred = pred.copy()
    pred[1] = (1.0, 1.0)  # the window's centres leave the image: outside_image with a 0 window
    args = (2, tpls, pred, np.array([[4.0, 4.0], [0.0, 0.0], [4.0, 4.0], [4.0, 4.0]]))
    ref = NumpyBackend().ncc_search(NumpyBackend().pyramid(second, 3), *args, min_score=0.99)
    b = torch_backends["float32"]
    got = b.ncc_search(b.pyramid(second, 3), *args, min_score=0.99)
    assert [m.reason for m in got] == [m.reason for m in ref]
    assert ref[0].reason == "no_texture" and ref[1].reason == "outside_image"
    assert ref[2].reason == "ncc_below_threshold"
    # The numpy backend is ncc_search itself.
    lv = NumpyBackend().pyramid(second, 3).images[2]
    one = ncc_search(lv, tpls[2], pred[2], (4.0, 4.0), image_mask=np.ones(lv.shape, bool))
    batch = NumpyBackend().ncc_search(
        NumpyBackend().pyramid(second, 3), 2, tpls[2:3], pred[2:3], (4.0, 4.0)
    )
    assert np.array_equal(one.pixel, batch[0].pixel)


@pytest.mark.parametrize("name", ["numpy", "torch"])
def test_ncc_bad_input(name: str, images: Any) -> None:
    if name == "torch":
        pytest.importorskip("torch")
    b = get_backend(name)
    second, tpls, pred, _ = _ncc_inputs(3, images)
    pyr = b.pyramid(second, 3)
    with pytest.raises(ShapeError, match=r"centres\[1\]: target \(500, 20\) is outside the 80x80"):
        b.ncc_search(pyr, 2, tpls, [pred[0], (500.0, 20.0), pred[2]], (4.0, 4.0))
    with pytest.raises(ShapeError, match=r"centres\[2\]: duplicates target 0 at"):
        b.ncc_search(pyr, 2, tpls, [pred[0], pred[1], pred[0]], (4.0, 4.0))
    with pytest.raises(ShapeError, match=r"templates: expected \(2, h, w\) templates"):
        b.ncc_search(pyr, 2, tpls, pred[:2], (4.0, 4.0))
    with pytest.raises(ShapeError, match=r"template_masks: expected shape \(3, 13, 13\)"):
        b.ncc_search(pyr, 2, tpls, pred, (4.0, 4.0), template_masks=np.ones((3, 5, 5), bool))
    with pytest.raises(ShapeError, match=r"half_sizes: expected \(3, 2\)"):
        b.ncc_search(pyr, 2, tpls, pred, [(4.0, 4.0)] * 2)
    with pytest.raises(ShapeError, match=r"level: expected a level in \[0, 2\]"):
        b.ncc_search(pyr, 3, tpls, pred, (4.0, 4.0))


# --------------------------------------------------------------------------- Lucas-Kanade
def _lk_inputs(k: int, images: Any, half: int = 10, seed: int = 5) -> tuple[Any, ...]:
    first, second = images
    pts = targets(k, seed=seed)
    templates = [make_template(first, p, half, levels=2) for p in pts]
    rng = np.random.default_rng(seed)
    true = truth(pts)
    w0 = np.stack(
        [np.hstack([np.eye(2), (true[i] + rng.normal(0.0, 0.6, 2))[:, None]]) for i in range(k)]
    )
    return second, templates, w0, true


def _corner_error(a: np.ndarray, b: np.ndarray, half: float) -> float:
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    pa = corners @ a[:, :2].T + a[:, 2]
    pb = corners @ b[:, :2].T + b[:, 2]
    return float(np.hypot(*(pa - pb).T).max())


@pytest.mark.parametrize("k", [1, 8, 64])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_lk_matches_numpy(torch_backends: dict[str, Any], images: Any, k: int, dtype: str) -> None:
    second, templates, w0, true = _lk_inputs(k, images)
    ref = NumpyBackend().track_affine(templates, NumpyBackend().pyramid(second, 2), w0)
    b = torch_backends[dtype]
    got = b.track_affine(templates, b.pyramid(second, 2), w0)
    assert [g.status for g in got] == [r.status for r in ref]
    assert sum(r.ok for r in ref) >= 0.9 * k
    for r, g in zip(ref, got, strict=True):
        assert _corner_error(g.warp, r.warp, 10.0) < LK_TOL[dtype]
        if r.ok:
            assert abs(g.zncc - r.zncc) < 1e-4 and abs(g.rms - r.rms) < 1e-4
            assert abs(g.iterations - r.iterations) <= (0 if dtype == "float64" else 2)
            # Against the known motion: the matched centre lies where M takes the template's.
            assert np.hypot(*(r.pixel - true[ref.index(r)])) < 0.05


@pytest.mark.parametrize("affine", [True, False])
def test_lk_masked_and_translation_match(
    torch_backends: dict[str, Any], images: Any, affine: bool
) -> None:
    second, templates, w0, _ = _lk_inputs(8, images, seed=6)
    mask = np.ones(second.shape, dtype=bool)
    for u, v in w0[::2, :, 2]:  # a masked strip through every second target
        mask[int(v) - 2 : int(v) + 2, int(u) - 12 : int(u) + 12] = False
    nb, b = NumpyBackend(), torch_backends["float64"]
    ref = nb.track_affine(templates, nb.pyramid(second, 2, mask=mask), w0, affine=affine)
    got = b.track_affine(templates, b.pyramid(second, 2, mask=mask), w0, affine=affine)
    assert [g.status for g in got] == [r.status for r in ref]
    assert [g.reason for g in got] == [r.reason for r in ref]
    for r, g in zip(ref, got, strict=True):
        assert _corner_error(g.warp, r.warp, 10.0) < LK_TOL["float64"]
        if not affine:
            assert np.allclose(g.warp[:, :2], np.eye(2))


def test_lk_failures_match(torch_backends: dict[str, Any], images: Any) -> None:
    first, second = images
    second_flat = second.copy()
    second_flat[:, :60] = 0.3
    pts = np.array([[100.0, 100.0], [30.0, 150.0], [200.0, 200.0]])
    flat_first = first.copy()
    flat_first[180:220, 180:220] = 0.4  # the third template has no texture
    templates = [make_template(flat_first, p, 10, levels=2) for p in pts]
    w0 = np.stack([np.hstack([np.eye(2), p[:, None]]) for p in truth(pts)])
    w0[0, :, 2] += 3.0  # beyond the step limit at the coarse level
    nb, b = NumpyBackend(), torch_backends["float64"]
    ref = nb.track_affine(templates, nb.pyramid(second_flat, 2), w0, step_limit_px=0.5)
    got = b.track_affine(templates, b.pyramid(second_flat, 2), w0, step_limit_px=0.5)
    assert [g.status for g in got] == [r.status for r in ref]
    assert [g.reason for g in got] == [r.reason for r in ref]
    assert ref[2].status == "singular" and ref[0].status != "ok"


@pytest.mark.parametrize("name", ["numpy", "torch"])
def test_lk_bad_input(name: str, images: Any) -> None:
    if name == "torch":
        pytest.importorskip("torch")
    b = get_backend(name)
    second, templates, w0, _ = _lk_inputs(3, images)
    pyr = b.pyramid(second, 2)
    bad = w0.copy()
    bad[1, :, 2] = (-5.0, 10.0)
    with pytest.raises(ShapeError, match=r"warps0\[1\]: target \(-5, 10\) is outside the 320x320"):
        b.track_affine(templates, pyr, bad)
    twice = [templates[0], templates[1], templates[0]]
    with pytest.raises(ShapeError, match=r"templates\[2\]: the same template as templates\[0\]"):
        b.track_affine(twice, pyr, w0)
    same_start = w0.copy()
    same_start[2] = same_start[0]  # two targets may start from one pixel
    assert len(b.track_affine(templates, pyr, same_start)) == 3
    with pytest.raises(ShapeError, match=r"warps0: expected \(K, 2, 3\)"):
        b.track_affine(templates, pyr, w0[:, :, :2])
    with pytest.raises(ShapeError, match="templates: expected 3 templates"):
        b.track_affine(templates[:2], pyr, w0)
    other = [templates[0], make_template(second, (100.0, 100.0), 6, levels=2), templates[2]]
    with pytest.raises(ShapeError, match=r"templates\[1\]: levels 2 and half sizes \(6, 4\)"):
        b.track_affine(other, pyr, w0)
    flip = w0.copy()
    flip[0, 0, 0] = -1.0
    with pytest.raises(ShapeError, match=r"warps0\[0\]: A must be invertible"):
        b.track_affine(templates, pyr, flip)


def test_torch_backend_takes_a_numpy_pyramid(torch_backends: dict[str, Any], images: Any) -> None:
    second, templates, w0, _ = _lk_inputs(8, images, seed=7)
    nb, b = NumpyBackend(), torch_backends["float64"]
    pyr = nb.pyramid(second, 2)
    ref = nb.track_affine(templates, pyr, w0)
    got = b.track_affine(templates, pyr, w0)  # converted to tensors on the way in
    again = b.track_affine(templates, pyr, w0)  # the stacked templates are reused
    for r, g, a in zip(ref, got, again, strict=True):
        assert _corner_error(g.warp, r.warp, 10.0) < LK_TOL["float64"]
        assert np.array_equal(g.warp, a.warp)
    stacked = b.stack(templates)
    other = [make_template(images[0], p, 6, levels=2) for p in w0[:3, :, 2]]
    b.stack(other)
    assert b.stack(templates) is stacked  # several sets stay cached
    assert b.track_affine([], pyr, np.zeros((0, 2, 3))) == []


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_ncc_windows_clipped_by_the_border(
    torch_backends: dict[str, Any], images: Any, dtype: str
) -> None:
    """Windows cut by the image's edges (no margin for the sub-pixel fit on that side)."""
    first, second = images
    lv1 = NumpyBackend().pyramid(first, 3).images[2]
    pts = np.array([[6.0, 40.0], [73.0, 30.0], [40.0, 6.0], [30.0, 73.0], [6.0, 6.0]])
    tpls = np.stack(
        [np.pad(lv1, 6, mode="reflect")[int(v) : int(v) + 13, int(u) : int(u) + 13] for u, v in pts]
    )
    pred = to_level(truth(pts * 4.0), 2)
    pred = np.clip(pred, 0.0, 79.0)
    nb, b = NumpyBackend(), torch_backends[dtype]
    ref = nb.ncc_search(nb.pyramid(second, 3), 2, tpls, pred, (5.0, 5.0), min_score=0.3)
    got = b.ncc_search(b.pyramid(second, 3), 2, tpls, pred, (5.0, 5.0), min_score=0.3)
    assert [m.reason for m in got] == [m.reason for m in ref]
    assert sum(m.ok for m in ref) >= 3
    for r, g in zip(ref, got, strict=True):
        if r.ok:
            assert abs(g.score - r.score) < 1e-4 and np.abs(g.pixel - r.pixel).max() < 1e-3


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_template_sets_merged_match_numpy(
    torch_backends: dict[str, Any], images: Any, dtype: str
) -> None:
    """The tracker's template sizes in one batch (padded) give each size's own answers."""
    first, _ = images
    second, templates, w0, _ = _lk_inputs(8, images, seed=8)
    sets = [templates] + [
        [make_template(first, c, h, levels=2) for c in (t.centre for t in templates)]
        for h in (6, 8)
    ]
    nb, b = NumpyBackend(), torch_backends[dtype]
    ref = nb.track_affine_sets(sets, nb.pyramid(second, 2), w0)
    pyr = b.pyramid(second, 2)
    merged = b.track_affine_sets(sets, pyr, w0, merge=True)
    separate = b.track_affine_sets(sets, pyr, w0, merge=False)
    assert [len(r) for r in merged] == [8, 8, 8]
    for rs, ms, ss, tpls in zip(ref, merged, separate, sets, strict=True):
        half = tpls[0].half_sizes[0]
        assert [m.status for m in ms] == [r.status for r in rs]
        for r, m, s in zip(rs, ms, ss, strict=True):
            assert _corner_error(m.warp, r.warp, half) < LK_TOL[dtype]
            assert _corner_error(m.warp, s.warp, half) < 1e-6
            assert m.iterations == s.iterations
    two_levels = templates[:2]
    one_level = [make_template(first, t.centre, 6, levels=1) for t in two_levels]
    with pytest.raises(ShapeError, match=r"sets\[1\]: 1 levels, sets\[0\] has 2"):
        b.track_affine_sets([two_levels, one_level], pyr, w0[:2])
