"""Every tunable parameter of the tracker, in one checked, frozen :class:`TrackerParams`.

Parameters come from the defaults, a YAML/JSON file (``rovertrack track --params FILE``, e.g. a
``params.json`` written by an earlier run) and ``--set key=value`` items, in that order
(:func:`load_params`). Each value is checked against its type and range on construction; a bad
one is a :class:`~rovertrack.errors.ConfigError` that names the source and the key.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, get_type_hints

import yaml

from rovertrack.configvalues import coerce, load_yaml, parse_value, show
from rovertrack.errors import ConfigError
from rovertrack.fileio import read_text

__all__ = ["LK_COMBINE", "TrackerParams", "load_params"]

#: Ways of combining the Lucas-Kanade answers of the template sizes (see TrackerParams).
LK_COMBINE = ("median", "largest")


@dataclass(frozen=True)
class TrackerParams:
    """Tunable parameters of :class:`~rovertrack.tracking.tracker.Tracker` and the runner.

    Pixel sizes are level-0 (full resolution) pixels unless the name says otherwise. The
    defaults suit 1024x1024 mast images (coarse 256x256 or 512x512 images need smaller
    templates: the tests use 4-6 px, one level). How each default was chosen, on which
    traverses (all of them tuning set): docs/decisions.md (e.g. #lk-defaults).

    Attributes
    ----------
    ncc_level : int, [0, 5]
        Pyramid level of the coarse NCC search (2: quarter resolution).
    ncc_template_half_px : int, [2, 256]
        Half size of the large NCC template (rock and context); at least 2 px at ``ncc_level``.
    ncc_min_score : float, (-1, 1)
        Lowest accepted NCC peak; below it the image is "lost" (``ncc_below_threshold``),
        unless the peak is verified (``ncc_verify_min_score``).
    n_sigma : float, (0, 10]
        Mahalanobis radius of the prediction ellipse the search window holds; also the number
        of sigmas added to ``check_3d_max_m`` by the 3D check.
    min_search_half_px, max_search_half_px : float, [1, 4096]
        Bounds of the search window's half width and half height.
    lk_levels : int, [1, 6]
        Pyramid levels of the affine Lucas-Kanade refinement (coarse to fine).
    lk_template_half_px : tuple of int, each in [2, 256]
        Half sizes of the Lucas-Kanade templates, all matched against the original image.
    lk_step_limit_px : float, (0, 10]
        Largest change of the warp per pyramid level (pixels at that level, the paper's one
        pixel); beyond it the level's update is discarded (``step_limit``).
    lk_max_iterations : int, [1, 200]
        Iterations per pyramid level.
    check_3d_max_m : float, (0, 100]
        The 3D check rejects a match whose triangulated point is farther than this, plus
        ``n_sigma`` of the distance's standard deviation, from the previous 3D target.
    reanchor_scale : float, (1, 10]
        New templates are cut from the current image when a singular value of the warp's
        linear part leaves ``[1 / reanchor_scale, reanchor_scale]``. Smaller is more accurate
        and slower (docs/decisions.md#reanchor-scale).
    reanchor_zncc_drop : float, [0, 2]
        ... or when a tracked image's refined zero-mean NCC has dropped by more than this
        below that of the first image matched against the same templates (the target's
        appearance has changed since the anchor: a moving sun moves the shadows; the next
        change on top of it would lose the match), ...
    reanchor_min_zncc : float, [-1, 1]
        ... or is below this.
    reanchor_disagree_px : float, [0, 64]
        Re-anchor rule 5 (:mod:`rovertrack.tracking.tracker`): a poor match (its ZNCC under
        ``reanchor_min_zncc`` and ``reanchor_zncc_drop`` below its templates' first) is
        tried again from templates cut at the last tracked image; the retry's answer replaces
        the first when it matches better and lies farther than this from it (level-0 px;
        docs/decisions.md#reanchor-rules).
    reanchor_min_ncc : float, [-1, 1]
        When the coarse NCC's peak falls below this, that template alone is re-cut from the
        current image (its context changes first).
    saturation : float, (0, 1]
        Pixels at or above this (images in [0, 1]) carry no information: NCC and LK ignore
        them.
    ncc_ambiguity_margin : float, [0, 1]
        A second NCC peak within this of the best makes the match "ambiguous" (lost).
    lk_min_zncc : float, [-1, 1]
        Lowest zero-mean NCC between the warped image and the template for an "ok" refinement.
    lk_max_offset_px : float, (0, 256]
        Farthest an "ok" refinement may end from the NCC answer (``lk_diverged`` beyond).
    lk_combine : {"median", "largest"}
        How the answers of the template sizes that end "ok" become one: their per-coordinate
        median (the warp of the size nearest to it is reported), or the largest size's.
    lk_affine : bool
        Estimate the full affine warp (True) or translation only (False).
    normalize_sigma_px : float, [0, 64]
        NCC and Lucas-Kanade match locally normalised images
        (:func:`~rovertrack.tracking.photometric.local_normalize`: less the Gaussian local
        mean of this standard deviation, over the local standard deviation), which removes the
        shading a moving sun changes across a rock; 0 matches the raw intensities.
    normalize_floor : float, (0, 1]
        Lowest local standard deviation the normalisation divides by (image units).
    lk_fine_half_px : int, 0 or [2, 64]
        Half size of the fine stage's template (:mod:`rovertrack.tracking.fine`: level 0,
        translation only, after the large templates); 0 turns the stage off
        (docs/decisions.md#fine-stage).
    lk_fine_step_px : float, (0, 10]
        The fine stage's step limit (corner displacement, level-0 pixels): beyond it the
        large templates' answer is kept.
    lk_fine_min_zncc : float, [-1, 1]
        Lowest zero-mean NCC of the fine stage's match for its answer to replace the large
        templates' (a moving shadow reaches its small template first).
    lk_relief : bool
        Follow the relief measured under the fine template from the stereo pair
        (:mod:`rovertrack.tracking.relief`) when the runner gives the view's geometry.
    lk_fine_symmetric : bool
        The fine stage's answer is the mean of its forward match (the anchor's patch in the
        new image) and its backward one (the new image's patch, at the forward answer,
        matched into the anchor image), whose errors from the two images' different
        resolution and view partly cancel (:func:`~rovertrack.tracking.fine.refine`;
        docs/decisions.md#fine-symmetric).
    relief_correction_max_range_m : float, [0, 100]
        Designation-camera images this close to the target (metres; 0: never) get the
        runner's relief correction (:mod:`rovertrack.tracking.relief_correction`): the
        answer moved by the offsets the template chain's links left on the rock, measured
        from the image's dense stereo.
    relief_rerun_range_m : float, [0, 100]
        At the first designation-camera image this close to the target (metres; 0: never)
        that is tracked and verified, the runner measures the surface around the target
        with that image's dense stereo and tracks again from the designation with it as the
        relief of every earlier template (:mod:`rovertrack.tracking.near_relief`), going on
        with that tracker (reason ``relief_rerun``): far templates' own stereo resolves no
        relief, the near pair resolves millimetres (docs/decisions.md#relief-rerun).
    lk_robust : float, [0, 100]
        Tukey's biweight constant (times the residuals' robust scale) of the large templates'
        affine Lucas-Kanade steps, 0 for least squares
        (:func:`~rovertrack.tracking.lk.track_affine`, ``robust``): pixels the warp cannot
        explain, such as the ground behind a rock's rim that a template near the rim takes in,
        lose their weight.
    lk_fine_robust : float, [0, 100]
        The same for the fine stage's translation-only match (forward and backward), where
        the biweight does what it is for (:mod:`rovertrack.tracking.lk`). On by default, the
        large templates' off: docs/decisions.md#lk-robust.
    ncc_verify_min_score : float, (-1, 1)
        A coarse NCC peak under ``ncc_min_score`` but at least this (and unambiguous) is
        refined all the same, and kept only when the refinement verifies it: Lucas-Kanade
        ends "ok" with a ZNCC of at least ``ncc_verify_min_zncc`` (reason
        ``low_ncc_verified``; the runner's 3D check follows as for every answer); otherwise
        the image is lost (``ncc_below_threshold``), never a fallback at that peak. At or
        above ``ncc_min_score`` the rule is off. A moving sun changes the coarse template's
        context first (docs/decisions.md#ncc-verify).
    ncc_verify_min_zncc : float, [-1, 1]
        The refined ZNCC that verifies a peak under ``ncc_min_score``.
    """

    ncc_level: int = 2
    ncc_template_half_px: int = 24
    ncc_min_score: float = 0.6
    n_sigma: float = 3.0
    min_search_half_px: float = 24.0
    max_search_half_px: float = 400.0
    lk_levels: int = 2
    lk_template_half_px: tuple[int, ...] = (6, 8, 10)
    lk_step_limit_px: float = 2.0
    lk_max_iterations: int = 20
    check_3d_max_m: float = 0.25
    reanchor_scale: float = 1.25
    saturation: float = 0.999
    # Added to the interface of issue 5 (after its fields, so their order is kept).
    ncc_ambiguity_margin: float = 0.05
    lk_min_zncc: float = 0.5
    lk_max_offset_px: float = 8.0
    lk_combine: str = "median"
    lk_affine: bool = True
    normalize_sigma_px: float = 6.0
    normalize_floor: float = 0.01
    reanchor_min_ncc: float = 0.85
    reanchor_min_zncc: float = 0.85
    reanchor_zncc_drop: float = 0.03
    lk_fine_half_px: int = 6
    lk_fine_step_px: float = 1.0
    lk_fine_min_zncc: float = 0.85
    lk_relief: bool = True
    lk_fine_symmetric: bool = True
    relief_correction_max_range_m: float = 1.5
    relief_rerun_range_m: float = 2.0
    reanchor_disagree_px: float = 0.5
    lk_robust: float = 0.0
    lk_fine_robust: float = 4.685
    ncc_verify_min_score: float = 0.45
    ncc_verify_min_zncc: float = 0.9

    def __post_init__(self) -> None:
        hints = get_type_hints(type(self))
        for f in dataclasses.fields(self):
            value = coerce(getattr(self, f.name), hints[f.name], f.name)
            object.__setattr__(self, f.name, value)
            rule = _RANGES.get(f.name)
            if rule is not None and not rule[0](value):
                msg = f"{f.name}: expected {rule[1]}, got {show(value)}"
                raise ConfigError(msg)
        if self.max_search_half_px < self.min_search_half_px:
            msg = (
                f"max_search_half_px: expected at least min_search_half_px = "
                f"{self.min_search_half_px}, got {self.max_search_half_px}"
            )
            raise ConfigError(msg)
        if self.ncc_template_half_px < 2 * 2**self.ncc_level:
            msg = (
                f"ncc_template_half_px: expected at least {2 * 2**self.ncc_level} (2 px at "
                f"ncc_level {self.ncc_level}), got {self.ncc_template_half_px}"
            )
            raise ConfigError(msg)

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any], where: str = "params") -> TrackerParams:
        """Parameters from a (partial) mapping of key to value; the rest keep their defaults.

        Raises
        ------
        ConfigError
            ``"<where>: <key>: expected ..., got ..."`` for a bad value, or the unknown key
            with the list of valid ones.

        Examples
        --------
        >>> TrackerParams.from_mapping({"lk_template_half_px": [4, 6]}).lk_template_half_px
        (4, 6)
        >>> TrackerParams.from_mapping({"lk_levles": 2}, "p.yaml")
        Traceback (most recent call last):
        ...
        rovertrack.errors.ConfigError: p.yaml: unknown key 'lk_levles'; valid keys: ...
        """
        return cls().updated(d, where)

    def updated(self, d: Mapping[str, Any], where: str = "params") -> TrackerParams:
        """A copy with the keys of ``d`` changed (same checks as :meth:`from_mapping`)."""
        if not isinstance(d, Mapping):
            msg = f"{where}: expected a mapping of parameter names to values, got {show(d)}"
            raise ConfigError(msg)
        names = [f.name for f in dataclasses.fields(self)]
        for key in d:
            if key not in names:
                msg = f"{where}: unknown key {key!r}; valid keys: {', '.join(names)}"
                raise ConfigError(msg)
        try:
            return dataclasses.replace(self, **dict(d))
        except ConfigError as err:
            msg = f"{where}: {err}"
            raise ConfigError(msg) from err

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/YAML values (tuples become lists); ``from_mapping`` reads them back.

        Examples
        --------
        >>> TrackerParams.from_mapping(TrackerParams().to_dict()) == TrackerParams()
        True
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out


def _between(lo: float, hi: float, *, open_lo: bool = False) -> tuple[Any, str]:
    if open_lo:
        return (lambda x: lo < x <= hi, f"a number in ({lo:g}, {hi:g}]")
    return (lambda x: lo <= x <= hi, f"a number in [{lo:g}, {hi:g}]")


_RANGES: dict[str, tuple[Any, str]] = {
    "ncc_level": (lambda x: 0 <= x <= 5, "an integer in [0, 5]"),
    "ncc_template_half_px": (lambda x: 2 <= x <= 256, "an integer in [2, 256]"),
    "ncc_min_score": (lambda x: -1 < x < 1, "a number in (-1, 1)"),
    "ncc_ambiguity_margin": _between(0, 1),
    "n_sigma": _between(0, 10, open_lo=True),
    "min_search_half_px": _between(1, 4096),
    "max_search_half_px": _between(1, 4096),
    "lk_levels": (lambda x: 1 <= x <= 6, "an integer in [1, 6]"),
    "lk_template_half_px": (
        lambda x: len(x) >= 1 and len(set(x)) == len(x) and all(2 <= v <= 256 for v in x),
        "a non-empty list of distinct integers in [2, 256]",
    ),
    "lk_step_limit_px": _between(0, 10, open_lo=True),
    "lk_max_iterations": (lambda x: 1 <= x <= 200, "an integer in [1, 200]"),
    "lk_min_zncc": _between(-1, 1),
    "lk_max_offset_px": _between(0, 256, open_lo=True),
    "lk_combine": (lambda x: x in LK_COMBINE, f"one of {', '.join(LK_COMBINE)}"),
    "check_3d_max_m": _between(0, 100, open_lo=True),
    "reanchor_scale": (lambda x: 1 < x <= 10, "a number in (1, 10]"),
    "saturation": _between(0, 1, open_lo=True),
    "normalize_sigma_px": _between(0, 64),
    "normalize_floor": _between(0, 1, open_lo=True),
    "reanchor_min_ncc": _between(-1, 1),
    "reanchor_min_zncc": _between(-1, 1),
    "reanchor_zncc_drop": _between(0, 2),
    "lk_fine_half_px": (lambda x: x == 0 or 2 <= x <= 64, "0 (off) or an integer in [2, 64]"),
    "lk_fine_step_px": _between(0, 10, open_lo=True),
    "lk_fine_min_zncc": _between(-1, 1),
    "relief_correction_max_range_m": _between(0, 100),
    "relief_rerun_range_m": _between(0, 100),
    "reanchor_disagree_px": _between(0, 64),
    "lk_robust": _between(0, 100),
    "lk_fine_robust": _between(0, 100),
    "ncc_verify_min_score": (lambda x: -1 < x < 1, "a number in (-1, 1)"),
    "ncc_verify_min_zncc": _between(-1, 1),
}


def load_params(
    path: str | os.PathLike[str] | None = None, overrides: Iterable[str] = ()
) -> TrackerParams:
    """Parameters from the defaults, a YAML or JSON file, then ``key=value`` overrides.

    Parameters
    ----------
    path : path, optional
        A YAML or JSON mapping of (some) parameter names to values.
    overrides : iterable of str
        ``key=value`` items; values are YAML (``lk_template_half_px=[8,12]``).

    Raises
    ------
    ConfigError
        Naming the file or ``--set`` and the key: unreadable file, bad YAML, unknown key, bad
        value.
    """
    params = TrackerParams()
    if path is not None:
        p, text = read_text(path, error=ConfigError, what="the parameter file")
        try:
            doc = load_yaml(text)
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark else ""
            what = " ".join(str(getattr(err, "problem", None) or err).split())  # one line
            msg = f"{p}: not valid YAML or JSON: {where}{what}"
            raise ConfigError(msg) from err
        params = params.updated(doc if doc is not None else {}, str(p))
    for item in overrides:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            msg = f"--set {item!r}: expected key=value, e.g. ncc_min_score=0.7"
            raise ConfigError(msg)
        value = parse_value(key, text)
        params = params.updated({key: value}, "--set")
    return params
