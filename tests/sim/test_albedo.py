"""Tests of rovertrack.sim.albedo and the scene-family rendering: photographs, mip-mapping, haze."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rovertrack.calib.rig import Rig
from rovertrack.errors import ConfigError, ShapeError
from rovertrack.geometry import apply, invert, make_T
from rovertrack.sim.albedo import PhotoTextureSet, albedo_texture, load_photos
from rovertrack.sim.render import RenderConfig, Renderer, Rendering
from rovertrack.sim.rover import default_rig
from rovertrack.sim.terrain import Terrain, TerrainConfig, make_terrain

REAL = Path(__file__).resolve().parents[3] / "shared" / "data" / "real"


def test_albedo_texture_is_zero_mean_unit_variance_and_tiles() -> None:
    rng = np.random.default_rng(0)
    # A photograph with a strong illumination gradient: the high-pass removes it.
    _, x = np.mgrid[0:300, 0:400]
    photo = 1000.0 * x / 400 + 40.0 * rng.standard_normal((300, 400))
    tex = albedo_texture(photo, rng, size=128)
    assert tex.shape == (128, 128) and tex.dtype == np.float32
    assert abs(float(tex.mean())) < 1e-3 and abs(float(tex.std()) - 1.0) < 1e-3
    # No illumination gradient left: the left and right halves have the same mean.
    assert abs(float(tex[:, :64].mean() - tex[:, 64:].mean())) < 0.1
    # Seamless: the step across the wrap is like a step inside.
    inner = float(np.abs(np.diff(tex, axis=1)).mean())
    seam = float(np.abs(tex[:, 0] - tex[:, -1]).mean())
    assert seam < 1.5 * inner


def test_albedo_texture_rejects_bad_images() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ShapeError, match="constant"):
        albedo_texture(np.full((64, 64), 7.0), rng, size=64, where="flat.png")
    with pytest.raises(ShapeError, match="at least 32"):
        albedo_texture(np.zeros((8, 8)), rng)
    with pytest.raises(ShapeError, match="power of two"):
        albedo_texture(rng.random((64, 64)), rng, size=100)


def test_load_photos_from_a_folder_and_its_errors(tmp_path: Path) -> None:
    from rovertrack.datasets.images import write_image

    with pytest.raises(ConfigError, match=r"render\.albedo_source: .*neither"):
        load_photos(str(tmp_path / "missing"))
    with pytest.raises(ConfigError, match="no image in"):
        load_photos(str(tmp_path))
    sub = tmp_path / "sub"
    sub.mkdir()
    rng = np.random.default_rng(1)
    write_image(sub / "a.png", (rng.random((80, 90)) * 4000).astype(np.uint16))
    (tmp_path / "notes.txt").write_text("not an image")
    photos = load_photos(str(tmp_path))
    assert [name for name, _ in photos] == ["sub/a.png"]
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ConfigError, match=r"bad\.png"):
        load_photos(str(tmp_path))


def test_photo_textures_are_deterministic_with_the_mean_albedo() -> None:
    a = PhotoTextureSet("skimage", 5, texel_m=0.003, soil_albedo=0.5)
    b = PhotoTextureSet("skimage", 5, texel_m=0.003, soil_albedo=0.5)
    c = PhotoTextureSet("skimage", 6, texel_m=0.003, soil_albedo=0.5)
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-5, 5, 20000), rng.uniform(-5, 5, 20000)
    va = a.ground_albedo_at(x, y, 0.0)
    np.testing.assert_array_equal(va, b.ground_albedo_at(x, y, 0.0))
    assert not np.array_equal(va, c.ground_albedo_at(x, y, 0.0))
    assert abs(float(va.mean()) - 0.5) < 0.03 and 0.05 < float(va.std()) < 0.3
    # A footprint much larger than the texture's detail averages it away.
    far = a.ground_albedo_at(x, y, 0.5)
    assert float(far.std()) < 0.5 * float(va.std())


@pytest.mark.skipif(not REAL.is_dir(), reason="../shared/data/real is not here")
def test_real_mars_frames_as_albedo() -> None:
    photos = load_photos(str(REAL))
    names = [n for n, _ in photos]
    assert any(n.lower().endswith(".img") for n in names)
    assert any(n.lower().endswith(".png") for n in names)
    tex = PhotoTextureSet(str(REAL), 3, texel_m=0.002)
    assert all(s in names for s in tex.sources)
    rng = np.random.default_rng(0)
    v = tex.ground_albedo_at(rng.uniform(-3, 3, 5000), rng.uniform(-3, 3, 5000), 0.0)
    assert np.all(np.isfinite(v)) and 0.05 < float(v.std()) < 0.3


# ------------------------------------------------------------------ rendering


@pytest.fixture(scope="module")
def flat() -> Terrain:
    """A flat, rockless field (its grid is coarse: flat needs no detail)."""
    cfg = TerrainConfig(
        size_m=40.0,
        resolution_m=0.5,
        roughness_rms_m=0.0,
        rock_abundance=0.0,
        fine_roughness_rms_m=0.0,
        far_resolution_m=1.0,
        horizon_rise_m=0.0,
    )
    return make_terrain(cfg, np.random.default_rng(0))


def _stereo_views(
    terrain: Terrain, render: RenderConfig, size: int = 160
) -> tuple[list[Rendering], list[np.ndarray], Rig]:
    """The two mast images of a rover at the origin looking 15 deg down the field."""
    rig = default_rig(mast_size=(size, size))
    T_rover = make_T(np.eye(3), [0.0, 0.0, 0.0])
    joints = {rig.pan_joint: 0.0, rig.tilt_joint: np.radians(-10.0)}
    renderer = Renderer(terrain, render)
    out, poses = [], []
    for cam in ("mast_left", "mast_right"):
        T = T_rover @ rig.T_from_camera(cam, joints=joints)
        out.append(renderer.render(rig.cameras[cam], T, rng=np.random.default_rng(1)))
        poses.append(T)
    return out, poses, rig


# (Almost) no sensor noise: shot noise ~0.5 DN, quantisation 0.3 DN rms.
def _quiet(**values: Any) -> RenderConfig:
    return RenderConfig(read_noise_dn=0.0, gain_e_per_dn=1e4, **values)


def _lr_ncc(flat: Terrain, mipmap: bool) -> float:
    """NCC between left pixels 6-12 m away and the right image where their ground lands."""
    import cv2

    cfg = _quiet(
        albedo_source="skimage", albedo_texel_m=0.002, mipmap=mipmap, sun_elevation_rad=1.2
    )
    (left, right), (T_l, T_r), rig = _stereo_views(flat, cfg)
    model = rig.cameras["mast_left"]
    h, w = left.image.shape
    v, u = np.mgrid[0:h, 0:w]
    rng_m = left.range_m.reshape(-1)
    keep = np.isfinite(rng_m) & (rng_m > 6.0) & (rng_m < 12.0)
    px = np.column_stack([u.reshape(-1), v.reshape(-1)])[keep].astype(float)
    origins, dirs = model.unproject(px)
    pts_cam = origins + rng_m[keep, None] * dirs
    pts_right = apply(invert(T_r) @ T_l, pts_cam)
    q = rig.cameras["mast_right"].project(pts_right).astype(np.float32)
    img_r = right.image.astype(np.float32)
    sampled = cv2.remap(img_r, q[:, :1], q[:, 1:], cv2.INTER_LINEAR, borderValue=np.nan)[:, 0]
    a = left.image.reshape(-1)[keep].astype(float)
    ok = np.isfinite(sampled)
    a, b = a[ok] - a[ok].mean(), sampled[ok] - sampled[ok].mean()
    return float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum()))


def test_mipmapping_makes_the_two_eyes_see_the_same_far_texture(flat: Terrain) -> None:
    """Without mip-mapping each eye aliases the 2 mm texture its own way at 6-12 m (a pixel
    covers 2-4 cm); with it both see the same low-passed albedo."""
    with_mip, without = _lr_ncc(flat, True), _lr_ncc(flat, False)
    assert with_mip > 0.9
    assert without < with_mip - 0.2


def test_haze_adds_airlight_with_range_and_lowers_far_contrast(flat: Terrain) -> None:
    cfg = _quiet(albedo_source="skimage", sun_elevation_rad=1.2)
    clear, _, _ = _stereo_views(flat, cfg)
    hazy, _, _ = _stereo_views(flat, dataclasses.replace(cfg, haze=0.3))
    r = clear[0].range_m
    i0 = clear[0].image.astype(float)
    i1 = hazy[0].image.astype(float)
    hit = np.isfinite(r)
    trans = 0.7 ** (r[hit] / 10.0)
    airlight = cfg.sky_horizon * cfg.exposure * cfg.full_scale
    np.testing.assert_allclose(i1[hit], trans * i0[hit] + (1 - trans) * airlight, atol=4.0)

    def contrast(img: np.ndarray, lo: float, hi: float) -> float:
        sel = hit & (r > lo) & (r < hi)
        return float(img[sel].std() / img[sel].mean())

    near = contrast(i1, 3.0, 5.0) / contrast(i0, 3.0, 5.0)
    far = contrast(i1, 10.0, 20.0) / contrast(i0, 10.0, 20.0)
    assert far < near < 1.0
    assert far < 0.8
