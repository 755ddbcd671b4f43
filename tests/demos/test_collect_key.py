"""The resume key of a collection covers the import closure of what a collection executes."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from gcpo.demos import collect as collect_mod

ROOT = Path(__file__).resolve().parents[2]
GOALS = np.array([[200.0, 0.0, 0.0], [210.0, 5.0, 10.0]])
KW = {"env_kwargs": {"goal_space": "easy"}, "seed": 1, "chunk_size": 2, "keep_failures": False}


@pytest.fixture()
def tree(tmp_path, monkeypatch):
    """A copy of the package; the key is computed on it."""
    shutil.copytree(ROOT / "gcpo", tmp_path / "gcpo", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(collect_mod, "_ROOT", tmp_path)
    return tmp_path


def _key(spec=("pid", "classic")) -> str:
    return collect_mod.collection_key(GOALS, spec, **KW)


def test_code_files_are_the_closure_of_the_collection():
    files = collect_mod._code_files()
    for f in (
        # what the old hand-written list had
        "gcpo/envs/vvc_env.py", "gcpo/envs/sim.py", "gcpo/envs/goals.py", "gcpo/envs/props.py",
        "gcpo/envs/encoding.py", "gcpo/demos/rollout.py", "gcpo/demos/pid.py",
        # and what it missed: this module, package inits, the data layout
        "gcpo/demos/collect.py", "gcpo/__init__.py", "gcpo/envs/__init__.py", "gcpo/demos/dataset.py",
    ):  # fmt: skip
        assert f in files, f
    assert not [f for f in files if f.startswith("gcpo/rl/")], "a PID collection runs no learner code"
    assert "gcpo/codedeps.py" not in files and "gcpo/pipeline/report.py" not in files
    assert set(collect_mod._code_fingerprint()) == set(files) | {"jsbsim"}


def test_a_policy_spec_hashes_the_closure_of_the_policy_controller():
    fp = collect_mod._spec_fingerprint(("policy", "no_such_policy.pt"))
    assert fp[:2] == ["policy", "missing:no_such_policy.pt"]
    assert {"gcpo/rl/policies.py", "gcpo/rl/__init__.py", "gcpo/envs/encoding.py", "gcpo/files.py"} <= set(fp[2])
    assert "gcpo/codedeps.py" not in fp[2]


@pytest.mark.parametrize(
    "rel", ["gcpo/envs/sim.py", "gcpo/envs/__init__.py", "gcpo/demos/pid.py", "gcpo/demos/dataset.py",
            "gcpo/demos/collect.py"]
)  # fmt: skip
def test_an_edit_of_any_closure_file_changes_the_key(tree, rel):
    before = _key()
    assert before == _key(), "the key is deterministic"
    policy_before = _key(("policy", str(tree / "no_such_policy.zip")))
    with open(tree / rel, "a") as fh:
        fh.write("\n# an edit\n")
    assert _key() != before
    assert _key(("policy", str(tree / "no_such_policy.zip"))) != policy_before


@pytest.mark.parametrize("rel", ["gcpo/rl/policies.py", "gcpo/rl/kl_ppo.py"])
def test_an_edit_of_the_policy_code_changes_only_the_keys_of_policy_specs(tree, rel):
    before, policy_before = _key(), _key(("policy", str(tree / "no_such_policy.zip")))
    with open(tree / rel, "a") as fh:
        fh.write("\n# an edit\n")
    assert _key(("policy", str(tree / "no_such_policy.zip"))) != policy_before
    assert _key() == before


def test_an_edit_outside_the_closure_keeps_the_key(tree):
    before = _key()
    for rel in ("gcpo/pipeline/report.py", "gcpo/codedeps.py", "gcpo/figures.py"):
        with open(tree / rel, "a") as fh:
            fh.write("\n# an edit\n")
    assert _key() == before


def test_the_copy_hashes_like_the_checkout(tree):
    assert collect_mod._code_fingerprint(tree) == collect_mod._code_fingerprint(ROOT)


def test_an_import_spec_hashes_its_module_closure():
    fp = collect_mod._spec_fingerprint(("import", "gcpo.demos.pid:make_demonstrator", {}))
    assert isinstance(fp[-1], dict)
    assert {"gcpo/demos/pid.py", "gcpo/envs/props.py"} <= set(fp[-1])
