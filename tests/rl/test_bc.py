import numpy as np
import pytest
import torch as th

from gcpo.demos.rollout import clip_actions
from gcpo.rl.bc import ShuffledBatches, train_bc
from gcpo.rl.kl_ppo import KLRegularizedPPO
from gcpo.rl.policies import make_policy_kwargs, make_vec_env


def test_demo_actions_get_clipped_into_the_box(demos, spaces):
    train, _ = demos
    _, act_space = spaces
    assert np.any(train.acts < act_space.low) or np.any(train.acts > act_space.high)  # the controller saturates
    clipped = clip_actions(train.acts, act_space.low, act_space.high)
    assert clipped.dtype == np.float32
    assert np.all(clipped >= act_space.low) and np.all(clipped <= act_space.high)
    inside = np.all((train.acts >= act_space.low) & (train.acts <= act_space.high), axis=1)
    np.testing.assert_array_equal(clipped[inside], train.acts[inside])
    np.testing.assert_array_equal(clipped, np.clip(train.acts, act_space.low, act_space.high))


def test_shuffled_batches_equal_the_dataloader_imitation_would_build(demos):
    """Same batches, same order, pass after pass, as the per-sample DataLoader they replace
    (what keeps BC's weights bit-identical), also after imitation peeks at the first batch."""
    import torch.utils.data as th_data
    from imitation.algorithms.base import make_data_loader
    from imitation.data import types

    train, _ = demos
    batch = 64
    loader = th_data.DataLoader(
        train, batch_size=batch, shuffle=True, drop_last=True, generator=th.Generator().manual_seed(7),
        collate_fn=types.transitions_collate_fn,
    )
    ours = ShuffledBatches(train, batch_size=batch, generator=th.Generator().manual_seed(7))
    assert len(ours) == len(loader) == len(train) // batch
    reference, fast = make_data_loader(loader, batch), make_data_loader(ours, batch)  # each peeks once
    for _ in range(3):
        a, b = list(reference), list(fast)
        assert len(a) == len(b) == len(loader)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(np.asarray(x["obs"]), y["obs"].numpy())
            np.testing.assert_array_equal(np.asarray(x["acts"]), y["acts"].numpy())
    first = next(iter(ours))["obs"]
    assert first.dtype == th.float32 and first.shape == (batch, train.obs.shape[1])


def test_shuffled_batches_reject_a_batch_larger_than_the_data(demos):
    train, _ = demos
    with pytest.raises(ValueError, match="batch_size must be in"):
        ShuffledBatches(train, batch_size=len(train) + 1, generator=th.Generator())


def test_bc_history_keeps_best_validation_epoch(bc_result, demos):
    policy, history = bc_result
    assert [h["epoch"] for h in history] == list(range(1, 26))
    assert {"epoch", "train_loss", "val_loss", "train_neglogp", "std", "best"} <= set(history[0])
    val_losses = [h["val_loss"] for h in history]
    best = int(np.argmin(val_losses))
    assert history[best]["best"]
    assert val_losses[best] < val_losses[0] - 0.3  # it learnt something
    assert history[-1]["train_loss"] < history[0]["train_loss"]
    # the returned policy is the best epoch's: its validation NLL equals the recorded one
    _, val = demos
    from gcpo.rl.bc import _batched_nll

    val_acts = clip_actions(val.acts, policy.action_space.low, policy.action_space.high)
    assert abs(_batched_nll(policy, val.obs, val_acts) - val_losses[best]) < 1e-4


def test_bc_is_seeded_and_leaves_global_rng_alone(demos, spaces):
    train, val = demos
    obs_space, act_space = spaces
    kw = dict(
        transitions=train, val_transitions=val, observation_space=obs_space, action_space=act_space,
        batch_size=64, epochs=2, ent_weight=1e-2, l2_weight=0.0, lr=1e-3, seed=11,
    )
    torch_state, np_state = th.get_rng_state(), np.random.get_state()
    p1, h1 = train_bc(rng=np.random.default_rng(0), **kw)
    assert th.equal(th.get_rng_state(), torch_state)
    assert np.random.get_state()[1].tolist() == np_state[1].tolist()
    p2, h2 = train_bc(rng=np.random.default_rng(0), **kw)
    assert h1 == h2
    for k, v in p1.state_dict().items():
        assert th.equal(v, p2.state_dict()[k])


def test_bc_weights_load_into_ppo_strictly(bc_policy, env_kwargs):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=1, seed=0)
    model = KLRegularizedPPO("MlpPolicy", env, n_steps=64, batch_size=64, policy_kwargs=make_policy_kwargs())
    result = model.policy.load_state_dict(bc_policy.state_dict(), strict=True)
    assert not result.missing_keys and not result.unexpected_keys
    model.load_pretrained(bc_policy, log_std=-1.6)
    for k, v in bc_policy.state_dict().items():
        if k != "log_std":
            assert th.equal(model.policy.state_dict()[k], v)
            assert th.equal(model.reference_policy.state_dict()[k], v)
    assert th.all(model.policy.log_std == -1.6) and th.all(model.reference_policy.log_std == -1.6)
    obs = th.as_tensor(env.reset())
    assert float(model.reference_kl(obs).max()) < 1e-6
