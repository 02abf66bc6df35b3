"""The batch pipeline: the one place that knows the stage order of a run.

Per traverse (:func:`run_traverse`, :mod:`~rovertrack.pipeline.traverse_run`):

1. **designation** of the target pixel in 3D with the mast stereo pair;
2. **approach tracking** in the mast camera (prediction, NCC, affine Lucas-Kanade, 3D check);
3. **handoff** to the body (hazard) cameras;
4. **base-placement tracking** in the body cameras;

(1-4 are :func:`rovertrack.tracking.iter_track_traverse`, one result per image as it finishes,
streamed to ``frames.csv`` with the truth, :mod:`rovertrack.results.frames`, and drawn into
``overlays/``); then

5. **metrics** against the ground truth (``metrics.json``,
   :func:`rovertrack.evaluation.metrics.traverse_metrics`).

Several traverses (:func:`run_batch`, :mod:`~rovertrack.pipeline.batch`) run in parallel
processes, each in its own folder (made beside it and swapped in when complete,
:mod:`~rovertrack.pipeline.outdir`), with ``summary.csv`` / ``summary.json``. Inputs are checked
as ``rovertrack validate`` checks them (:mod:`~rovertrack.pipeline.checks`). ``--resume`` keeps
finished work while the traverse's content is unchanged (:mod:`~rovertrack.pipeline.state`).
Reports and videos read these outputs (:mod:`rovertrack.evaluation.report`,
:mod:`rovertrack.evaluation.video`).
"""

from rovertrack.pipeline.batch import (
    EXIT_OK,
    EXIT_PROBLEMS,
    BatchOutcome,
    default_traverse,
    format_summary,
    run_batch,
)
from rovertrack.pipeline.traverse_run import TraverseOutcome, Work, run_traverse

__all__ = [
    "EXIT_OK",
    "EXIT_PROBLEMS",
    "BatchOutcome",
    "TraverseOutcome",
    "Work",
    "default_traverse",
    "format_summary",
    "run_batch",
    "run_traverse",
]
