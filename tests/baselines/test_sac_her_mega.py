"""SAC + HER + MEGA on the real env, with tiny budgets."""

import numpy as np

from gcpo.baselines.sac_her_mega import SACHERPolicy, make_sac_env, train_sac_her_mega, unscale_goal


def test_compute_reward_of_wrapper_matches_step_reward():
    venv = make_sac_env({"goal_space": "easy", "reward_type": "NMR"}, n_envs=1, seed=0)
    env = venv.envs[0]
    assert env.unwrapped.reward_type == "MR"  # HER needs the Markovian reward
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(50):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 4).clip(env.action_space.low, env.action_space.high))
        assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == r
        if term or trunc:
            break


def test_train_sac_her_mega_tiny_budget_uses_mega_goals():
    model = train_sac_her_mega(
        env_kwargs={"goal_space": "easy", "reward_type": "MR", "max_episode_steps": 50},
        total_steps=600,
        seed=0,
        n_envs=2,
        learning_starts=100,
        batch_size=64,
        mega={"refit_every": 200, "min_goals": 20, "n_fit": 200},
    )
    cb = model.mega_callback
    assert cb.n_refits >= 2 and cb.sampler.ready
    # behavioural goals come from MEGA and stay in the desired space
    venv = model.get_env()
    goals = unscale_goal(np.stack([o["desired_goal"] for o in [venv.envs[0].observation(venv.envs[0].unwrapped._obs())]]))
    assert np.all(goals[:, 0] >= 150 - 1e-3) and np.all(goals[:, 0] <= 250 + 1e-3)
    raw = venv.envs[0].unwrapped._obs()
    batch = {k: v[None] for k, v in raw.items()}
    act = SACHERPolicy(model)(batch)
    assert act.shape == (1, 4) and np.all(np.isfinite(act))
