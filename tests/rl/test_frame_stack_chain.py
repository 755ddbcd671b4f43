"""Frame stacking through every learner (paper appendix F): with ``env.frame_stack`` k = 3, BC,
the value warm-up, GCPO (loading BC's weights strictly) and SAC + HER + MEGA all take the stacked
input, and the evaluation flies them on it (the stage bodies on tiny budgets, real JSBSim)."""

from __future__ import annotations

import json

import pytest

from gcpo.config import (
    BCParams,
    EnvParams,
    EvaluateParams,
    GridParams,
    SACParams,
    TrainParams,
    WarmupParams,
    load_section,
    make_grid,
    read_params,
)
from gcpo.demos.collect import collect
from gcpo.demos.dataset import DemoSet
from gcpo.envs import N_STATE_FEATURES, n_features
from gcpo.repo import PROJECT, tiny_params

K = 3


@pytest.mark.slow
def test_bc_warmup_gcpo_sac_and_evaluation_on_stacked_states(tmp_path):
    from gcpo.pipeline.bc import pretrain_bc
    from gcpo.pipeline.evaluate import evaluate, load_actor
    from gcpo.pipeline.sac import train_sac_her_mega
    from gcpo.pipeline.train import train_gcpo
    from gcpo.pipeline.warmup import warmup_value
    from gcpo.rl.policies import load_policy

    raw = tiny_params(read_params(PROJECT / "params.yaml"))
    raw["env"]["frame_stack"] = K
    env = load_section(EnvParams, "env", params=raw)
    assert env.env_kwargs()["frame_stack"] == K
    grid = GridParams(v=(180.0, 220.0, 40.0), mu=(-10.0, 10.0, 10.0), chi=(-20.0, 20.0, 20.0))
    eps, _ = collect(make_grid(grid), ("pid", "classic"), env_kwargs=env.env_kwargs(frame_stack=1), seed=0,
                     n_workers=1, chunk_size=8, progress=False)  # fmt: skip
    DemoSet.from_episodes(eps, source="pid", iteration=0).save(tmp_path / "d0")

    pretrain_bc(demos_dir=str(tmp_path / "d0"), p=load_section(BCParams, "pretrain_bc", params=raw), env=env,
                replicate=0, out_dir=str(tmp_path / "bc"))  # fmt: skip
    bc = load_policy(tmp_path / "bc" / "policy.pt")
    assert bc.observation_space.shape == (n_features(K),)
    warmup_value(bc_dir=str(tmp_path / "bc"), p=load_section(WarmupParams, "warmup_value", params=raw), env=env,
                 replicate=0, out_dir=str(tmp_path / "warmup"))  # fmt: skip
    train_gcpo(variant="gcpo", init_dir=str(tmp_path / "warmup"), p=load_section(TrainParams, "train_gcpo", params=raw),
               env=env, replicate=0, out_dir=str(tmp_path / "gcpo"))  # fmt: skip
    gcpo = load_actor("gcpo", tmp_path / "gcpo")
    assert gcpo.observation_space.shape == (n_features(K),)
    # pre-training still loads strictly: the first layer's input width is the stacked features'
    first = next(v for k, v in gcpo.state_dict().items() if k.endswith("policy_net.0.weight"))
    assert first.shape[1] == n_features(K)
    history = json.loads((tmp_path / "gcpo" / "history.json").read_text())
    assert history, "no online evaluation ran"

    train_sac_her_mega(p=load_section(SACParams, "train_sac_her_mega", params=raw), env=env, replicate=0,
                       out_dir=str(tmp_path / "sac"))  # fmt: skip
    sac = load_actor("sac_her_mega", tmp_path / "sac")
    assert sac.model.observation_space["observation"].shape == (N_STATE_FEATURES * K,)

    ev = load_section(EvaluateParams, "evaluate", params=raw)
    for method, d in (("bc", "bc"), ("gcpo", "gcpo"), ("sac_her_mega", "sac")):
        m = evaluate(method=method, model_dir=str(tmp_path / d), p=ev, env=env, replicate=0)["metrics"]
        assert m["n_goals"] == ev.n_goals and 0.0 <= m["success_rate_nmr"] <= m["success_rate_mr"] <= 1.0

    # a policy pre-trained on one state does not load into a stacked model: a clear shape error
    raw1 = tiny_params(read_params(PROJECT / "params.yaml"))
    env1 = load_section(EnvParams, "env", params=raw1)
    from gcpo.pipeline.models import build_kl_ppo

    model = build_kl_ppo(env=env1, ppo=load_section(TrainParams, "train_gcpo", params=raw1).ppo, seed=0)
    try:
        with pytest.raises(RuntimeError, match="size mismatch"):
            model.load_pretrained(bc)
    finally:
        model.env.close()
