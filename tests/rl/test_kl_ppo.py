import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from gcpo.rl.kl_ppo import KLRegularizedPPO, gaussian_kl
from gcpo.rl.policies import make_policy_kwargs, make_vec_env, set_log_std

PPO_KW = dict(n_steps=64, batch_size=64, n_epochs=2, seed=5, gamma=0.995, policy_kwargs=make_policy_kwargs())


def _learn(cls, env_kwargs, steps=256, **kw):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=3, reward_scale=0.01)
    model = cls("MlpPolicy", env, **{**PPO_KW, **kw})
    model.learn(steps)
    return model


def test_kl_coef_zero_with_gsde_first_update_is_plain_ppo(env_kwargs):
    # one rollout (2 envs x 64 steps), one update: SB3's unused noise draws in train() come after
    # everything the update reads, so the weights agree bit for bit
    plain = _learn(PPO, env_kwargs, steps=128, use_sde=True)
    kl0 = _learn(KLRegularizedPPO, env_kwargs, steps=128, use_sde=True, kl_coef=0.0)
    a, b = plain.policy.state_dict(), kl0.policy.state_dict()
    for k in a:
        assert th.equal(a[k], b[k]), k


def test_kl_coef_zero_is_plain_ppo_bit_identical(env_kwargs):
    plain = _learn(PPO, env_kwargs)
    kl0 = _learn(KLRegularizedPPO, env_kwargs, kl_coef=0.0)
    a, b = plain.policy.state_dict(), kl0.policy.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert th.equal(a[k], b[k]), k
    # the optimiser state too
    sa, sb = plain.policy.optimizer.state_dict()["state"], kl0.policy.optimizer.state_dict()["state"]
    for k in sa:
        assert th.equal(sa[k]["exp_avg"], sb[k]["exp_avg"])
    # the KL is still measured and logged
    assert np.isfinite(kl0.last_kl_ref) and kl0.last_kl_ref > 0
    assert kl0.logger.name_to_value["train/kl_ref"] == kl0.last_kl_ref


def test_kl_term_changes_the_update_and_pulls_to_reference(env_kwargs, spaces):
    free = _learn(KLRegularizedPPO, env_kwargs, kl_coef=0.0)
    # same model, with a reference of a much smaller std and a large KL weight
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=3, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, kl_coef=1.0, **PPO_KW)
    model.set_reference_policy(model.policy, log_std=-1.0)
    assert th.all(model.reference_policy.log_std == -1.0) and th.all(model.policy.log_std == 0.0)
    assert not any(p.requires_grad for p in model.reference_policy.parameters())
    ref_before = {k: v.clone() for k, v in model.reference_policy.state_dict().items()}
    model.learn(256)
    assert not th.equal(free.policy.log_std, model.policy.log_std)
    # the KL gradient shrinks the std towards the reference's
    assert model.policy.log_std.mean() < free.policy.log_std.mean() - 1e-3
    assert model.logger.name_to_value["train/kl_ref"] > 0.5  # ~ 4 dims x KL(N(0,e^-1) || N(0,1))
    for k, v in model.reference_policy.state_dict().items():
        assert th.equal(v, ref_before[k]), "the reference must stay frozen"


def test_gaussian_kl_matches_closed_form(env_kwargs):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=1, seed=0)
    model = KLRegularizedPPO("MlpPolicy", env, kl_coef=1e-3, **PPO_KW)
    obs = th.as_tensor(np.stack([env.reset()[0]] * 3))
    assert th.allclose(model.reference_kl(obs), th.zeros(3))  # fresh model: reference = policy
    set_log_std(model.policy, -0.5)
    d_ref = model.reference_policy.get_distribution(obs)
    d_cur = model.policy.get_distribution(obs)
    kl = gaussian_kl(d_ref, d_cur)
    m0, s0 = d_ref.distribution.mean, d_ref.distribution.stddev
    m1, s1 = d_cur.distribution.mean, d_cur.distribution.stddev
    expected = (th.log(s1 / s0) + (s0**2 + (m0 - m1) ** 2) / (2 * s1**2) - 0.5).sum(-1)
    assert kl.shape == (3,)
    assert th.allclose(kl, expected, atol=1e-6)
    assert th.allclose(model.reference_kl(obs), expected, atol=1e-6)


def test_save_load_keeps_reference_and_coef(env_kwargs, tmp_path):
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=1, seed=0)
    model = KLRegularizedPPO("MlpPolicy", env, kl_coef=0.25, **PPO_KW)
    model.set_reference_policy(model.policy, log_std=-2.0)
    model.save(tmp_path / "m.zip")
    loaded = KLRegularizedPPO.load(tmp_path / "m.zip")
    assert loaded.kl_coef == 0.25
    assert th.all(loaded.reference_policy.log_std == -2.0)
    assert not any(p.requires_grad for p in loaded.reference_policy.parameters())
    with pytest.raises(ValueError):
        KLRegularizedPPO("MlpPolicy", env, kl_coef=-1.0)


def test_gsde_bc_policy_loads_and_trains_with_kl(demos, spaces, env_kwargs):
    from gcpo.rl.bc import train_bc

    train, val = demos
    obs_space, act_space = spaces
    policy, _ = train_bc(
        transitions=train, val_transitions=val, observation_space=obs_space, action_space=act_space,
        rng=np.random.default_rng(0), batch_size=128, epochs=1, ent_weight=1e-2, l2_weight=0.0, lr=1e-3,
        seed=0, use_sde=True,
    )
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=0, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, kl_coef=0.1, use_sde=True, **PPO_KW)
    model.load_pretrained(policy, log_std=-2.0)
    assert model.policy.log_std.shape == (128, 4)
    obs = th.as_tensor(env.reset())
    assert float(model.reference_kl(obs).abs().max()) < 1e-6
    model.learn(128)
    assert np.isfinite(model.last_kl_ref) and model.last_kl_ref > 0


def test_gsde_model_takes_plain_bc_weights_and_calibrates_its_noise(bc_result, env_kwargs):
    """The paper's PPO uses gSDE; BC trains a plain diagonal Gaussian. Every tensor but log_std
    loads strictly, and the exploration weights' std is set so the mean action std is exp(log_std)."""
    bc_policy = bc_result[0]
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=0, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, kl_coef=1e-3, use_sde=True, **PPO_KW)
    obs = th.as_tensor(env.reset())
    model.load_pretrained(bc_policy, log_std=-1.6, calibration_obs=obs)
    bc_state, state = bc_policy.state_dict(), model.policy.state_dict()
    for k in bc_state:
        if k != "log_std":
            assert th.equal(bc_state[k], state[k]), k
    assert state["log_std"].shape == (128, 4)
    # same deterministic actions as the BC policy; mean action std = exp(-1.6) on the calibration states
    assert th.allclose(model.policy.get_distribution(obs).mode(), bc_policy.get_distribution(obs).mode())
    std = model.policy.get_distribution(obs).distribution.stddev
    assert float(std.mean()) == pytest.approx(np.exp(-1.6), rel=1e-4)
    assert float(model.reference_kl(obs).abs().max()) < 1e-6
    # without calibration states it measures them in its own env, deterministically
    other = KLRegularizedPPO("MlpPolicy", make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=0), use_sde=True, **PPO_KW)
    again = KLRegularizedPPO("MlpPolicy", make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=0), use_sde=True, **PPO_KW)
    other.load_pretrained(bc_policy, log_std=-1.6)
    again.load_pretrained(bc_policy, log_std=-1.6)
    assert th.equal(other.policy.log_std, again.policy.log_std)
    assert -8.0 < float(other.policy.log_std.mean()) < -1.6


def test_plain_model_refuses_sde_calibration(env_kwargs):
    model = KLRegularizedPPO("MlpPolicy", make_vec_env(env_kwargs=env_kwargs, n_envs=1, seed=0), **PPO_KW)
    with pytest.raises(ValueError, match="use_sde=True"):
        model.calibrate_sde(-1.6)


@pytest.mark.parametrize("n_envs,n_steps,batch_size", [(2, 64, 64), (16, 256, 1024), (2, 48, 64)])
def test_reference_computed_once_per_update_is_bit_identical(env_kwargs, monkeypatch, n_envs, n_steps, batch_size):
    """The reference's Gaussian at every buffer row, computed once per update (blocks of a
    minibatch's size) and indexed per minibatch, gives the update of a forward pass per minibatch,
    bit for bit: at the test shapes, at the default 16 x 256 rows with minibatches of 1024, and
    where the buffer does not split into full minibatches (96 rows, 64 per minibatch: no cache)."""
    import gcpo.rl.kl_ppo as kl_ppo

    def run(cached: bool):
        env = make_vec_env(env_kwargs=env_kwargs, n_envs=n_envs, seed=3, reward_scale=0.01)
        kw = {**PPO_KW, "n_steps": n_steps, "batch_size": batch_size, "use_sde": True}
        model = KLRegularizedPPO("MlpPolicy", env, kl_coef=0.05, **kw)
        other = KLRegularizedPPO("MlpPolicy", env, **{**kw, "seed": 11})  # a reference with other weights
        model.set_reference_policy(other.policy)
        fills = []
        fill = kl_ppo._ReferenceCache._fill

        def counted(self):
            fills.append(len(self.buffer.observations))
            fill(self)

        with monkeypatch.context() as m:
            m.setattr(kl_ppo._ReferenceCache, "_fill", counted)
            if not cached:
                init = kl_ppo._ReferenceCache.__init__

                def off(self, *a, **k):
                    init(self, *a, **k)
                    self.enabled = False

                m.setattr(kl_ppo._ReferenceCache, "__init__", off)
            model.learn(2 * n_envs * n_steps)
        return model, fills

    cached, fills = run(True)
    plain, none = run(False)
    assert not none
    full = (n_envs * n_steps) % batch_size == 0
    assert fills == ([n_envs * n_steps] * 2 if full else [])  # once per update, on the whole buffer
    a, b = cached.policy.state_dict(), plain.policy.state_dict()
    for k in a:
        assert th.equal(a[k], b[k]), k
    sa, sb = cached.policy.optimizer.state_dict()["state"], plain.policy.optimizer.state_dict()["state"]
    for k in sa:
        assert th.equal(sa[k]["exp_avg_sq"], sb[k]["exp_avg_sq"])
    assert cached.last_kl_ref == plain.last_kl_ref and cached.last_kl_ref > 0


def _one_update(model: KLRegularizedPPO, threads: int, state: tuple) -> tuple[dict, list[int]]:
    """The model's next PPO update on ``threads`` threads from a saved state: its weights and
    Adam moments, and the thread counts the update ran on."""
    import copy

    policy_sd, optim_sd, n_updates, np_rng, th_rng = state
    model.policy.load_state_dict(policy_sd)
    model.policy.optimizer.load_state_dict(copy.deepcopy(optim_sd))  # Adam steps its state in place
    model._n_updates = n_updates
    np.random.set_state(np_rng)
    th.set_rng_state(th_rng)
    model.update_threads = threads
    seen: list[int] = []
    inner = model._train
    model._train = lambda: (seen.append(th.get_num_threads()), inner())[1]  # type: ignore[method-assign]
    try:
        model.train()
    finally:
        del model._train
    out = {k: v.clone() for k, v in model.policy.state_dict().items()}
    out.update({f"adam/{k}/{n}": t.clone() for k, s in model.policy.optimizer.state_dict()["state"].items()
                for n, t in s.items()})  # fmt: skip
    return out, seen


@pytest.mark.slow
def test_the_update_gives_the_same_bytes_on_any_number_of_threads(env_kwargs):
    """A training's PPO update runs on ``update_threads`` torch threads (the cores its env workers
    leave idle while it runs) and writes the same weights and Adam moments, bit for bit, on 1, 2
    or 3 threads: the training's shape of minibatch (1024 rows) and nets, a real rollout."""
    import copy

    th.set_num_threads(1)
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=8, seed=3, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, n_steps=256, batch_size=1024, n_epochs=2, seed=5, use_sde=True,
                             kl_coef=0.01, policy_kwargs=make_policy_kwargs(log_std_init=-1.6))
    try:
        model.set_reference_policy(model.policy, log_std=-2.0)  # a KL term that is not 0
        model.learn(2 * 8 * 256)  # two rollouts, two updates: Adam's moments are not 0
        state = (copy.deepcopy(model.policy.state_dict()), copy.deepcopy(model.policy.optimizer.state_dict()),
                 model._n_updates, np.random.get_state(), th.get_rng_state())
        assert model.update_threads_exact()
        one, seen1 = _one_update(model, 1, state)
        for threads in (2, 3):
            many, seen = _one_update(model, threads, state)
            assert seen == [threads] and th.get_num_threads() == 1  # on its threads, then back
            assert one.keys() == many.keys()
            assert [k for k in one if not th.equal(one[k], many[k])] == [], threads
        assert seen1 == [1]
        assert not th.equal(one["log_std"], state[0]["log_std"])  # the update did move the weights
    finally:
        env.close()


def test_update_threads_is_not_saved_and_falls_back_where_a_split_could_round(env_kwargs, tmp_path):
    """``update_threads`` says where the update ran, not what it computed: it is not in the
    saved model. A minibatch whose losses torch would reduce in per-thread parts (>= 32768
    numbers) keeps the update on the process's own thread count."""
    env = make_vec_env(env_kwargs=env_kwargs, n_envs=2, seed=3, reward_scale=0.01)
    model = KLRegularizedPPO("MlpPolicy", env, **PPO_KW)
    try:
        model.update_threads = 4
        model.save(tmp_path / "m.zip")
        back = KLRegularizedPPO.load(tmp_path / "m.zip", env=env)
        assert back.update_threads == 1 and model.update_threads_exact()
        model.batch_size = 32768 // 4  # x 4 action dims: the grain
        assert not model.update_threads_exact()
        seen: list[int] = []
        model._train = lambda: seen.append(th.get_num_threads())  # type: ignore[method-assign]
        th.set_num_threads(1)
        model.train()
        assert seen == [1]
    finally:
        env.close()
