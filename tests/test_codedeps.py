"""Code deps: every stage of dvc.yaml declares the import closure of its script (gcpo.codedeps)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from gcpo.codedeps import (
    check_stages,
    compact_deps,
    covers,
    import_closure,
    main,
    rewrite_deps,
    stage_closures,
)

ROOT = Path(__file__).resolve().parents[1]
DVC_YAML = ROOT / "dvc.yaml"
REPORTS = check_stages(DVC_YAML, ROOT)


# ---------------------------------------------------------------------------- the real pipeline
@pytest.mark.parametrize("stage", sorted(REPORTS))
def test_every_stage_declares_its_import_closure(stage):
    r = REPORTS[stage]
    assert r["scripts"], f"{stage}: no python script found in its cmd"
    assert not r["missing"], (
        f"dvc.yaml stage {stage!r} runs {r['scripts']} but its deps miss {r['missing']} "
        "(python -m gcpo.codedeps --write fixes dvc.yaml)"
    )


def test_all_stages_are_checked():
    assert {"collect_demos", "report", "train_gcpo_no_pretrain"} <= set(REPORTS)
    assert {f"evaluate@{k}" for k in ("bc", "gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain", "sac_her_mega")} <= set(
        REPORTS
    )
    assert {"train_gcpo@gcpo", "train_gcpo@gcpo_no_curriculum"} <= set(REPORTS)


def test_evaluate_closure_has_the_env_and_the_policies():
    closure = import_closure("stages/evaluate.py", ROOT)
    assert "stages/evaluate.py" in closure  # the script itself
    for f in ("gcpo/envs/vvc_env.py", "gcpo/rl/policies.py", "gcpo/__init__.py", "gcpo/envs/__init__.py"):
        assert f in closure, f
    assert closure == sorted(closure)
    assert stage_closures(DVC_YAML, ROOT)["evaluate@gcpo"] == closure


def test_data_deps_are_not_code():
    assert REPORTS["train_gcpo@gcpo"]["data_deps"] == ["models/warmup", "data/demos/d0"]
    assert REPORTS["evaluate@bc"]["data_deps"] == ["models/bc"]  # ${item.models} filled in


def test_cli_on_the_real_pipeline(capsys):
    assert main(["--dvc-yaml", str(DVC_YAML)]) == 0
    out = capsys.readouterr().out
    assert "evaluate@gcpo: ok" in out


# ---------------------------------------------------------------------------- synthetic packages
def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    return root


def _closure(tmp_path: Path, files: dict[str, str], script: str = "stages/run.py") -> set[str]:
    _tree(tmp_path, files)
    return set(import_closure(tmp_path / script, tmp_path))


def test_import_dotted_runs_every_package_init(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "import sys\nimport gcpo.x.y\n",
        "gcpo/__init__.py": "", "gcpo/x/__init__.py": "", "gcpo/x/y.py": "", "gcpo/x/z.py": "", "gcpo/w.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/x/__init__.py", "gcpo/x/y.py"}


def test_import_as(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "import gcpo.x.y as yy\n",
        "gcpo/__init__.py": "", "gcpo/x/__init__.py": "", "gcpo/x/y.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/x/__init__.py", "gcpo/x/y.py"}


def test_from_import_submodule_or_name(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "from gcpo.x import y, NAME\nfrom gcpo.v import thing\n",
        "gcpo/__init__.py": "", "gcpo/x/__init__.py": "NAME = 1\n", "gcpo/x/y.py": "", "gcpo/x/NAMEX.py": "",
        "gcpo/v.py": "thing = 2\n", "gcpo/v2.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/x/__init__.py", "gcpo/x/y.py", "gcpo/v.py"}


def test_from_package_import_module_as(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "from gcpo import pipeline as pl\n",
        "gcpo/__init__.py": "", "gcpo/pipeline.py": "", "gcpo/other.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/pipeline.py"}


def test_imports_inside_functions_methods_conditionals_and_try(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": """
            import os
            def main():
                from gcpo.infunc import f
            class K:
                from gcpo import inclass
                def m(self):
                    import gcpo.inmethod
            if os.environ.get("X"):
                import gcpo.inif
            else:
                from gcpo.inelse import e
            try:
                import gcpo.intry
            except ImportError:
                import gcpo.inexcept
            with open(__file__):
                import gcpo.inwith
            lam = lambda: __import__("gcpo.indunder")
            def dyn():
                import importlib
                return importlib.import_module("gcpo.indynamic")
        """,
        **{f"gcpo/{m}.py": "" for m in ("infunc", "inclass", "inmethod", "inif", "inelse", "intry", "inexcept",
                                        "inwith", "indunder", "indynamic", "never")},
        "gcpo/__init__.py": "",
    })  # fmt: skip
    expect = {"stages/run.py", "gcpo/__init__.py"} | {
        f"gcpo/{m}.py"
        for m in ("infunc", "inclass", "inmethod", "inif", "inelse", "intry", "inexcept", "inwith", "indunder",
                  "indynamic")
    }  # fmt: skip
    assert got == expect


def test_type_checking_imports_never_run(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": """
            from typing import TYPE_CHECKING
            import typing
            if TYPE_CHECKING:
                import gcpo.typeonly
            else:
                import gcpo.runtime
            if typing.TYPE_CHECKING:
                from gcpo import typeonly2
        """,
        "gcpo/__init__.py": "", "gcpo/typeonly.py": "", "gcpo/typeonly2.py": "", "gcpo/runtime.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/runtime.py"}


def test_relative_imports_and_transitive_closure(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "import gcpo.a\n",
        "gcpo/__init__.py": "",
        "gcpo/top.py": "",
        "gcpo/a/__init__.py": "from .b import thing\n",  # relative, from a package __init__
        "gcpo/a/b.py": "from . import c\nthing = 1\n",  # from . import module
        "gcpo/a/c.py": "def f():\n    from ..top import q\n    from .sub import deep\n",  # parent, function-level
        "gcpo/a/sub/__init__.py": "",
        "gcpo/a/sub/deep.py": "from ... import nothing_above_gcpo\nfrom .. import d\n",  # beyond the top: ignored
        "gcpo/a/d.py": "",
        "gcpo/a/unused.py": "",
    })  # fmt: skip
    assert got == {
        "stages/run.py", "gcpo/__init__.py", "gcpo/top.py", "gcpo/a/__init__.py", "gcpo/a/b.py", "gcpo/a/c.py",
        "gcpo/a/sub/__init__.py", "gcpo/a/sub/deep.py", "gcpo/a/d.py",
    }  # fmt: skip


def test_package_init_imports_are_followed(tmp_path):
    # like gcpo/__init__.py importing gcpo.envs: importing anything of the package runs it
    got = _closure(tmp_path, {
        "stages/run.py": "from gcpo.config import X\n",
        "gcpo/__init__.py": "from gcpo import envs\n",
        "gcpo/config.py": "X = 1\n",
        "gcpo/envs/__init__.py": "from gcpo.envs.sim import Sim\n",
        "gcpo/envs/sim.py": "import jsbsim\n",
        "gcpo/envs/extra.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/config.py", "gcpo/envs/__init__.py",
                   "gcpo/envs/sim.py"}  # fmt: skip


def test_other_packages_cycles_star_and_namespace_packages(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "import numpy\nimport gcpoextra\nfrom . import sibling\nimport gcpo.p\n"
                         "from gcpo.s import *\nimport gcpo.ns.m\n",
        "stages/sibling.py": "",
        "gcpoextra.py": "",
        "gcpo/__init__.py": "",
        "gcpo/p.py": "import gcpo.q\n",
        "gcpo/q.py": "from gcpo import p\n",  # a cycle
        "gcpo/s/__init__.py": "", "gcpo/s/inner.py": "",
        "gcpo/ns/m.py": "",  # gcpo/ns has no __init__.py
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/p.py", "gcpo/q.py", "gcpo/s/__init__.py",
                   "gcpo/ns/m.py"}  # fmt: skip


def test_module_names_and_files_inside_the_package(tmp_path):
    _tree(tmp_path, {
        "gcpo/__init__.py": "", "gcpo/demos/__init__.py": "", "gcpo/demos/collect.py": "from .rollout import r\n",
        "gcpo/demos/rollout.py": "",
    })  # fmt: skip
    expect = ["gcpo/__init__.py", "gcpo/demos/__init__.py", "gcpo/demos/collect.py", "gcpo/demos/rollout.py"]
    assert import_closure("gcpo.demos.collect", tmp_path) == expect
    assert import_closure(tmp_path / "gcpo/demos/collect.py", tmp_path) == expect
    assert import_closure("gcpo/demos/collect.py", tmp_path) == expect  # relative to root
    with pytest.raises(FileNotFoundError):
        import_closure("gcpo.demos.nothing", tmp_path)
    with pytest.raises(FileNotFoundError):
        import_closure("stages/nothing.py", tmp_path)


def test_other_package_names(tmp_path):
    got = import_closure(
        _tree(tmp_path, {"run.py": "import mypkg.a\nimport gcpo\n", "mypkg/__init__.py": "", "mypkg/a.py": "",
                         "gcpo/__init__.py": ""}) / "run.py",
        tmp_path, packages=("mypkg",),
    )  # fmt: skip
    assert got == ["mypkg/__init__.py", "mypkg/a.py", "run.py"]


def test_a_syntax_error_names_the_file(tmp_path):
    with pytest.raises(SyntaxError, match="broken.py"):
        _closure(tmp_path, {"stages/run.py": "import gcpo.broken\n", "gcpo/__init__.py": "", "gcpo/broken.py": "def ("})


# ---------------------------------------------------------------------------- dvc.yaml handling
PIPE = {
    "gcpo/__init__.py": "",
    "gcpo/config.py": "",
    "gcpo/lib/__init__.py": "",
    "gcpo/lib/a.py": "",
    "gcpo/lib/b.py": "",
    "gcpo/tool.py": "",
    "stages/one.py": "from gcpo import config\nimport gcpo.lib.a\n",
    "stages/two.py": "import gcpo.lib.a, gcpo.lib.b\n",
    "dvc.yaml": """\
        # a comment that stays
        stages:
          one:
            cmd: python stages/one.py --out x
            deps:
              - data/in   # data
              - stages/one.py
              - gcpo/lib
            params:
              - one
            outs:
              - x
          two:
            foreach:
              k1: {src: data/k1}
              k2: {src: data/k2}
            do:
              cmd: python stages/two.py --key ${key} && echo done
              deps:
                - ${item.src}
                - stages/two.py
              outs:
                - y/${key}
          three:
            cmd: python -m gcpo.tool
            deps:
              - gcpo/tool.py
        """,
}


def test_stage_closures_expand_foreach_and_python_dash_m(tmp_path):
    _tree(tmp_path, PIPE)
    got = stage_closures(tmp_path / "dvc.yaml", tmp_path)
    assert set(got) == {"one", "two@k1", "two@k2", "three"}
    assert got["one"] == ["gcpo/__init__.py", "gcpo/config.py", "gcpo/lib/__init__.py", "gcpo/lib/a.py",
                          "stages/one.py"]  # fmt: skip
    assert got["two@k1"] == got["two@k2"] == ["gcpo/__init__.py", "gcpo/lib/__init__.py", "gcpo/lib/a.py",
                                               "gcpo/lib/b.py", "stages/two.py"]  # fmt: skip
    assert got["three"] == ["gcpo/__init__.py", "gcpo/tool.py"]


def test_check_reports_missing_and_over_declared(tmp_path):
    _tree(tmp_path, PIPE)
    r = check_stages(tmp_path / "dvc.yaml", tmp_path)
    assert r["one"]["missing"] == ["gcpo/__init__.py", "gcpo/config.py"]
    assert r["one"]["extra"] == ["gcpo/lib/b.py"]  # the folder dep covers a file one never imports
    assert r["one"]["data_deps"] == ["data/in"]
    assert r["two@k2"]["data_deps"] == ["data/k2"]
    assert r["two@k1"]["missing"] == ["gcpo/__init__.py", "gcpo/lib/__init__.py", "gcpo/lib/a.py", "gcpo/lib/b.py"]
    assert r["three"]["missing"] == ["gcpo/__init__.py"]
    assert main(["--dvc-yaml", str(tmp_path / "dvc.yaml")]) == 1


def test_compact_deps_uses_a_folder_only_when_all_of_it_is_in_the_closure(tmp_path):
    _tree(tmp_path, PIPE)
    (tmp_path / "gcpo/lib/__pycache__").mkdir()
    (tmp_path / "gcpo/lib/__pycache__/a.cpython-311.pyc").write_bytes(b"")
    one = stage_closures(tmp_path / "dvc.yaml", tmp_path)["one"]
    assert compact_deps(one, tmp_path) == one  # gcpo/lib/b.py is not in it
    two = stage_closures(tmp_path / "dvc.yaml", tmp_path)["two@k1"]
    assert compact_deps(two, tmp_path) == ["gcpo/__init__.py", "gcpo/lib", "stages/two.py"]
    (tmp_path / "gcpo/lib/notes.txt").write_text("a file DVC would hash too")
    assert compact_deps(two, tmp_path) == two
    assert covers("gcpo/lib", "gcpo/lib/a.py") and covers("gcpo/lib/a.py", "gcpo/lib/a.py")
    assert not covers("gcpo/li", "gcpo/lib/a.py")


def test_write_rewrites_only_code_deps_and_is_idempotent(tmp_path, capsys):
    _tree(tmp_path, PIPE)
    dvc = tmp_path / "dvc.yaml"
    before = dvc.read_text()
    assert main(["--dvc-yaml", str(dvc), "--write"]) == 0
    after = dvc.read_text()
    assert "# a comment that stays" in after and "- data/in   # data" in after and "- ${item.src}" in after
    r = check_stages(dvc, tmp_path)
    assert all(not x["missing"] and not x["extra"] for x in r.values()), r
    assert "        - stages/two.py\n        - gcpo/__init__.py\n        - gcpo/lib\n" in after
    # nothing but deps items changed
    strip = [ln for ln in before.splitlines() if not ln.lstrip().startswith("- ")]
    assert strip == [ln for ln in after.splitlines() if not ln.lstrip().startswith("- ")]
    emptied = rewrite_deps(after, {"one": []}, {"gcpo", "stages"})
    assert "- data/in   # data" in emptied and "- stages/one.py" not in emptied and "- gcpo/lib/a.py" not in emptied
    assert "- stages/two.py" in emptied  # other stages untouched
    assert main(["--dvc-yaml", str(dvc), "--write"]) == 0
    assert dvc.read_text() == after
    capsys.readouterr()
    assert main(["--dvc-yaml", str(dvc), "--yaml"]) == 0
    out = capsys.readouterr().out
    assert "  two:" in out and "        - ${item.src}\n        - stages/two.py\n" in out


def test_a_name_that_repeats_a_module_name_is_not_a_module(tmp_path):
    got = _closure(tmp_path, {
        "stages/run.py": "from gcpo.x import x\nfrom gcpo.y import z\n",
        "gcpo/__init__.py": "", "gcpo/x.py": "x = 1\n", "gcpo/y/__init__.py": "from .z import z\n", "gcpo/y/z.py": "",
    })  # fmt: skip
    assert got == {"stages/run.py", "gcpo/__init__.py", "gcpo/x.py", "gcpo/y/__init__.py", "gcpo/y/z.py"}


def test_write_finds_a_stage_whose_name_line_has_a_comment():
    text = ("stages:\n  one:\n    cmd: python stages/one.py\n    deps:\n      - stages/old.py\n"
            "  two:    # a comment on the name line\n    cmd: python stages/two.py\n    deps:\n      - stages/old.py\n")
    out = rewrite_deps(text, {"two": ["stages/two.py"]}, {"gcpo", "stages"})
    assert out.splitlines()[4] == "      - stages/old.py"  # one: untouched
    assert out.endswith("  two:    # a comment on the name line\n    cmd: python stages/two.py\n    deps:\n"
                        "      - stages/two.py\n")
