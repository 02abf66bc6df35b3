"""Ground and rock albedo from photographs a user points at (or scikit-image's offline ones).

:class:`PhotoTextureSet` is the renderer's texture when ``render.albedo_source`` is not
``builtin``: ``skimage`` takes the regolith-like photographs scikit-image ships (``moon``,
``gravel``; no download), a folder takes every PNG / TIFF / PDS3 IMG image in it and its
subfolders (:func:`rovertrack.datasets.images.read_image`). Each photograph is made a texture by
:func:`albedo_texture`: the most homogeneous square window (no sky, no hardware), reduced to a
power of two, high-passed and contrast-normalised (less a large Gaussian blur, divided by the
local standard deviation: illumination gradients and shading go), softly clipped, and blended
seamlessly with itself shifted by half a period (:func:`~rovertrack.sim.texture.tileable`).

The ground adds two such textures (``texel_m`` and 6.3 ``texel_m`` per texel, rotated and
shifted per ``seed``, the finer one's contrast varied by smooth noise), a procedural grain of
0.6 mm texels (detail where a view comes closer than a texel per pixel) and a slow albedo
variation; rocks use a third photograph and the grain by triplanar mapping. Sampling is
trilinear from mip pyramids chosen by each pixel's footprint (distance x pixel angle /
sqrt(cos incidence): :class:`~rovertrack.sim.texture.Mipmap`), so both eyes of a stereo pair see
the same low-passed texture, not their own aliasing.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.errors import ConfigError, DatasetError, ShapeError
from rovertrack.sim._checks import check_number
from rovertrack.sim.texture import F32, Mipmap, TextureSet, _noise, _Planar, tileable

__all__ = ["PhotoTextureSet", "albedo_texture", "load_photos"]

_SIZE = 512  # texels per side of each texture (a power of two)
_GROUND_CONTRAST = (0.35, 0.15)  # the finer and the coarser ground layer
_SECOND_SCALE = 6.3  # the coarser ground layer's texel over the finer one's
_LARGE_CONTRAST = 0.08
_BLEND_TILE_M = 17.0
_GRAIN_TEXEL_M = 0.0006  # procedural grain: 0.6 mm texels, a 15 cm period
_GRAIN_CONTRAST = 0.10
_SKIMAGE = ("moon", "gravel")


def _grey(image: ArrayLike, where: str) -> NDArray[np.float32]:
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 3:
        img = img.mean(axis=2)
    if img.ndim != 2 or min(img.shape) < 32:
        msg = f"{where}: expected a grey or colour image of at least 32 x 32, got shape {img.shape}"
        raise ShapeError(msg)
    return np.where(np.isfinite(img), img, 0.0).astype(np.float32)


def _window(img: NDArray[np.float32], rng: np.random.Generator) -> NDArray[np.float32]:
    """A square window of half the image's smaller side where the texture is homogeneous.

    Each of 7 x 7 candidate windows is scored by the fraction of its pixels that look like the
    image's typical ground: local standard deviation and local mean both within a factor 1.6
    of the image's medians (sky, hardware and its edges fall outside), not saturated. One of the
    windows that score within 5 % of the best is drawn from ``rng`` (a per-seed offset).
    """
    import cv2

    h, w = img.shape
    s = max(32, min(h, w) // 2)
    blur = cv2.GaussianBlur(img, (0, 0), 4.0)
    local = np.sqrt(np.maximum(cv2.GaussianBlur(img * img, (0, 0), 4.0) - blur * blur, 0.0))
    mean = cv2.GaussianBlur(img, (0, 0), 16.0)
    med_s, med_m = float(np.median(local)), float(np.median(mean))
    lo, hi = float(img.min()), float(img.max())
    ok = (local > med_s / 1.6) & (local < 1.6 * med_s) & (img > lo) & (img < hi)
    if med_m > 0:
        ok &= (mean > med_m / 1.6) & (mean < 1.6 * med_m)
    cands = []
    for y0 in np.linspace(0, h - s, 7).astype(int):
        for x0 in np.linspace(0, w - s, 7).astype(int):
            cands.append((float(ok[y0 : y0 + s, x0 : x0 + s].mean()), int(y0), int(x0)))
    best = max(c[0] for c in cands)
    good = [c for c in cands if c[0] >= 0.95 * best]
    _, y0, x0 = good[int(rng.integers(len(good)))]
    return img[y0 : y0 + s, x0 : x0 + s]


def albedo_texture(
    image: ArrayLike, rng: np.random.Generator, *, size: int = _SIZE, where: str = "image"
) -> F32:
    """A zero-mean, unit-variance, seamlessly tiling albedo texture from one photograph.

    Parameters
    ----------
    image : (h, w) or (h, w, C) array_like
        Any photograph (integer or float values); colour is averaged to grey.
    rng : numpy.random.Generator
        Picks the window among the homogeneous ones (:func:`_window`).
    size : int
        Side of the result, a power of two (or the largest power of two within the window
        when that is smaller: a photograph is never magnified).
    where : str
        Names the image in errors.

    Returns
    -------
    texture : (n, n) ndarray of float32, n <= size
    """
    import cv2

    if size < 2 or size & (size - 1):
        msg = f"size: expected a power of two >= 2, got {size}"
        raise ShapeError(msg)
    img = _window(_grey(image, where), rng)
    # Never magnified: a window smaller than ``size`` gives the largest power of two inside it.
    size = min(size, 1 << (img.shape[0].bit_length() - 1))
    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)
    # High-pass and contrast normalisation: shading and illumination gradients removed.
    sigma = size / 16.0
    img = img - cv2.GaussianBlur(img, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    local = np.sqrt(cv2.GaussianBlur(img * img, (0, 0), 2.0 * sigma, borderType=cv2.BORDER_REFLECT))
    # The floor keeps smooth areas (8-bit steps, sky) from being amplified into noise.
    floor = max(0.5 * float(np.median(local)), 1e-6)
    img = (img / np.maximum(local, floor)).astype(np.float32)
    if float(img.std()) < 1e-6:
        msg = f"{where}: has no texture (a constant image)"
        raise ShapeError(msg)
    out = tileable(img, highpass_px=size / 8.0)
    out = np.tanh(out / 2.5) * 2.5  # rare extremes (specular glints, shadows) softly clipped
    return ((out - out.mean()) / max(float(out.std()), 1e-12)).astype(np.float32)


@cache
def _skimage_photo(name: str) -> NDArray[np.float32]:
    from skimage import data

    return np.asarray(getattr(data, name)(), dtype=np.float32)


def load_photos(source: str) -> list[tuple[str, NDArray[np.float32]]]:
    """The photographs of an albedo source: ``skimage`` or a folder of images.

    Returns
    -------
    list of (name, (h, w) float32 image), sorted by name

    Raises
    ------
    ConfigError
        Naming ``render.albedo_source``: no such folder, no readable image in it, or an
        image that cannot be read (with the reader's one-line message).
    """
    if source == "skimage":
        return [(name, _skimage_photo(name)) for name in _SKIMAGE]
    from rovertrack.datasets.images import IMAGE_EXTENSIONS, read_image

    folder = Path(source).expanduser()
    if not folder.is_dir():
        msg = f"render.albedo_source: {source!r} is neither 'builtin', 'skimage' nor a folder"
        raise ConfigError(msg)
    files = sorted(
        p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS
    )
    if not files:
        msg = (
            f"render.albedo_source: no image in {folder} (expected files ending in "
            f"{' '.join(IMAGE_EXTENSIONS)})"
        )
        raise ConfigError(msg)
    photos = []
    for p in files:
        try:
            photos.append((str(p.relative_to(folder)), _grey(read_image(p), str(p))))
        except (DatasetError, ShapeError) as err:
            msg = f"render.albedo_source: {err}"
            raise ConfigError(msg) from err
    return photos


class PhotoTextureSet(TextureSet):
    """Ground and rock albedo from photographs, deterministic from ``seed``.

    Parameters
    ----------
    source : str
        ``skimage`` or a folder of images (:func:`load_photos`).
    seed : int
        Picks the photographs of the two ground layers and the rocks, their windows, rotations
        and offsets, and the blend noise.
    texel_m : float
        Metres per texel of the finer ground layer and of the rocks.
    soil_albedo, rock_albedo, contrast : float
        As for :class:`~rovertrack.sim.texture.TextureSet`.
    """

    def __init__(
        self,
        source: str,
        seed: int = 0,
        *,
        texel_m: float = 0.003,
        soil_albedo: float = 0.55,
        rock_albedo: float = 0.65,
        contrast: float = 1.0,
    ) -> None:
        self.mean_soil_albedo = check_number("soil_albedo", soil_albedo, low=0.0, high=1.0)
        self.mean_rock_albedo = check_number("rock_albedo", rock_albedo, low=0.0, high=1.0)
        self.contrast = check_number("contrast", contrast, low=0.0)
        texel = check_number("texel_m", texel_m, low=0.0, low_open=True)
        rng = np.random.default_rng(seed)
        photos = load_photos(source)
        picks = rng.permutation(max(3, len(photos)))[:3] % len(photos)
        self.sources = tuple(photos[int(i)][0] for i in picks)
        tex = [albedo_texture(photos[int(i)][1], rng, where=photos[int(i)][0]) for i in picks]
        self._layers = []
        for k, scale in enumerate((1.0, _SECOND_SCALE)):
            mip = Mipmap(tex[k], texel * scale)
            angle = float(rng.uniform(0.0, 2.0 * np.pi))
            period = mip.period_m
            self._layers.append(
                _Planar(mip, angle, rng.uniform(0.0, period, 2), _GROUND_CONTRAST[k])
            )
        blend = Mipmap(_noise(rng, 128, (5.0,), 2), _BLEND_TILE_M / 128)
        self._blend = _Planar(blend, float(rng.uniform(0, np.pi)), rng.uniform(0, 17.0, 2), 1.0)
        self._rock = Mipmap(tex[2], texel)
        self._rock_log2_texel = np.float32(np.log2(self._rock.texel_m))
        # Grain finer than the photographs' texels, for views closer than a texel per pixel.
        grain = Mipmap(_noise(rng, 256, (0.6, 1.5), 1), _GRAIN_TEXEL_M)
        self._grain = _Planar(grain, float(rng.uniform(0, np.pi)), rng.uniform(0, 1.0, 2), 1.0)
        self._rock_detail = (grain, _GRAIN_CONTRAST)

    def ground_albedo_at(self, x: ArrayLike, y: ArrayLike, footprint_m: ArrayLike) -> F32:
        """Albedo of the ground at world ``(x, y)`` (two (N,) arrays) for pixel footprints."""
        from rovertrack.sim.texture import _lod

        x = np.ascontiguousarray(x, dtype=np.float32).reshape(-1)
        y = np.ascontiguousarray(y, dtype=np.float32).reshape(-1)
        if self.contrast == 0.0 or len(x) == 0:
            return np.full(len(x), self.mean_soil_albedo, dtype=np.float32)
        log2_fp = _lod(footprint_m, len(x))
        noise = self._blend(x, y, None)
        fine, coarse = (layer(x, y, log2_fp) * np.float32(layer.contrast) for layer in self._layers)
        # The fine layer everywhere (its contrast varying by +-40 % with smooth noise), the
        # coarse one over it, the grain and a slow albedo variation.
        mod = fine * (np.float32(1.0) + np.float32(0.4) * np.tanh(noise[:, 0]))
        mod += coarse
        mod += np.float32(_GRAIN_CONTRAST) * self._grain(x, y, log2_fp)
        mod += np.float32(_LARGE_CONTRAST) * noise[:, 1]
        out = np.float32(self.mean_soil_albedo) * (1.0 + np.float32(self.contrast) * mod)
        return np.clip(out, np.float32(0.1 * self.mean_soil_albedo), np.float32(1.0))
