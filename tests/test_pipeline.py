"""The whole DVC pipeline, end to end, on a tiny params override in a temporary git repo."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from gcpo.repo import run_in, stages_ran

# one pytest-xdist worker runs every test of the session's tiny pipeline (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("tiny_pipeline")


def _run(cmd: list[str], cwd: Path, env: dict[str, str]) -> str:
    return run_in(cmd, cwd, env, timeout=1200)


def _lock(d: Path) -> dict:
    return yaml.safe_load((d / "dvc.lock").read_text())["stages"]


def _model_hash(lock: dict, stage: str) -> list:
    """The hashes of a training stage's models (its metrics and plots hold timings)."""
    return [o.get("md5") for o in lock[stage]["outs"] if o["path"].startswith("models/")]


@pytest.fixture(scope="module")
def repo(tiny_pipeline) -> tuple[Path, dict[str, str]]:
    """The tiny pipeline's repo after its first ``dvc repro`` (tests/conftest.py, shared with
    tests/test_compute.py, which reads the lock of that first run only)."""
    return tiny_pipeline.dir, tiny_pipeline.env


@pytest.mark.slow
def test_repro_then_curriculum_change_reruns_only_training_and_evaluation(repo, tiny_pipeline):
    d, env = repo
    first = tiny_pipeline.first_output  # dvc repro of the tiny params (tests/conftest.py)
    stages = set(yaml.safe_load((d / "dvc.lock").read_text())["stages"])
    assert stages_ran(first) == stages, first[-3000:]
    assert {"collect_demos", "refine_demos", "pretrain_bc", "warmup_value", "train_gcpo@gcpo", "evaluate@gcpo", "report"} <= stages
    # artifacts a user looks at
    assert (d / "data/demos/d0/demos.npz").exists() and (d / "data/demos/refined/d1/demos.npz").exists()
    for m in ("bc", "gcpo", "gcpo_no_curriculum", "gcpo_no_pretrain", "sac_her_mega"):
        ev = json.loads((d / f"metrics/evaluate/{m}.json").read_text())
        assert 0.0 <= ev["success_rate_nmr"] <= ev["success_rate_mr"] <= 1.0
    demos = yaml.safe_load((d / "params.yaml").read_text())["pretrain_bc"]["demos"]
    report = (d / "reports/results.md").read_text()
    assert f"| D_E^{demos} | GCPO |" in report  # the set BC trained on
    # the demonstrator itself, flown once by the same evaluator, a row of the same table
    pid = json.loads((d / "metrics/evaluate/demonstrator.json").read_text())
    assert pid["demonstrator"] == "classic" and pid["seeds"] == [0] and 0.0 <= pid["success_rate_nmr"] <= 1.0
    assert f"| D_E^{demos} | PID demonstrator (classic) |" in report
    held = [ln for ln in report.splitlines() if ln.startswith(f"| classic | D_E^{demos} | ")]  # GCPO held against it
    assert held and all(f" | {100 * pid['success_rate_nmr']:.2f} ± 0.00 / " in ln for ln in held), held
    assert (d / "plots/train_gcpo/gcpo/success.png").stat().st_size > 0
    _run(["git", "add", "-A"], d, env)
    _run(["git", "commit", "-qm", "first run"], d, env)
    assert "up to date" in _run(["dvc", "status"], d, env).lower()
    # from here on one env worker per training (the first run's trainings stepped their envs in
    # worker processes, compute.env_workers 0): compute is no stage's dep, so nothing is stale
    params = yaml.safe_load((d / "params.yaml").read_text())
    params["compute"]["env_workers"] = 1
    (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    assert "up to date" in _run(["dvc", "status"], d, env).lower()
    # the same params write the same artifacts, with any number of env workers: forced re-runs
    # change no output a later stage reads (timings stay in metrics/), so nothing after them is
    # stale (refine_demos' rerun is tests/demos/test_irpo.py's killed-and-resumed run; every stage
    # of the main chain is rerun on Ray in tests/test_compute.py)
    bc_before = (d / "models/bc/seed_0/policy.pt").read_bytes()
    warm_before = (d / "models/warmup/seed_0/model.zip").read_bytes()
    _run(["dvc", "repro", "-f", "-s", "pretrain_bc", "warmup_value"], d, env)
    assert "up to date" in _run(["dvc", "status"], d, env).lower()
    assert (d / "models/bc/seed_0/policy.pt").read_bytes() == bc_before
    assert (d / "models/warmup/seed_0/model.zip").read_bytes() == warm_before
    assert "train_time_s" not in json.loads((d / "models/bc/seed_0/metrics.json").read_text())

    # kappa changes: only the GCPO trainings that read it (GCPO w/o curriculum reads N and eval_freq
    # only) and what follows
    params["train_gcpo"]["curriculum"]["kappa"] = 0.99
    (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    status = _run(["dvc", "status"], d, env)
    assert "train_gcpo@gcpo:" in status and "collect_demos" not in status and "gcpo_no_curriculum" not in status, status
    lock_before = _lock(d)
    second = stages_ran(_run(["dvc", "repro"], d, env))
    assert second, "nothing re-ran"
    assert all(s.startswith(("train_gcpo", "evaluate@", "report")) for s in second), second
    assert not second & {"collect_demos", "refine_demos", "pretrain_bc", "warmup_value", "train_sac_her_mega", "evaluate@bc",
                          "evaluate@sac_her_mega", "evaluate_demonstrator", "train_gcpo@gcpo_no_curriculum",
                          "evaluate@gcpo_no_curriculum"}  # fmt: skip
    assert {"train_gcpo@gcpo", "train_gcpo_no_pretrain"} <= second
    # outputs are byte-reproducible, so an evaluation re-runs exactly when its trained policy changed
    for train, evaluate in (("train_gcpo@gcpo", "evaluate@gcpo"), ("train_gcpo_no_pretrain", "evaluate@gcpo_no_pretrain")):
        changed = _model_hash(lock_before, train) != _model_hash(_lock(d), train)
        assert (evaluate in second) == changed, (train, changed, second)
    # N: every variant reads it, GCPO w/o curriculum too
    changed = yaml.safe_load((d / "params.yaml").read_text())
    changed["train_gcpo"]["curriculum"]["n_eval_goals"] = 12
    (d / "params.yaml").write_text(yaml.safe_dump(changed, sort_keys=False))
    status = _run(["dvc", "status"], d, env)
    for stage in ("train_gcpo@gcpo", "train_gcpo@gcpo_no_curriculum", "train_gcpo_no_pretrain"):
        assert f"{stage}:" in status, (stage, status)
    assert "collect_demos" not in status and "train_sac_her_mega:" not in status, status
    (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))

    # the demonstration fraction, count and goal filter make pretrain_bc stale (and with it what
    # follows, as the curriculum change above re-ran), never the demonstration stages
    for key, value in (("fraction", 0.5), ("count", 2), ("goals", {"v": None, "mu": None, "chi": [-170.0, 170.0]})):
        changed = yaml.safe_load((d / "params.yaml").read_text())
        changed["pretrain_bc"][key] = value
        (d / "params.yaml").write_text(yaml.safe_dump(changed, sort_keys=False))
        status = _run(["dvc", "status"], d, env)
        assert "pretrain_bc" in status and "collect_demos" not in status and "refine_demos" not in status, status
    (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))

    # frame stacking re-runs every learner and evaluation, never the demonstrations or their refinement
    stacked = yaml.safe_load((d / "params.yaml").read_text())
    stacked["env"]["frame_stack"] = 2
    (d / "params.yaml").write_text(yaml.safe_dump(stacked, sort_keys=False))
    status = _run(["dvc", "status"], d, env)
    for stage in ("pretrain_bc", "warmup_value", "train_gcpo@gcpo", "train_gcpo_no_pretrain", "train_sac_her_mega",
                  "evaluate@bc", "evaluate@sac_her_mega", "report"):  # fmt: skip
        assert f"{stage}:" in status, (stage, status)
    assert "collect_demos:" not in status and "refine_demos:" not in status, status
    (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))


@pytest.mark.slow
def test_bad_param_stops_stage_with_one_line(repo):
    d, env = repo
    params = yaml.safe_load((d / "params.yaml").read_text())
    params["train_gcpo"]["curriculum"]["kappa"] = 1.5
    bad = d / "bad.yaml"
    bad.write_text(yaml.safe_dump(params, sort_keys=False))
    p = subprocess.run(
        [sys.executable, "stages/train_gcpo.py", "--variant", "gcpo", "--params", str(bad), "--init", "models/warmup",
         "--out", "models/x", "--metrics", "metrics/x.json", "--plots", "plots/x"],
        cwd=d, env=env, capture_output=True, text=True,
    )  # fmt: skip
    assert p.returncode == 2
    assert p.stderr.strip() == "error: train_gcpo.curriculum.kappa = 1.5 is out of range; allowed: > 0.0 and <= 1.0"
    assert not (d / "models/x").exists()
