"""The package's import graph: no cycles, and the layers of the package docstring.

Every module of ``rovertrack`` is parsed (not imported) and every import statement counts:
module level, inside functions and under ``TYPE_CHECKING``. ``from a.b import c`` is an edge to
the module ``a.b.c`` when there is one, else to ``a.b``; the parents a module's import runs
implicitly (``a`` for ``a.b``) are not edges.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "rovertrack"

# Below everything: no rovertrack imports of their own but these.
BASE = ("rovertrack", "rovertrack.errors", "rovertrack.fileio", "rovertrack.configvalues",
        "rovertrack.provenance")  # fmt: skip
# The tracking runner (the stages of a run over a traverse) uses the handoff to start the body
# cameras, so it sits above handoff and registration, not with the tracking core;
# ``rovertrack.tracking`` itself re-exports the runner's functions.
RUNNER = ("rovertrack.tracking", "rovertrack.tracking.run", "rovertrack.tracking.handoff_start")
RUNNER_PREFIX = "rovertrack.tracking.run_"
# Lowest first (the package docstring's order); a module may import its own layer and those
# below it. ``results`` (the results files, written by the runner and the pipeline, read by the
# reports) sits just above the tracking core whose TrackResult it stores; ``placement`` (the
# arm's base placement) is part of the ``navigation`` layer.
LAYERS = ("base", "geometry", "calib", "datasets", "pointing", "tracking", "results", "handoff",
          "registration", "navigation", "runner", "evaluation")  # fmt: skip
# Known violations of the layers, each with its reason. Remove a line when the import goes.
EXCEPTIONS = {
    # handoff.core's registration-corrected handoff (the paper's suggested improvement) calls
    # the registration: registration is used by the handoff, not after it.
    ("rovertrack.handoff.core", "rovertrack.registration"),
    ("rovertrack.handoff.core", "rovertrack.registration.register"),
}


def _modules(root: Path = PACKAGE) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path, modules: Mapping[str, Path]) -> set[str]:
    """The modules of ``modules`` that ``name`` imports, and ``"click"`` if it imports click."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = ".".join([*base, *([node.module] if node.module else [])])
            else:
                mod = node.module or ""
            for a in node.names:
                sub = f"{mod}.{a.name}"
                found.add(sub if sub in modules else mod)
    out: set[str] = set()
    for mod in found:
        if mod.split(".")[0] == "click":
            out.add("click")
            continue
        while mod not in modules and "." in mod:
            mod = mod.rsplit(".", 1)[0]
        if mod in modules and mod != name:
            out.add(mod)
    return out


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in graph:
                    continue
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return out


def _layer(module: str) -> str | None:
    """The layer of a module (None: a package outside the layers, e.g. sim, pipeline, cli)."""
    if module in BASE:
        return "base"
    if module in RUNNER or module.startswith(RUNNER_PREFIX):
        return "runner"
    top = module.split(".")[1]
    if top == "placement":
        return "navigation"
    return top if top in LAYERS else None


GRAPH = _graph()


def test_the_graph_sees_every_kind_of_import() -> None:
    # module level, function-local (run_near imports handoff.stereo inside its functions),
    # TYPE_CHECKING (tracking.run_state) and "from package import submodule"
    assert "rovertrack.tracking.run_state" in GRAPH["rovertrack.tracking.run"]
    assert "rovertrack.handoff.stereo" in GRAPH["rovertrack.tracking.run_near"]
    assert "rovertrack.datasets" in GRAPH["rovertrack.tracking.run_state"]
    assert "rovertrack.tracking.ncc" in GRAPH["rovertrack.handoff.match"]
    assert "click" in GRAPH["rovertrack.cli.main"]
    assert len(GRAPH) > 100


def test_cycle_finder_on_a_small_graph() -> None:
    g = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a", "e"}, "e": set(), "f": {"f"}}
    assert _cycles(g) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles() -> None:
    cycles = _cycles(GRAPH)
    assert cycles == [], "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_layers_import_only_their_own_and_lower_layers() -> None:
    bad = []
    for module, deps in sorted(GRAPH.items()):
        a = _layer(module)
        if a is None:
            continue
        for dep in sorted(deps - {"click"}):
            b = _layer(dep)
            if (module, dep) in EXCEPTIONS:
                continue
            if b is None or LAYERS.index(b) > LAYERS.index(a):
                bad.append(f"{module} ({a}) -> {dep} ({b or 'outside the layers'})")
    assert bad == [], "\n".join(bad)


@pytest.mark.parametrize("forbidden", ["rovertrack.pipeline", "rovertrack.tuning", "runner"])
def test_evaluation_reads_results_and_never_runs_tracking(forbidden: str) -> None:
    bad = [
        f"{m} -> {d}"
        for m, deps in GRAPH.items()
        if m.startswith("rovertrack.evaluation")
        for d in deps
        if (_layer(d) == "runner" if forbidden == "runner" else d.startswith(forbidden))
    ]
    assert bad == []


def test_only_the_command_line_imports_click() -> None:
    bad = [m for m, deps in GRAPH.items() if "click" in deps and not m.startswith("rovertrack.cli")]
    assert bad == []
