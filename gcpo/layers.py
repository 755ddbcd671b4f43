"""The layers of the code, bottom to top, and the check that every import points down.

This module is the one place the layer map is written (:data:`LAYERS`). A module may import
modules of its own layer and of the layers below it; an import of a module of a higher layer is an
*upward edge*. The top layer holds the entry points (the DVC stage scripts, the benchmarks, the
tests): nothing imports them, and they do not import each other (a test that needs what a
benchmark computes gets it from the package, or runs the benchmark as a command).

Layer map (bottom first; an entry covers the module and its submodules, the longest entry wins)::

    0 utilities       gcpo.files, gcpo.determinism, gcpo.quality, gcpo.codedeps, gcpo.layers,
                      gcpo.repo, gcpo.compute, gcpo.experiments
    1 env             gcpo (the package's own __init__), gcpo.envs, gcpo.tasks
    2 tasks data      gcpo.curriculum, gcpo.demos
    3 learners        gcpo.rl, gcpo.baselines
    4 outputs         gcpo.figures
    5 params          gcpo.config, gcpo.stage_cli
    6 stage bodies    gcpo.pipeline
    7 entry points    stages, benchmarks, tests     (isolated: no imports between them)

Why these places:

- ``gcpo`` itself (``gcpo/__init__.py``) pins the CPU instruction set (``gcpo.determinism``) and
  registers the gymnasium ids (``gcpo.envs``), so it sits with the env. Python runs it before
  every module of the package, so importing a utility loads the env too; the utilities
  themselves import nothing above them.
- ``gcpo.config`` (every params section as a typed dataclass) sits above the learners: the
  library (env, demonstrations, curriculum, learners) takes plain arguments and never reads
  ``params.yaml``; the stage bodies turn params into those arguments. ``gcpo.stage_cli`` (the
  stages' argument parser and error reporting) reads ``gcpo.config``'s errors, so it sits with it.
- The figures (``gcpo.figures``) draw what they are given: the stage bodies call them, they call
  no stage body and read no params.
- ``gcpo.compute`` (where the fanned-out work runs: local processes or Ray tasks) is a utility:
  the demonstrations' grid collection (``gcpo.demos``) and the stage bodies both hand it work, so
  it sits below both, takes the functions to run and the ``compute`` section as arguments and
  imports nothing above it (the section's dataclass, ``gcpo.config``, reads its backend names).
- ``gcpo.experiments`` (many experiments: it drives the ``dvc`` command line) is a utility: it
  imports no other module of the package and runs none of the pipeline in its own process.
- ``gcpo.tasks`` (the Reach and PointMaze envs, each with its demonstrator) sits with the F-16's
  env: a task module imports its simulator and nothing of the package above the env.
- ``gcpo.demos`` and ``gcpo.curriculum`` share a layer: both are data the learners consume (the
  demonstrations, the goal buffer and its samplers) and neither needs a learner.

What counts as an import is what :func:`gcpo.codedeps.module_imports` finds by reading the code
(no import runs): every ``import`` / ``from ... import`` at module level or inside a function,
class, ``if`` or ``try``, relative imports made absolute, ``importlib.import_module("...")``
with a literal name; only those under ``if TYPE_CHECKING:`` are skipped. An edge goes to the
module an import names, not to its parent packages (``from gcpo.rl.policies import x`` is an edge
to ``gcpo.rl.policies``; the ``gcpo/__init__.py`` it also runs is checked on its own).

A module no entry covers is reported as *unplaced* (a new module has to be given a layer), and
fails the check like an upward edge. Entries that cover no module are listed as a note.

CLI::

    python -m gcpo.layers           # every upward edge and unplaced module; exit 1 if any
    python -m gcpo.layers --map     # the layer map, with the modules each layer holds today

``tests/test_layers.py`` runs the check and fails naming each edge.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from gcpo.codedeps import _module_name, module_imports

__all__ = ["LAYERS", "Edge", "Layer", "Report", "check", "layer_of", "main"]


@dataclass(frozen=True)
class Layer:
    name: str
    modules: tuple[str, ...]
    """dotted names; each covers the module and its submodules"""
    isolated: bool = False
    """its entries may not import each other (the entry points)"""


LAYERS: tuple[Layer, ...] = (
    Layer("utilities", ("gcpo.files", "gcpo.determinism", "gcpo.quality", "gcpo.codedeps", "gcpo.layers",
                        "gcpo.repo", "gcpo.compute", "gcpo.experiments")),  # fmt: skip
    Layer("env", ("gcpo", "gcpo.envs", "gcpo.tasks")),
    Layer("tasks data", ("gcpo.curriculum", "gcpo.demos")),
    Layer("learners", ("gcpo.rl", "gcpo.baselines")),
    Layer("outputs", ("gcpo.figures",)),
    Layer("params", ("gcpo.config", "gcpo.stage_cli")),
    Layer("stage bodies", ("gcpo.pipeline",)),
    Layer("entry points", ("stages", "benchmarks", "tests"), isolated=True),
)
"""bottom first; the one place the layer map is written (see the module's docstring)"""

_EXACT = ("gcpo",)
"""entries that cover only the module itself (the package's ``__init__``), not its submodules"""


def _entry_of(module: str, layers: Sequence[Layer], exact: Sequence[str]) -> tuple[int, str] | None:
    """(layer index, entry) of the longest entry covering ``module``; None if none does."""
    best: tuple[int, str] | None = None
    for i, layer in enumerate(layers):
        for e in layer.modules:
            hit = module == e or (e not in exact and module.startswith(e + "."))
            if hit and (best is None or len(e) > len(best[1])):
                best = (i, e)
    return best


def layer_of(module: str, layers: Sequence[Layer] = LAYERS, exact: Sequence[str] = _EXACT) -> int | None:
    """The index (0 = bottom) of the layer holding ``module``; None if no entry covers it."""
    hit = _entry_of(module, layers, exact)
    return None if hit is None else hit[0]


@dataclass(frozen=True)
class Edge:
    """``source`` (a module, written in ``path`` at ``line``) imports ``target`` against the layers."""

    path: str
    line: int
    source: str
    target: str
    source_layer: str
    target_layer: str
    kind: str  # "upward" or "across" (between two entries of an isolated layer)

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.source} [{self.source_layer}] -> {self.target} [{self.target_layer}]"


@dataclass
class Report:
    edges: list[Edge]
    unplaced: list[str]  # repo-relative files of modules no entry covers
    unused_entries: list[str]  # entries covering no module
    modules: dict[str, str]  # module -> repo-relative path, every module read

    @property
    def ok(self) -> bool:
        return not self.edges and not self.unplaced


def _hidden(rel: Path) -> bool:
    return any(part.startswith(".") or part == "__pycache__" for part in rel.parts)


def _source_files(root: Path, tops: Sequence[str]) -> list[Path]:
    out: list[Path] = []
    for top in tops:
        base = root / top
        if base.is_file() and base.suffix == ".py":
            out.append(base)
        elif base.is_dir():
            out += sorted(p for p in base.rglob("*.py") if not _hidden(p.relative_to(root)))
    return out


def check(
    root: Path | str, layers: Sequence[Layer] = LAYERS, *, exact: Sequence[str] = _EXACT
) -> Report:
    """Read every module under the layers' top-level names in ``root`` and check its imports."""
    root = Path(root).resolve()
    tops = sorted({e.split(".")[0] for layer in layers for e in layer.modules})
    modules: dict[str, str] = {}
    edges: list[Edge] = []
    unplaced: list[str] = []
    for f in _source_files(root, tops):
        rel = f.relative_to(root).as_posix()
        name, _ = _module_name(f, root, tops)
        if name is None:  # pragma: no cover (every file read is under one of tops)
            continue
        modules[name] = rel
        src = _entry_of(name, layers, exact)
        if src is None:
            unplaced.append(rel)
            continue
        for line, target in module_imports(f, root, packages=tops):
            dst = _entry_of(target, layers, exact)
            if dst is None or target == name:
                continue  # an unplaced target is reported as a module (or does not exist)
            si, se = src
            di, de = dst
            if di > si:
                kind = "upward"
            elif di == si and layers[si].isolated and se != de:
                kind = "across"
            else:
                continue
            edges.append(Edge(rel, line, name, target, layers[si].name, layers[di].name, kind))
    unused = [e for layer in layers for e in layer.modules
              if not any(m == e or (e not in exact and m.startswith(e + ".")) for m in modules)]  # fmt: skip
    return Report(edges=edges, unplaced=unplaced, unused_entries=unused, modules=modules)


def _map_text(report: Report, layers: Sequence[Layer], exact: Sequence[str]) -> str:
    lines = []
    for i, layer in enumerate(layers):
        held = sorted(m for m in report.modules if layer_of(m, layers, exact) == i)
        flag = "  (isolated: its entries do not import each other)" if layer.isolated else ""
        lines.append(f"{i} {layer.name}: {', '.join(layer.modules)}{flag}")
        lines.append(f"    {len(held)} modules" + (f": {', '.join(held)}" if len(held) <= 12 else ""))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m gcpo.layers",
        description="List every import that points up the layer map (gcpo/layers.py); exit 1 if any.",
    )
    ap.add_argument("--root", default=".", help="repository root (default: .)")
    ap.add_argument("--map", action="store_true", help="print the layer map and the modules each layer holds")
    args = ap.parse_args(argv)
    report = check(args.root, LAYERS, exact=_EXACT)
    if args.map:
        print(_map_text(report, LAYERS, _EXACT))
        return 0
    up = [e for e in report.edges if e.kind == "upward"]
    across = [e for e in report.edges if e.kind == "across"]
    if up:
        print(f"{len(up)} upward imports (a module importing one of a higher layer):")
        print("\n".join(f"  {e}" for e in up))
    if across:
        print(f"{len(across)} imports between entry points (stages, benchmarks, tests import none of each other):")
        print("\n".join(f"  {e}" for e in across))
    if report.unplaced:
        print(f"{len(report.unplaced)} modules in no layer (give each a place in gcpo/layers.py LAYERS):")
        print("\n".join(f"  {p}" for p in report.unplaced))
    if report.unused_entries:
        print(f"note: layer entries naming no module: {', '.join(report.unused_entries)}")
    if report.ok:
        print(f"ok: {len(report.modules)} modules, every import points down the {len(LAYERS)} layers")
    return 0 if report.ok else 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
