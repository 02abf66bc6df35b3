# rovertrack tune: the default search space (docs/tuning.md describes the format).
#
# Each key is a TrackerParams field (rovertrack/tracking/params.py). A mapping with a `type` is
# searched: float / int with `low`, `high` (inclusive) and optionally `log: true` or `step`;
# categorical with `choices`. A plain value is fixed for every trial. Fields not named keep
# their defaults. The ranges hold the defaults (measured on 1024x1024 mast images) and reach
# the smaller templates and single levels that 256-512 px images need; for a narrower search
# copy this file, fix what you know (e.g. lk_levels: 1) and tighten the rest.

# Coarse NCC search: pyramid level and template half size (level-0 px). The template must be
# at least 2 px at that level (8 px at level 2), which every pair of these ranges satisfies.
ncc_level: {type: int, low: 0, high: 2}
ncc_template_half_px: {type: int, low: 8, high: 40}
ncc_min_score: {type: float, low: 0.3, high: 0.85}
ncc_ambiguity_margin: {type: float, low: 0.0, high: 0.15}
# A peak under ncc_min_score but at least ncc_verify_min_score is kept only when Lucas-Kanade
# verifies it (its ZNCC at least ncc_verify_min_zncc); at or over ncc_min_score: off.
ncc_verify_min_score: {type: float, low: 0.3, high: 0.85}
ncc_verify_min_zncc: {type: float, low: 0.8, high: 0.99}

# Search window: Mahalanobis radius of the prediction ellipse, and the smallest half window.
n_sigma: {type: float, low: 2.0, high: 5.0}
min_search_half_px: {type: float, low: 8.0, high: 64.0, log: true}

# Affine Lucas-Kanade refinement. Template sizes: one integer s searched, the sizes are
# round(s * scale) for each scale, i.e. (s, 4/3 s, 5/3 s): s = 6 gives the default (6, 8, 10).
lk_levels: {type: int, low: 1, high: 3}
lk_template_half_px: {type: int, low: 3, high: 12, scales: [1.0, 1.333, 1.667]}
lk_step_limit_px: {type: float, low: 0.5, high: 4.0, log: true}
lk_max_iterations: {type: int, low: 5, high: 40}
lk_min_zncc: {type: float, low: 0.2, high: 0.8}
lk_max_offset_px: {type: float, low: 2.0, high: 16.0, log: true}
lk_combine: {type: categorical, choices: [median, largest]}
lk_affine: {type: categorical, choices: [true, false]}

# The fine stage: a small translation-only template after the large ones (0: off), its step
# limit and ZNCC floor, whether it follows the stereo relief under it, and whether its answer
# averages the forward and the backward match.
lk_fine_half_px: {type: categorical, choices: [0, 4, 5, 6, 7, 8]}
lk_fine_step_px: {type: float, low: 0.5, high: 2.0}
lk_fine_min_zncc: {type: float, low: 0.6, high: 0.95}
lk_relief: {type: categorical, choices: [true, false]}
lk_fine_symmetric: {type: categorical, choices: [true, false]}

# Tukey's biweight constant of the Lucas-Kanade steps (0: least squares), the large templates'
# and the fine stage's.
lk_robust: {type: categorical, choices: [0.0, 3.5, 4.685, 6.0, 8.0]}
lk_fine_robust: {type: categorical, choices: [0.0, 3.5, 4.685, 6.0, 8.0]}

# Checks and template policy: the 3D check's distance, and the re-anchor rules (new templates
# when a singular value of the warp leaves [1 / reanchor_scale, reanchor_scale], or when the
# refined ZNCC drops by reanchor_zncc_drop below the templates' first match or under
# reanchor_min_zncc; the coarse NCC template alone when its peak is under reanchor_min_ncc;
# a poor match's retry from the last tracked image replaces it when farther than
# reanchor_disagree_px).
check_3d_max_m: {type: float, low: 0.05, high: 1.0, log: true}
reanchor_scale: {type: float, low: 1.05, high: 2.0}
reanchor_zncc_drop: {type: float, low: 0.005, high: 0.2, log: true}
reanchor_min_zncc: {type: float, low: 0.5, high: 0.95}
reanchor_min_ncc: {type: float, low: 0.5, high: 0.95}
reanchor_disagree_px: {type: float, low: 0.1, high: 2.0, log: true}

# Photometric normalisation before matching (0: raw intensities).
normalize_sigma_px: {type: categorical, choices: [0.0, 2.0, 4.0, 6.0, 8.0]}
