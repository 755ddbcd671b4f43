"""The learning-curve benchmark's configurations: parsed, applied to params.yaml, validated.

The benchmark is a script, so it runs as one (``--dry-run`` validates the configurations and
prints each one's ``train_gcpo`` section, with no models and no training).
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from gcpo.config import TrainParams, load_section, to_dict

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "benchmarks" / "learning_curve.py"


def _run(*configs: str) -> subprocess.CompletedProcess:
    args = [a for c in configs for a in ("--config", c)]
    return subprocess.run([sys.executable, str(SCRIPT), *args, "--dry-run"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip


def _sections(*configs: str) -> dict:
    p = _run(*configs)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_configurations_apply_their_overrides_to_the_params_file():
    base = to_dict(load_section(TrainParams, "train_gcpo", ROOT / "params.yaml"))
    got = _sections("base=", "lr=ppo.lr=0.0001,curriculum.sampler=rig,curriculum.kappa=0.5")
    assert set(got) == {"base", "lr"}
    assert got["base"] == base
    lr = got["lr"]
    assert lr["ppo"]["lr"] == 1e-4 and lr["curriculum"]["sampler"] == "rig" and lr["curriculum"]["kappa"] == 0.5
    assert lr["ppo"]["total_steps"] == base["ppo"]["total_steps"]  # the rest as in params.yaml


def test_default_configurations_are_diagonal_noise_and_gsde():
    got = _sections()
    assert {k: v["ppo"]["use_sde"] for k, v in got.items()} == {"diagonal": False, "gsde": True}


@pytest.mark.parametrize(
    "config, message",
    [
        ("=ppo.lr=1", "expected NAME=KEY=VALUE"),
        ("x=ppo.lr", "'ppo.lr' is not KEY=VALUE"),
        ("x=ppo.lr=-1", "train_gcpo.ppo.lr = -1.0 is out of range"),
        ("x=ppo.foo=1", "train_gcpo.ppo.foo is not a known key"),
        ("x=curriculum.sampler=best", "train_gcpo.curriculum.sampler"),
    ],
)
def test_bad_configurations_stop_before_anything_runs(config, message):
    p = _run(config)
    assert p.returncode == 2, p.stdout + p.stderr
    assert message in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert p.stdout == ""


@pytest.mark.parametrize("name", ["curve", "learning_curve/../x", "learning_curve x"])
def test_a_record_name_outside_the_benchmark_is_refused(name):
    p = subprocess.run([sys.executable, str(SCRIPT), "--record-name", name, "--dry-run"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert p.returncode == 2 and f"--record-name {name!r}" in p.stderr and "Traceback" not in p.stderr, p.stderr
