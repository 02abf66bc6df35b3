"""Albedo of the simulated ground and rocks, filtered to each pixel's footprint.

The ground's albedo is a function of world ``(x, y)``: real photographs shipped with
scikit-image (``gravel`` at two scales, ``moon`` at a larger one) mapped onto the ground plane at
different scales and rotations, blended by low-frequency noise so that no period shows, plus a
procedural fine-detail layer and a slow large-scale albedo variation::

    albedo = soil_albedo * (1 + sum_i w_i c_i t_i / sqrt(sum_i w_i^2) + c_d t_d + c_l t_l)

where the ``t`` are zero-mean, unit-variance tileable textures and the ``w_i`` softmax weights of
smooth noise. Rocks use triplanar mapping (weights from the normal) of a rock-like texture in the
rock's own coordinates, with a per-rock shift and albedo factor; they are slightly brighter than
the soil.

Anti-aliasing: each texture keeps a mip pyramid (``cv2.pyrDown`` with wrapped borders); a sample
picks the pyramid level from the footprint (metres per pixel at the hit) and interpolates
bilinearly within and linearly between the two nearest levels (trilinear). Everything is
vectorised (``cv2.remap`` does the bilinear look-ups).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rovertrack.calib.base import FloatArray
from rovertrack.errors import ShapeError
from rovertrack.sim._checks import check_number

__all__ = ["Mipmap", "TextureSet", "tileable"]

F32 = NDArray[np.float32]

# Ground layers: (source, tile size in metres, rotation in radians, contrast).
# Ground layers in two pairs, each pair cross-faded by a channel of the blend noise:
# (source, tile size in metres, rotation in radians, contrast).
_GROUND_LAYERS = (
    ("gravel", 0.9, 0.3, 0.30),
    ("gravel", 2.6, 2.2, 0.30),
    ("moon", 7.3, 1.1, 0.15),
    ("moon", 11.3, 2.9, 0.15),
)
_DETAIL_CONTRAST = 0.10  # procedural fine detail (a channel of the finest layer)
_BLEND = (17.0, 0.4, 2.0)  # blend noise: tile (m), rotation, cross-fade sharpness
_LARGE_CONTRAST = 0.08  # slow albedo variation (3rd channel of the blend noise)
_GRAVEL_SWING = 0.3  # the 4th channel varies the gravel contrast by this fraction
_ROCK_TILE_M = 0.35
_ROCK_CONTRAST = 0.30


def _remap(image: F32, x: F32, y: F32) -> F32:
    """Bilinear look-up at float pixel coordinates (N,) -> (N,) or (N, C); borders wrap."""
    import cv2

    n = x.size
    cols = 1024
    rows = max(1, -(-n // cols))
    if rows * cols != n:
        x = np.concatenate([x, np.zeros(rows * cols - n, dtype=np.float32)])
        y = np.concatenate([y, np.zeros(rows * cols - n, dtype=np.float32)])
    out = cv2.remap(
        image,
        np.ascontiguousarray(x, dtype=np.float32).reshape(rows, cols),
        np.ascontiguousarray(y, dtype=np.float32).reshape(rows, cols),
        interpolation=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_WRAP,
    )
    flat = np.asarray(out, dtype=np.float32).reshape(rows * cols, *image.shape[2:])
    return flat if rows * cols == n else np.ascontiguousarray(flat[:n])


def _pyr_down_wrapped(image: F32) -> F32:
    import cv2

    pad = cv2.copyMakeBorder(image, 2, 2, 2, 2, cv2.BORDER_WRAP)
    return np.ascontiguousarray(cv2.pyrDown(pad)[1:-1, 1:-1])


class Mipmap:
    """A square tileable texture with its mip pyramid, sampled trilinearly by footprint.

    Parameters
    ----------
    image : (n, n) or (n, n, C) array_like of float
        One period of the texture; n a power of two, C <= 4 channels.
    texel_m : float
        Size of a level-0 texel in metres.

    Notes
    -----
    Level ``l`` holds the image reduced ``2**l`` times by ``cv2.pyrDown`` (which centres output
    pixel ``i`` on input pixel ``2 i``), so texture coordinate ``x`` (level-0 texels) is
    ``x / 2**l`` at level ``l``. The levels are stacked in one atlas, each with a one-texel
    wrapped border, so that one ``cv2.remap`` samples every pixel at its own level: level ``l``
    starts at atlas row ``2 n - 2 n / 2**l + 2 l``.
    """

    def __init__(self, image: ArrayLike, texel_m: float) -> None:
        import cv2

        img = np.ascontiguousarray(np.asarray(image, dtype=np.float32))
        if img.ndim not in (2, 3) or (img.ndim == 3 and not 1 <= img.shape[2] <= 4):
            msg = f"image: expected shape (n, n) or (n, n, C <= 4), got {img.shape}"
            raise ShapeError(msg)
        h, w = img.shape[:2]
        if h != w or h < 2 or h & (h - 1):
            msg = f"image: expected a square with a side that is a power of two >= 2, got {h} x {w}"
            raise ShapeError(msg)
        self.texel_m = check_number("texel_m", texel_m, low=0.0, low_open=True)
        self.size = h
        self.levels: list[F32] = [img]
        while self.levels[-1].shape[0] > 1:
            self.levels.append(_pyr_down_wrapped(self.levels[-1]))
        rows = sum(lv.shape[0] + 2 for lv in self.levels)
        self.atlas = np.zeros((rows, w + 2, *img.shape[2:]), dtype=np.float32)
        r = 0
        for lv in self.levels:
            k = lv.shape[0]
            self.atlas[r : r + k + 2, : k + 2] = cv2.copyMakeBorder(lv, 1, 1, 1, 1, cv2.BORDER_WRAP)
            r += k + 2

    @property
    def period_m(self) -> float:
        """The texture's period in metres."""
        return self.size * self.texel_m

    def sample_texels(self, col: F32, row: F32, lod: F32) -> F32:
        """Trilinear samples at level-0 texel coordinates.

        Parameters
        ----------
        col, row : (N,) ndarray of float32
            Level-0 texel coordinates (any value: the texture wraps).
        lod : (N,) ndarray of float32
            ``log2(footprint / texel)``; clipped to the pyramid.

        Returns
        -------
        values : (N,) or (N, C) ndarray of float32
        """
        n = float(self.size)
        top = len(self.levels) - 1.0
        lod = np.clip(lod, 0.0, top).astype(np.float32, copy=False)
        lo = np.minimum(np.floor(lod), top - 1.0)
        frac = lod - lo
        inv = np.float32(1.0 / n)
        mc = col - np.floor(col * inv) * np.float32(n)  # np.mod is much slower
        mr = row - np.floor(row * inv) * np.float32(n)
        sc = np.exp2(-lo)
        base = (2.0 * n + 1.0) + 2.0 * lo  # atlas row of level lo's texel 0, less 2 n sc
        a = _remap(self.atlas, mc * sc + 1.0, mr * sc + (base - 2.0 * n * sc))
        sc *= 0.5
        b = _remap(self.atlas, mc * sc + 1.0, mr * sc + (base + 2.0 - 2.0 * n * sc))
        b -= a
        b *= frac if b.ndim == 1 else frac[:, None]
        b += a
        return b

    def sample(self, s_m: ArrayLike, t_m: ArrayLike, footprint_m: ArrayLike) -> F32:
        """Trilinear samples at texture coordinates in metres.

        Parameters
        ----------
        s_m, t_m : (N,) array_like of float
            Position along the texture's columns and rows, metres (wrapped).
        footprint_m : (N,) array_like of float
            Size of the pixel's footprint in metres; 0 samples level 0.

        Returns
        -------
        values : (N,) or (N, C) ndarray of float32
        """
        s = np.asarray(s_m, dtype=np.float64).reshape(-1)
        t = np.asarray(t_m, dtype=np.float64).reshape(-1)
        fp = np.broadcast_to(np.asarray(footprint_m, dtype=np.float64), s.shape)
        with np.errstate(divide="ignore"):
            lod = np.log2(np.maximum(fp, 1e-30) / self.texel_m).astype(np.float32)
        return self.sample_texels(
            (s / self.texel_m).astype(np.float32), (t / self.texel_m).astype(np.float32), lod
        )


def tileable(image: ArrayLike, *, highpass_px: float = 24.0) -> F32:
    """A zero-mean, unit-variance version of a photograph that tiles without seams.

    The image is high-passed (less a Gaussian blur of ``highpass_px``), then blended, first
    along x and then along y, with itself shifted by half a period, with weights ``sin^2`` that
    vanish at the borders; dividing by ``sqrt(w^2 + (1 - w)^2)`` keeps the variance even.
    """
    import cv2

    img = np.asarray(image, dtype=np.float32)
    if img.ndim != 2:
        msg = f"image: expected a 2-D image, got shape {img.shape}"
        raise ShapeError(msg)
    img = img - cv2.GaussianBlur(img, (0, 0), highpass_px, borderType=cv2.BORDER_REFLECT)
    for axis in (1, 0):
        n = img.shape[axis]
        w = np.sin(np.pi * (np.arange(n) + 0.5) / n) ** 2
        w = w[None, :] if axis == 1 else w[:, None]
        img = (w * img + (1 - w) * np.roll(img, n // 2, axis=axis)) / np.sqrt(w**2 + (1 - w) ** 2)
    img -= img.mean()
    return np.asarray(img / max(float(img.std()), 1e-12), dtype=np.float32)


@cache
def _photo(name: str) -> F32:
    """A photograph of scikit-image's made tileable; ``moon`` softly clipped (its craters are
    extreme values)."""
    from skimage import data

    loaders = {"gravel": data.gravel, "moon": data.moon}
    out = tileable(loaders[name]())
    if name == "moon":
        out = np.tanh(out / 2.0) * 2.0
        out = ((out - out.mean()) / out.std()).astype(np.float32)
    out.setflags(write=False)
    return out


def _noise(rng: np.random.Generator, size: int, sigmas: tuple[float, ...], channels: int) -> F32:
    """Zero-mean unit-variance smooth periodic noise (size, size[, channels])."""
    from scipy.ndimage import gaussian_filter

    chans = []
    for _ in range(channels):
        acc = np.zeros((size, size))
        for s in sigmas:
            layer = gaussian_filter(rng.standard_normal((size, size)), s, mode="wrap")
            acc += layer / layer.std()
        acc -= acc.mean()
        chans.append(acc / acc.std())
    out = np.stack(chans, axis=-1) if channels > 1 else chans[0]
    return np.asarray(out, dtype=np.float32)


def _lod(footprint_m: ArrayLike, n: int) -> F32:
    """``log2`` of the footprint (metres), as float32 (``-100`` for a zero footprint)."""
    fp = np.broadcast_to(np.asarray(footprint_m, dtype=np.float32), (n,))
    with np.errstate(divide="ignore"):
        return np.maximum(np.log2(fp), np.float32(-100.0))


class _Planar:
    """A texture laid on the ground plane: rotated, scaled, shifted."""

    def __init__(self, mip: Mipmap, angle: float, offset_m: FloatArray, contrast: float) -> None:
        self.mip = mip
        c, s = np.cos(angle) / mip.texel_m, np.sin(angle) / mip.texel_m
        self._m = np.array([[c, s], [-s, c]], dtype=np.float32)
        self._o = (np.asarray(offset_m) / mip.texel_m).astype(np.float32)
        self._log2_texel = np.float32(np.log2(mip.texel_m))
        self.contrast = contrast

    def __call__(self, x: F32, y: F32, log2_fp: F32 | None) -> F32:
        m, o = self._m, self._o
        col = x * m[0, 0] + y * m[0, 1] + o[0]
        row = x * m[1, 0] + y * m[1, 1] + o[1]
        if log2_fp is None:
            return _remap(self.mip.levels[0], col, row)
        return self.mip.sample_texels(col, row, log2_fp - self._log2_texel)


class TextureSet:
    """Ground and rock albedo for the renderer, deterministic from ``seed``.

    Parameters
    ----------
    seed : int
        Seeds the procedural layers, the blend noise and the texture offsets.
    soil_albedo : float
        Mean albedo of the ground.
    rock_albedo : float
        Mean albedo of the rocks (before each rock's factor).
    contrast : float
        Scales every texture contrast (0 gives uniform soil and rocks).
    """

    #: A fine-grain texture and its contrast added to the rocks' (None here: the photographic
    #: sets of :mod:`rovertrack.sim.albedo` set one).
    _rock_detail: tuple[Mipmap, float] | None = None

    def __init__(
        self,
        seed: int = 0,
        *,
        soil_albedo: float = 0.55,
        rock_albedo: float = 0.65,
        contrast: float = 1.0,
    ) -> None:
        self.mean_soil_albedo = check_number("soil_albedo", soil_albedo, low=0.0, high=1.0)
        self.mean_rock_albedo = check_number("rock_albedo", rock_albedo, low=0.0, high=1.0)
        self.contrast = check_number("contrast", contrast, low=0.0)
        rng = np.random.default_rng(seed)
        self._layers = []
        for k, (name, tile, angle, c) in enumerate(_GROUND_LAYERS):
            photo = _photo(name)
            if k == 0:
                # The procedural fine detail rides as a second channel on the finest layer.
                photo = np.dstack([photo, _noise(rng, photo.shape[0], (0.6, 1.5), 1)])
            mip = Mipmap(photo, tile / photo.shape[1])
            self._layers.append(_Planar(mip, angle, rng.uniform(0.0, tile, 2), c))
        tile, angle, _ = _BLEND
        blend = Mipmap(_noise(rng, 128, (5.0,), 4), tile / 128)
        self._blend = _Planar(blend, angle, rng.uniform(0.0, tile, 2), 1.0)
        rock = 0.8 * _photo("moon") + 0.6 * np.roll(_photo("gravel"), (97, 211), axis=(0, 1))
        rock = (rock - rock.mean()) / rock.std()
        self._rock = Mipmap(rock, _ROCK_TILE_M / rock.shape[1])
        self._rock_log2_texel = np.float32(np.log2(self._rock.texel_m))

    def ground_albedo(self, xy: ArrayLike, footprint_m: ArrayLike) -> F32:
        """Albedo of the ground at world points.

        Parameters
        ----------
        xy : (N, 2) array_like of float, metres, world
        footprint_m : (N,) array_like of float
            Pixel footprint at each point (metres); 0 for the unfiltered texture.

        Returns
        -------
        albedo : (N,) ndarray of float32, in [0, 1]
        """
        p = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
        return self.ground_albedo_at(p[:, 0], p[:, 1], footprint_m)

    def ground_albedo_at(self, x: ArrayLike, y: ArrayLike, footprint_m: ArrayLike) -> F32:
        """:meth:`ground_albedo` with the coordinates as two (N,) arrays (the fast path)."""
        import cv2

        x = np.ascontiguousarray(x, dtype=np.float32).reshape(-1)
        y = np.ascontiguousarray(y, dtype=np.float32).reshape(-1)
        if self.contrast == 0.0 or len(x) == 0:
            return np.full(len(x), self.mean_soil_albedo, dtype=np.float32)
        log2_fp = _lod(footprint_m, len(x))

        raw = self._blend(x, y, None)
        n0, n1, n2, n3 = (c.reshape(-1) for c in cv2.split(raw.reshape(-1, 1, 4)))
        layers = [layer(x, y, log2_fp) for layer in self._layers]
        detail = layers[0][:, 1]
        layers[0] = layers[0][:, 0]
        mod = np.float32(_LARGE_CONTRAST) * n2
        mod += np.float32(_DETAIL_CONTRAST) * detail
        gravel_contrast = np.float32(1.0) + np.float32(_GRAVEL_SWING) * np.tanh(n3)
        for pair, (noise, gain) in enumerate(((n0, gravel_contrast), (n1, None))):
            # Cross-fade a over b with a = sigmoid(sharpness * noise); the division by
            # sqrt(a^2 + (1 - a)^2) keeps the variance of the mix that of one layer.
            a = 1.0 / (1.0 + np.exp(np.float32(-_BLEND[2]) * noise))
            b = 1.0 - a
            inv = 1.0 / np.sqrt(a * a + b * b)
            la, lb = self._layers[2 * pair], self._layers[2 * pair + 1]
            mix = layers[2 * pair] * (a * np.float32(la.contrast))
            mix += layers[2 * pair + 1] * (b * np.float32(lb.contrast))
            mix *= inv
            if gain is not None:
                mix *= gain
            mod += mix
        mod *= np.float32(self.contrast)
        mod += np.float32(1.0)
        mod *= np.float32(self.mean_soil_albedo)
        return np.clip(mod, np.float32(0.1 * self.mean_soil_albedo), np.float32(1.0))

    def rock_albedo(
        self,
        points_local: ArrayLike,
        normals: ArrayLike,
        footprint_m: ArrayLike,
        rock_index: ArrayLike,
        albedo_factor: ArrayLike = 1.0,
    ) -> F32:
        """Albedo of rocks by triplanar mapping.

        Parameters
        ----------
        points_local : (N, 3) array_like of float, metres
            Hit points relative to their rock's centre (world axes).
        normals : (N, 3) array_like of float
            Unit surface normals (world).
        footprint_m : (N,) array_like of float
        rock_index : (N,) array_like of int
            Which rock (shifts the texture so that rocks differ).
        albedo_factor : (N,) array_like of float or float
            Each point's rock albedo factor (``Rocks.albedo``).

        Returns
        -------
        albedo : (N,) ndarray of float32, in [0, 1]
        """
        p = np.asarray(points_local, dtype=np.float32).reshape(-1, 3)
        n = np.abs(np.asarray(normals, dtype=np.float32).reshape(-1, 3))
        idx = np.asarray(rock_index, dtype=np.float64).reshape(-1)
        base = self.mean_rock_albedo * np.broadcast_to(
            np.asarray(albedo_factor, dtype=np.float32), (len(p),)
        )
        if self.contrast == 0.0 or len(p) == 0:
            return np.clip(base, 0.0, 1.0).astype(np.float32)
        # A per-rock shift (golden-ratio steps) so that no two rocks show the same pattern.
        shift = np.mod(idx[:, None] * np.array([0.618034, 0.414214, 0.732051]), 1.0)
        q = ((p + shift * _ROCK_TILE_M) / self._rock.texel_m).astype(np.float32)
        lod = _lod(footprint_m, len(p)) - self._rock_log2_texel
        w = n**4
        w /= np.maximum(w.sum(axis=1, keepdims=True), np.float32(1e-12))
        cx, cy, cz = (np.ascontiguousarray(q[:, k]) for k in range(3))
        t = (
            w[:, 0] * self._rock.sample_texels(cy, cz, lod)
            + w[:, 1] * self._rock.sample_texels(cx, cz, lod)
            + w[:, 2] * self._rock.sample_texels(cx, cy, lod)
        ) / np.sqrt((w**2).sum(axis=1))
        detail = self._rock_detail
        if detail is not None:  # fine grain for close views (photographic sets)
            mip, gain = detail
            qd = (p / mip.texel_m).astype(np.float32)
            dx, dy, dz = (np.ascontiguousarray(qd[:, k]) for k in range(3))
            lod_d = _lod(footprint_m, len(p)) - np.float32(np.log2(mip.texel_m))
            t = t + np.float32(gain / _ROCK_CONTRAST) * (
                w[:, 0] * mip.sample_texels(dy, dz, lod_d)
                + w[:, 1] * mip.sample_texels(dx, dz, lod_d)
                + w[:, 2] * mip.sample_texels(dx, dy, lod_d)
            ) / np.sqrt((w**2).sum(axis=1))
        out = base * (1.0 + self.contrast * _ROCK_CONTRAST * t)
        return np.clip(out, 0.0, 1.0).astype(np.float32)
