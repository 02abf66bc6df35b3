"""Every command's and sub-command's ``--help`` ends with an example of its use."""

from __future__ import annotations

import re

import click
import pytest
from click.testing import CliRunner

from rovertrack.cli.main import cli


def _walk(group: click.Group, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    ctx = click.Context(group, info_name=path[-1] if path else "rovertrack")
    out: list[tuple[str, ...]] = []
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        assert cmd is not None, f"{' '.join((*path, name))}: listed but not found"
        out.append((*path, name))
        if isinstance(cmd, click.Group):
            out += _walk(cmd, (*path, name))
    return out


COMMANDS = [(), *_walk(cli)]


def test_the_walk_finds_every_command() -> None:
    names = {" ".join(c) for c in COMMANDS}
    assert {"init", "calib", "calib convert", "calib move", "track", "import", "validate"} <= names


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "rovertrack")
def test_help_has_an_example(command: tuple[str, ...]) -> None:
    result = CliRunner().invoke(cli, [*command, "--help"])
    assert result.exit_code == 0, result.output
    m = re.search(r"(?m)^\s*Examples?:\s*\n((?:\s+rovertrack .*\n?)+)", result.output)
    assert m is not None, f"rovertrack {' '.join(command)} --help has no 'Example:' section"
    for line in m.group(1).splitlines():
        if command and line.strip().startswith("rovertrack "):
            # An example names this command (the group's own example names one of its commands).
            assert line.split()[1] == command[0], line
