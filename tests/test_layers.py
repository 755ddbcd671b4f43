"""One-way layers: no module imports one of a higher layer (gcpo.layers), and the checker itself."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from gcpo.layers import LAYERS, Layer, check, layer_of, main
from tests.test_codedeps import _tree  # writes a synthetic source tree

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- the real code
def test_every_import_points_down_the_layers():
    report = check(ROOT)
    problems = [f"  {e.kind}: {e}" for e in report.edges] + [f"  in no layer: {p}" for p in report.unplaced]
    if problems:
        pytest.fail("imports against the layer map (gcpo/layers.py; python -m gcpo.layers):\n" + "\n".join(problems),
                    pytrace=False)  # fmt: skip


def test_the_map_places_the_package_and_the_entry_points():
    names = [layer.name for layer in LAYERS]
    assert layer_of("gcpo.files") == 0 and layer_of("gcpo") == names.index("env")  # __init__ registers the env ids
    assert layer_of("gcpo.envs.vvc_env") == names.index("env")
    assert layer_of("gcpo.demos.rollout") < layer_of("gcpo.rl.policies") < layer_of("gcpo.config")
    assert layer_of("gcpo.config") < layer_of("gcpo.pipeline") < layer_of("stages.evaluate")
    assert layer_of("gcpo.figures") < layer_of("gcpo.pipeline")
    assert layer_of("benchmarks.x") == layer_of("tests.x") == layer_of("stages.x") == len(LAYERS) - 1
    assert layer_of("gcpo.newthing") is None and layer_of("numpy") is None  # unplaced: the check names it
    assert LAYERS[-1].isolated


def test_cli_runs_as_a_module():
    p = subprocess.run([sys.executable, "-m", "gcpo.layers", "--map"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert "0 utilities: gcpo.files" in p.stdout and "1 env: gcpo, gcpo.envs" in p.stdout and "entry points" in p.stdout


# ---------------------------------------------------------------------------- a synthetic package
MAP = (
    Layer("base", ("pkg", "pkg.util")),
    Layer("mid", ("pkg.core", "pkg.extra")),
    Layer("top", ("pkg.app",)),
    Layer("scripts", ("scripts", "bench"), isolated=True),
)


BASE = {
    "pkg/__init__.py": "",
    "pkg/util.py": "import os\n",
    "pkg/core/__init__.py": "from .engine import run\n",  # relative, same layer
    "pkg/core/engine.py": "from pkg.util import x\nimport pkg.util\n\ndef run():\n    from ..util import y\n",
    "pkg/extra.py": "from pkg.core import run\n",  # same layer, another entry: allowed
    "pkg/app.py": "from pkg.core.engine import run\nfrom pkg import util\n",
    "scripts/go.py": "from pkg.app import main\n",
    "bench/b.py": "import pkg.core\n",
}


def _edges(tmp_path: Path, extra: dict[str, str]) -> list[tuple[str, int, str, str]]:
    _tree(tmp_path, {**BASE, **extra})
    r = check(tmp_path, MAP, exact=("pkg",))
    return sorted((e.path, e.line, e.target, e.kind) for e in r.edges)


def test_downward_and_same_layer_imports_pass(tmp_path):
    _tree(tmp_path, BASE)
    r = check(tmp_path, MAP, exact=("pkg",))
    assert r.ok and r.edges == [] and r.unplaced == [] and r.unused_entries == []
    assert r.modules["pkg.core"] == "pkg/core/__init__.py" and r.modules["scripts.go"] == "scripts/go.py"


def test_upward_imports_are_found_wherever_they_are_written(tmp_path):
    got = _edges(tmp_path, {
        "pkg/util.py": textwrap.dedent("""\
            import os
            from pkg.core import engine          # module level, a submodule
            def f():
                import pkg.app                   # inside a function
            class C:
                def m(self):
                    from pkg.core.engine import run   # inside a method
            try:
                from . import extra              # relative, under try
            except ImportError:
                pass
            import importlib
            importlib.import_module("pkg.app")
            from typing import TYPE_CHECKING
            if TYPE_CHECKING:
                from pkg.app import T            # never runs: not an edge
        """),
    })  # fmt: skip
    assert got == [
        ("pkg/util.py", 2, "pkg.core.engine", "upward"),
        ("pkg/util.py", 4, "pkg.app", "upward"),
        ("pkg/util.py", 7, "pkg.core.engine", "upward"),
        ("pkg/util.py", 9, "pkg.extra", "upward"),
        ("pkg/util.py", 13, "pkg.app", "upward"),
    ]


def test_the_named_module_counts_not_its_parents(tmp_path):
    # a name that a package's __init__ defines: an edge to the package (pkg.core, not pkg.core.engine);
    # ``import pkg.util`` names pkg.util only: pkg, its parent, which it also runs, is no target
    got = _edges(tmp_path, {"pkg/util.py": "from pkg.core import run\n", "pkg/app.py": "import pkg.util\n"})
    assert got == [("pkg/util.py", 1, "pkg.core", "upward")]


def test_the_package_init_is_checked_like_a_module(tmp_path):
    got = _edges(tmp_path, {"pkg/__init__.py": "from pkg import core  # registers something\n"})
    assert got == [("pkg/__init__.py", 1, "pkg.core", "upward")]


def test_entry_points_do_not_import_each_other(tmp_path):
    got = _edges(tmp_path, {"bench/helper.py": "X = 1\n", "bench/b.py": "from bench.helper import X\n",
                            "scripts/go.py": "from bench.helper import X\n"})  # fmt: skip
    assert got == [("scripts/go.py", 1, "bench.helper", "across")]  # inside bench: fine


def test_unplaced_modules_and_unused_entries_are_reported(tmp_path):
    _tree(tmp_path, {**BASE, "pkg/new.py": "import os\n"})
    r = check(tmp_path, (*MAP, Layer("gone", ("pkg.removed",))), exact=("pkg",))
    assert r.unplaced == ["pkg/new.py"] and not r.ok
    assert r.unused_entries == ["pkg.removed"]


def test_cli_lists_the_edges_and_exits_1(tmp_path, capsys, monkeypatch):
    import gcpo.layers as layers

    _tree(tmp_path, {**BASE, "pkg/util.py": "from pkg.app import main\n"})
    monkeypatch.setattr(layers, "LAYERS", MAP)
    monkeypatch.setattr(layers, "_EXACT", ("pkg",))
    assert main(["--root", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "1 upward imports" in out and "pkg/util.py:1: pkg.util [base] -> pkg.app [top]" in out
    (tmp_path / "pkg/util.py").write_text("import os\n")
    assert main(["--root", str(tmp_path)]) == 0
    assert "ok:" in capsys.readouterr().out
