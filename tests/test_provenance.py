"""Tests of rovertrack.provenance."""

from __future__ import annotations

import sys

from rovertrack import __version__
from rovertrack.provenance import git_revision, provenance


def test_provenance_names_version_revision_and_command() -> None:
    p = provenance(None, params={"a": 1})
    assert p["version"] == __version__ and p["command"] == sys.argv and p["params"] == {"a": 1}
    rev = git_revision()
    assert rev is None or (len(rev) == 40 and int(rev, 16) >= 0)  # a checkout or not
    assert p["git_revision"] == rev
