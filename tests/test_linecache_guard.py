"""The root conftest's guard of ``linecache.checkcache`` against entries that vanish mid-loop."""

from __future__ import annotations

import linecache

import pytest


class _Vanishing(dict[str, object]):
    """A cache whose first read of ``trigger`` removes ``victim`` (as a finalizer would)."""

    def __init__(self, *args: object, trigger: str, victim: str) -> None:
        super().__init__(*args)
        self.trigger, self.victim, self.fired = trigger, victim, False

    def __getitem__(self, key: str) -> object:
        if key == self.trigger and not self.fired:
            self.fired = True
            self.pop(self.victim, None)
        return super().__getitem__(key)


def test_an_entry_removed_during_checkcache_is_tolerated(monkeypatch: pytest.MonkeyPatch) -> None:
    lazy = (lambda: ["x = 1\n"],)  # a lazy entry: checkcache leaves it as it is

    def cache() -> _Vanishing:
        return _Vanishing({"<a>": lazy, "<b>": lazy}, trigger="<a>", victim="<b>")

    monkeypatch.setattr(linecache, "cache", cache())
    with pytest.raises(KeyError, match="<b>"):
        linecache.checkcache.__wrapped__()  # type: ignore[attr-defined]  # the stdlib's loop
    guarded = cache()
    monkeypatch.setattr(linecache, "cache", guarded)
    linecache.checkcache()
    assert guarded.fired and "<b>" not in guarded and "<a>" in guarded
