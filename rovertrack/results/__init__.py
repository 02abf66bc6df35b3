"""The results of a run on disk: written by the tracking and the pipeline, read by the reports.

* :mod:`~rovertrack.results.frames`: ``frames.csv``, one row per image of a pipeline run, the
  tracker's answer next to the truth (:data:`FRAME_COLUMNS`, :func:`frame_row`,
  :func:`format_rows`, :func:`read_frames`, :func:`row_to_result`);
* :mod:`~rovertrack.results.tracks`: ``rovertrack track``'s ``results.csv`` with its
  ``params.json`` and ``provenance.json`` (:func:`write_results`, :func:`read_results`).

The package sits just above the tracking core (it stores
:class:`~rovertrack.tracking.result.TrackResult` rows) and below the runner, the pipeline and
:mod:`rovertrack.evaluation`, which reads saved results and never runs tracking.
"""

from rovertrack.results.frames import FRAME_COLUMNS, FRAMES_NAME, read_frames, row_to_result
from rovertrack.results.tracks import read_results, write_results

__all__ = [
    "FRAMES_NAME",
    "FRAME_COLUMNS",
    "read_frames",
    "read_results",
    "row_to_result",
    "write_results",
]
