import numpy as np
import torch as th

from gcpo.rl.kl_ppo import KLRegularizedPPO
from gcpo.rl.policies import make_policy_kwargs, make_vec_env
from gcpo.rl.warmup import value_parameters, warmup_value


def test_warmup_trains_only_the_critic_and_improves_it(bc_policy, env_kwargs):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=8, seed=0, reward_scale=0.01)
    model = KLRegularizedPPO(
        "MlpPolicy", env, n_steps=64, batch_size=64, n_epochs=10, gamma=0.995, seed=0,
        policy_kwargs=make_policy_kwargs(),
    )
    model.load_pretrained(bc_policy, log_std=-3.0)
    vids = {id(p) for p in value_parameters(model.policy)}
    names = {n for n, p in model.policy.named_parameters() if id(p) in vids}
    assert names and all(n.startswith(("mlp_extractor.value_net", "value_net")) for n in names)
    before = {n: p.detach().clone() for n, p in model.policy.named_parameters()}
    opt_state = model.policy.optimizer.state_dict()
    flags = {n: p.requires_grad for n, p in model.policy.named_parameters()}
    rounds = []

    metrics = warmup_value(
        model, max_steps=8 * 64 * 8, lr=1e-3, patience=8, min_delta=0.0, on_round_end=rounds.append
    )

    for n, p in model.policy.named_parameters():
        if n in names:
            assert not th.equal(p, before[n]), n
        else:
            assert th.equal(p, before[n]), f"policy parameter {n} changed"
    assert {n: p.requires_grad for n, p in model.policy.named_parameters()} == flags
    assert model.policy.optimizer.state_dict() == opt_state
    assert metrics["steps"] == len(metrics["history"]) * 8 * 64 <= 8 * 64 * 8
    assert rounds == metrics["history"]
    assert metrics["best_round"] >= 1
    assert metrics["ev_after"] > metrics["ev_before"] + 0.1
    assert metrics["value_loss_after"] < metrics["value_loss_before"]
    assert all(np.isfinite(h["explained_variance"]) for h in metrics["history"])


def test_warmup_budget_of_one_round_trains_nothing(bc_policy, env_kwargs):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=0, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, n_steps=32, batch_size=64, policy_kwargs=make_policy_kwargs())
    model.load_pretrained(bc_policy)
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    metrics = warmup_value(model, max_steps=64, lr=1e-3, patience=1, min_delta=0.0)
    assert metrics["rounds"] == 0 and metrics["steps"] == 64 and metrics["stopped"] == "budget"
    for k, v in model.policy.state_dict().items():
        assert th.equal(v, before[k])
