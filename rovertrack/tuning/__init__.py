"""Tuning: tracker parameters searched against traverses with ground truth (optuna).

The stage sits above tracking and evaluation: a trial tracks every tuning traverse with one
set of :class:`~rovertrack.tracking.params.TrackerParams` and scores the errors against the
truth; optuna's TPE sampler proposes the next set. In the order a sweep uses them:

* :mod:`~rovertrack.tuning.space`: the search-space file (which parameters, their ranges) and
  its encoding of tuple-valued parameters (:func:`load_space` -> :class:`SearchSpace`).
* :mod:`~rovertrack.tuning.objective`: one trial's score: median, p95 or final error (px)
  with lost frames penalised (:func:`evaluate` -> :class:`Evaluation`).
* :mod:`~rovertrack.tuning.study`: the study in its storage (SQLite by default, any SQLAlchemy
  URL), what it tunes on, how its trials are counted (:func:`~study.open_study`).
* :mod:`~rovertrack.tuning.sweep`: the trials, run in this process, in local processes or on an
  existing dask cluster (:func:`~sweep.run_sweep`).
* :mod:`~rovertrack.tuning.outputs` and :mod:`~rovertrack.tuning.report`: ``best_params.yaml``,
  ``trials.csv`` and ``report.html``, written from the storage.

optuna and dask.distributed are the optional extra ``tune`` (``pip install 'rovertrack[tune]'``);
they are imported only when a study is opened, so :mod:`space` and :mod:`objective` work without.
"""

from rovertrack.tuning.objective import OBJECTIVES, PENALTY_PX, Evaluation, evaluate, score_rows
from rovertrack.tuning.space import ParamSpec, SearchSpace, default_space_path, load_space

__all__ = [
    "OBJECTIVES",
    "PENALTY_PX",
    "Evaluation",
    "ParamSpec",
    "SearchSpace",
    "default_space_path",
    "evaluate",
    "load_space",
    "score_rows",
]
