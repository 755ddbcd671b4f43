"""The value warm-up with gSDE exploration (``warmup_value.use_sde``, the paper profile's
setting): the frozen BC policy loads, the critic trains, and train_gcpo starts from the result."""

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from gcpo.config import CurriculumParams, EnvParams, PPOParams, TrainParams, WarmupParams
from gcpo.envs import N_FEATURES
from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
from gcpo.pipeline.train import train_gcpo
from gcpo.pipeline.warmup import warmup_value
from gcpo.rl.policies import load_policy, make_policy_kwargs


def test_warmup_with_gsde_then_gcpo(tmp_path):
    pol = ActorCriticPolicy(spaces.Box(-np.inf, np.inf, (N_FEATURES,), np.float32),
                            spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32), lambda _: 1e-3,
                            **make_policy_kwargs())  # fmt: skip
    (tmp_path / "bc").mkdir()
    pol.save(str(tmp_path / "bc" / "policy.pt"))
    env = EnvParams(goal_space="easy", max_episode_steps=60)
    w = WarmupParams(max_steps=1024, n_envs=2, n_steps=256, batch_size=256, use_sde=True)
    m = warmup_value(bc_dir=str(tmp_path / "bc"), p=w, env=env, replicate=0, out_dir=str(tmp_path / "warm"))["metrics"]
    assert m["rounds"] >= 1 and np.isfinite(m["ev_after"])
    warm = load_policy(tmp_path / "warm" / "policy.pt")
    assert warm.use_sde  # the saved policy explores as it was warmed up
    for k, v in pol.state_dict().items():  # the actor stayed frozen
        if k.startswith(("mlp_extractor.policy_net", "action_net")):
            assert (warm.state_dict()[k] == v).all(), k
    tp = TrainParams(ppo=PPOParams(total_steps=512, n_envs=2, n_steps=256, batch_size=256, use_sde=True),
                     curriculum=CurriculumParams(n_eval_goals=4, eval_freq=512))  # fmt: skip
    r = train_gcpo(variant="gcpo", init_dir=str(tmp_path / "warm"), p=tp, env=env, replicate=0,
                      out_dir=str(tmp_path / "gcpo"))  # fmt: skip
    assert r["metrics"]["total_steps"] == 512 and (tmp_path / "gcpo" / "final_policy.pt").exists()
