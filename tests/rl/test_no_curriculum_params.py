"""GCPO w/o curriculum reads only N and eval_freq of ``train_gcpo.curriculum`` (what dvc.yaml
declares for ``train_gcpo@gcpo_no_curriculum``, so a kappa or sampler ablation does not re-run it)."""

from dataclasses import replace
from pathlib import Path

import yaml

from gcpo.config import CurriculumParams, EnvParams, PPOParams, TrainParams
from gcpo.pipeline.train import train_gcpo

ROOT = Path(__file__).resolve().parents[2]


def _train(tmp_path: Path, name: str, cur: CurriculumParams) -> Path:
    ppo = PPOParams(total_steps=256, n_envs=2, n_steps=64, batch_size=64, n_epochs=1)
    out = tmp_path / name
    train_gcpo(
        variant="gcpo_no_curriculum", init_dir=None, p=TrainParams(ppo=ppo, curriculum=cur),
        env=EnvParams(max_episode_steps=40), replicate=0, out_dir=str(out),
    )
    return out


def test_the_curriculum_shape_keys_do_not_change_the_no_curriculum_training(tmp_path):
    base = CurriculumParams(n_eval_goals=4, eval_freq=128)
    other = replace(base, sampler="rig", kappa=0.5, n_components=2, min_goals=2, n_candidates=7, reg_covar=0.01)
    a, b = _train(tmp_path, "a", base), _train(tmp_path, "b", other)
    for f in ("final_policy.pt", "best_policy.pt", "history.json", "metrics.json"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    # a control: a key it does read changes the output (so the comparison above can see one)
    c = _train(tmp_path, "c", replace(base, eval_freq=1000))  # an online evaluation fewer
    assert (a / "history.json").read_bytes() != (c / "history.json").read_bytes()


def test_dvc_yaml_declares_exactly_those_keys():
    stage = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]["train_gcpo"]
    items = stage["foreach"]
    declared = {
        name: {p.replace("${item.cur_a}", item["cur_a"]).replace("${item.cur_b}", item["cur_b"]) for p in stage["do"]["params"]}
        for name, item in items.items()
    }
    assert declared["gcpo"] == {"train_gcpo.ppo", "train_gcpo.curriculum", "train_gcpo.checkpoints", "env", "seeds"}
    assert declared["gcpo_no_curriculum"] == {
        "train_gcpo.ppo", "train_gcpo.curriculum.n_eval_goals", "train_gcpo.curriculum.eval_freq",
        "train_gcpo.checkpoints", "env", "seeds",
    }
