"""scripts/relock_code_deps.py: the proof compares outputs without their timings; the re-record
moves only dep hashes, keeping the recorded hash of an output the checkout does not hold."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import relock_code_deps as relock  # noqa: E402


def _sh(cmd: list[str], cwd: Path) -> str:
    env = dict(os.environ, DVC_NO_ANALYTICS="1", PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    return subprocess.run(cmd, cwd=cwd, env=env, check=True, capture_output=True, text=True).stdout


def _repo(d: Path) -> Path:
    d.mkdir()
    (d / "lib.py").write_text("VALUE = 3\n")
    (d / "metrics").mkdir()
    (d / "make.py").write_text("import json, lib\nopen('out.txt', 'w').write(str(lib.VALUE))\n"
                               "json.dump({'value': lib.VALUE, 'time_s': 1.0}, open('metrics/m.json', 'w'))\n")  # fmt: skip
    (d / "dvc.yaml").write_text(yaml.safe_dump({"stages": {"make": {
        "cmd": "python make.py", "deps": ["make.py", "lib.py"], "outs": ["out.txt"],
        "metrics": [{"metrics/m.json": {"cache": False}}]}}}))  # fmt: skip
    for cmd in (["git", "init", "-q"], ["git", "config", "user.email", "t@t"], ["git", "config", "user.name", "t"],
                ["dvc", "init", "-q"], ["dvc", "repro", "-q"], ["git", "add", "-A"], ["git", "commit", "-qm", "x"]):  # fmt: skip
        _sh(cmd, d)
    return d


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    return _repo(tmp_path_factory.mktemp("relock") / "r")


def _copy(built: Path, dest: Path) -> Path:
    shutil.copytree(built, dest, symlinks=True)
    return dest


def test_relock_moves_only_the_changed_deps_hash_and_keeps_a_missing_outputs(built, tmp_path):
    d = _copy(built, tmp_path / "r")
    before = yaml.safe_load((d / "dvc.lock").read_text())["stages"]["make"]
    (d / "lib.py").write_text("VALUE = 3  # the same value\n")
    (d / "out.txt").unlink()  # an output this checkout does not hold
    relock.relock(d)
    after = yaml.safe_load((d / "dvc.lock").read_text())["stages"]["make"]
    assert after["outs"] == before["outs"]
    deps = {x["path"]: x["md5"] for x in before["deps"]}, {x["path"]: x["md5"] for x in after["deps"]}
    assert deps[0]["make.py"] == deps[1]["make.py"] and deps[0]["lib.py"] != deps[1]["lib.py"]
    status = _sh(["dvc", "status"], d)
    assert "lib.py" not in status and "out.txt" in status  # only the missing output is left to restore


def test_the_proof_compares_outputs_with_their_timings_left_out(built, tmp_path):
    a, b = built, _copy(built, tmp_path / "b")
    (b / "metrics/m.json").write_text(json.dumps({"value": 3, "time_s": 9.5}))  # another run's timing
    lock = yaml.safe_load((b / "dvc.lock").read_text())
    out = {o["path"]: o for o in lock["stages"]["make"]["outs"]}
    out["metrics/m.json"]["md5"] = "0" * 32
    (b / "dvc.lock").write_text(yaml.safe_dump(lock))
    assert relock.differences(a, b) == []
    (b / "metrics/m.json").write_text(json.dumps({"value": 4, "time_s": 1.0}))
    assert relock.differences(a, b) == ["metrics/m.json"]
    (b / "out.txt").write_text("4")
    out["out.txt"]["md5"] = "1" * 32
    (b / "dvc.lock").write_text(yaml.safe_dump(lock))
    assert relock.differences(a, b) == ["metrics/m.json", "out.txt"]
    assert relock.strip_timings({"a": 1, "time_s": 2, "steps_per_s_std": 3, "per_seed": [{"wall_s": 1, "b": 2}]}) == {
        "a": 1, "per_seed": [{"b": 2}]}


def test_it_asks_for_a_proof_or_for_none():
    p = subprocess.run([sys.executable, str(ROOT / "scripts" / "relock_code_deps.py")], capture_output=True, text=True)
    assert p.returncode == 2 and "--against" in p.stderr
