"""The ``rovertrack`` command group.

Sub-commands are imported lazily so that ``rovertrack --help`` stays fast and never imports
open3d or torch. Every :class:`~rovertrack.errors.RovertrackError` becomes one line on stderr and
exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import importlib
from typing import Any

import click

from rovertrack import __version__

# name -> (module, attribute, one-line help). Help text lives here so --help imports nothing.
_COMMANDS: dict[str, tuple[str, str, str]] = {
    "approach": (
        "rovertrack.cli.approach",
        "approach",
        "Closed loop in the simulator: rovertrack drives to the target and places the arm.",
    ),
    "calib": ("rovertrack.cli.calib", "calib", "Inspect, convert and use camera models."),
    "contact-sheet": (
        "rovertrack.cli.evaluation",
        "contact_sheet",
        "Thumbnails of a traverse's images with the true target marked.",
    ),
    "designate": (
        "rovertrack.cli.pointing",
        "designate",
        "3D point under a designated pixel of a stereo pair, with its uncertainty.",
    ),
    "handoff": (
        "rovertrack.cli.handoff",
        "handoff",
        "Hand the target from the mast to a body camera at one stop (dense stereo).",
    ),
    "import": (
        "rovertrack.cli.importers",
        "import_group",
        "Import traverses (PDS3, Mars 2020 products, ROS bags).",
    ),
    "init": (
        "rovertrack.cli.datasets",
        "init",
        "Write a traverse template (manifest and table header) from a rover description.",
    ),
    "navigate": (
        "rovertrack.cli.navigation",
        "navigate",
        "Per stop: the traversability map and the drive arc chosen against the one driven.",
    ),
    "place": (
        "rovertrack.cli.placement",
        "place",
        "Per base-placement stop: the rover move maximising arm manipulability, the IK pose.",
    ),
    "point": ("rovertrack.cli.pointing", "point", "Exact mast pointing: pan/tilt onto a pixel."),
    "report": (
        "rovertrack.cli.pipeline",
        "report",
        "Write a run's self-contained HTML report (report.html).",
    ),
    "run": (
        "rovertrack.cli.pipeline",
        "run",
        "Run traverses end to end: frames.csv, metrics.json, overlays.",
    ),
    "simulate": ("rovertrack.cli.sim", "simulate", "Simulate a Mars-Yard traverse with truth."),
    "track": (
        "rovertrack.cli.tracking",
        "track",
        "Track the designated target through a traverse (results.csv).",
    ),
    "tune": (
        "rovertrack.cli.tune",
        "tune",
        "Tune tracker parameters against ground truth (optuna, local or dask).",
    ),
    "validate": ("rovertrack.cli.datasets", "validate", "Check a traverse; report every problem."),
    "video": (
        "rovertrack.cli.pipeline",
        "video",
        "Write a run's overlay video (H.264 MP4), mast and body views side by side.",
    ),
}

EXIT_USAGE = 2


class LazyGroup(click.Group):
    """A click group whose sub-commands are imported only when used."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted([*super().list_commands(ctx), *_COMMANDS])

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in _COMMANDS:
            module, attr, _ = _COMMANDS[cmd_name]
            cmd = getattr(importlib.import_module(module), attr)
            assert isinstance(cmd, click.Command)
            return cmd
        return super().get_command(ctx, cmd_name)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, _COMMANDS[name][2]) for name in sorted(_COMMANDS)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx: click.Context) -> Any:
        from rovertrack.errors import RovertrackError

        try:
            return super().invoke(ctx)
        except RovertrackError as err:
            click.echo(f"error: {err}", err=True)
            ctx.exit(EXIT_USAGE)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="rovertrack")
def cli() -> None:
    """Re-run a planetary rover's target tracking offline on recorded traverses.

    \b
    Example:
      rovertrack simulate out/t --preset small && rovertrack run out/t -o out/run
    """


EXIT_TERMINATED = 128 + 15  # the shell's code for SIGTERM


def _on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM as an exception in the main thread, so that ``finally`` and ``except
    BaseException`` blocks run (an atomic write removes its temporary file) before the exit."""
    raise SystemExit(EXIT_TERMINATED)


def install_sigterm_handler() -> None:
    """Make SIGTERM end the process through :class:`SystemExit` (exit code 143) instead of
    killing it where it stands; called by :func:`main` (the main thread only)."""
    import signal

    signal.signal(signal.SIGTERM, _on_sigterm)


def main() -> None:
    """Console-script entry point."""
    install_sigterm_handler()
    cli(prog_name="rovertrack")


if __name__ == "__main__":  # pragma: no cover
    main()
