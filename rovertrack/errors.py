"""The exception tree of rovertrack.

Only *unexpected* conditions are exceptions: malformed files, wrong shapes, impossible
requests.  Expected failures of a normal run (a lost track, an unreachable target) are
returned as values with a status and a reason.

The command line maps every :class:`RovertrackError` to a one-line message and a
non-zero exit; any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "CalibrationError",
    "ConfigError",
    "DatasetError",
    "FrameGraphError",
    "OutputError",
    "RovertrackError",
    "ShapeError",
]


class RovertrackError(Exception):
    """Base class of every error rovertrack raises on purpose."""


class ShapeError(RovertrackError, ValueError):
    """An array had the wrong shape or dtype; the message names what was expected."""


class CalibrationError(RovertrackError, ValueError):
    """A camera model or calibration file is malformed, degenerate or unsupported.

    The message names the file and the key or line where the problem is.
    """


class ConfigError(RovertrackError, ValueError):
    """A configuration key or value (simulator, tracker parameters) is unknown or invalid.

    The message names the key and what was expected, e.g.
    ``"scenario.step_m: expected a step in [0.05, 5] m, got -1.0"``.
    """


class DatasetError(RovertrackError, ValueError):
    """A traverse (manifest, table, image) is malformed or inconsistent."""


class OutputError(RovertrackError):
    """An output file or folder cannot be written (a missing or read-only folder, a full disk).

    The message names the file the command meant to write (never a temporary name) and the
    operating system's reason, e.g. ``"out/o.csv: cannot write the file (No space left on
    device)"``.
    """


class FrameGraphError(RovertrackError, KeyError):
    """A frame is unknown or two frames are not connected in a frame graph."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
