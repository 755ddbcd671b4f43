"""Every params section is validated once, with one line naming key, value and what is allowed."""

import pytest

from gcpo.config import (
    BCParams,
    CollectParams,
    ComputeParams,
    EnvParams,
    EvaluateParams,
    ParamsError,
    RefineParams,
    SACParams,
    TrainParams,
    WarmupParams,
    load_section,
    load_seeds,
    make_grid,
    parse,
    read_params,
)

SECTIONS = [
    (EnvParams, "env"),
    (CollectParams, "collect_demos"),
    (RefineParams, "refine_demos"),
    (BCParams, "pretrain_bc"),
    (WarmupParams, "warmup_value"),
    (TrainParams, "train_gcpo"),
    (SACParams, "train_sac_her_mega"),
    (EvaluateParams, "evaluate"),
    (ComputeParams, "compute"),
]


@pytest.mark.parametrize("path", ["params.yaml", "profiles/paper.yaml", "profiles/long.yaml", "profiles/energy.yaml",
                                  "profiles/long-ep2.yaml", "profiles/4m.yaml", "profiles/energy-ls1.yaml",
                                  "profiles/seeds8.yaml", "profiles/4m-discern.yaml"])
@pytest.mark.parametrize("cls, name", SECTIONS)
def test_shipped_params_validate(cls, name, path):
    obj = load_section(cls, name, path)
    assert isinstance(obj, cls)


def test_paper_profile_is_the_papers_setting():
    raw = read_params("profiles/paper.yaml")
    assert len(make_grid(load_section(CollectParams, "collect_demos", params=raw).grid)) == 50_715
    assert load_seeds(params=raw) == [0, 1, 2, 3, 4]
    assert load_section(RefineParams, "refine_demos", params=raw).iterations == 3
    ppo = load_section(TrainParams, "train_gcpo", params=raw).ppo
    assert (ppo.total_steps, ppo.batch_size, ppo.lr) == (200_000_000, 4096, 1e-4)
    assert ppo.use_sde and ppo.sde_sample_freq == -1  # Table 6b: use_sde True
    assert ppo.kl_coef == 1e-3 and ppo.lr_schedule == "constant"  # appendix C: lambda = 1e-3 in every experiment
    assert set(raw) == set(read_params("params.yaml")), "the profile must hold every section"


def test_long_profile_is_the_default_with_the_long_budget_and_its_checkpoints():
    from gcpo.experiments import flatten_params

    default, long = (flatten_params(read_params(p)) for p in ("params.yaml", "profiles/long.yaml"))
    changed = {k: long[k] for k in long if long[k] != default.get(k)}
    assert changed == {"train_gcpo.ppo.total_steps": 10_000_000, "train_gcpo.checkpoints": [1_600_000, 4_000_000]}
    assert set(long) == set(default)
    assert default["train_gcpo.ppo.total_steps"] == 1_600_000  # the long run's first checkpoint is the default run


def test_seeds8_profile_is_the_default_on_eight_seeds():
    from gcpo.experiments import flatten_params

    default, eight = (flatten_params(read_params(p)) for p in ("params.yaml", "profiles/seeds8.yaml"))
    assert {k: eight[k] for k in eight if eight[k] != default.get(k)} == {"seeds": list(range(8))}
    assert set(eight) == set(default)


def test_energy_profile_is_the_long_one_from_the_energy_pids_demonstrations():
    from gcpo.experiments import flatten_params

    long, energy = (flatten_params(read_params(p)) for p in ("profiles/long.yaml", "profiles/energy.yaml"))
    changed = {k: energy[k] for k in energy if energy[k] != long.get(k)}
    assert changed == {"collect_demos.demonstrator": "energy", "refine_demos.iterations": 0, "pretrain_bc.demos": 0}
    assert set(energy) == set(long)


def test_long_ep2_profile_is_the_long_one_with_two_ppo_passes_per_rollout():
    from gcpo.experiments import flatten_params

    long, ep2 = (flatten_params(read_params(p)) for p in ("profiles/long.yaml", "profiles/long-ep2.yaml"))
    changed = {k: ep2[k] for k in ep2 if ep2[k] != long.get(k)}
    assert changed == {"train_gcpo.ppo.n_epochs": 2}
    assert set(ep2) == set(long)


def test_4m_profile_is_the_default_with_the_4m_recipe():
    from gcpo.experiments import flatten_params

    default, recipe = (flatten_params(read_params(p)) for p in ("params.yaml", "profiles/4m.yaml"))
    changed = {k: recipe[k] for k in recipe if recipe[k] != default.get(k)}
    assert changed == {"train_gcpo.ppo.total_steps": 4_000_000, "train_gcpo.checkpoints": [1_600_000],
                       "train_gcpo.ppo.n_epochs": 2, "train_gcpo.ppo.lr": 6e-4, "train_gcpo.ppo.log_std": -1.0}
    assert set(recipe) == set(default)


def test_4m_discern_profile_is_the_4m_recipe_with_discern_goals():
    from gcpo.experiments import flatten_params

    recipe, discern = (flatten_params(read_params(p)) for p in ("profiles/4m.yaml", "profiles/4m-discern.yaml"))
    assert {k: discern[k] for k in discern if discern[k] != recipe.get(k)} == {"train_gcpo.curriculum.sampler": "discern"}
    assert set(discern) == set(recipe)


def test_energy_ls1_profile_is_the_energy_one_with_the_4m_recipes_ppo_settings():
    from gcpo.experiments import flatten_params

    energy, recipe = (flatten_params(read_params(p)) for p in ("profiles/energy.yaml", "profiles/energy-ls1.yaml"))
    changed = {k: recipe[k] for k in recipe if recipe[k] != energy.get(k)}
    assert changed == {"train_gcpo.ppo.n_epochs": 2, "train_gcpo.ppo.lr": 6e-4, "train_gcpo.ppo.log_std": -1.0}
    assert set(recipe) == set(energy)


def test_shipped_params_have_no_extra_sections():
    known = {name for _, name in SECTIONS}
    extra = set(read_params("params.yaml")) - known
    assert extra <= {"seeds"}, extra


@pytest.mark.parametrize(
    "cls, data, message",
    [
        (TrainParams, {"curriculum": {"kappa": 1.5}}, "train_gcpo.curriculum.kappa = 1.5 is out of range; allowed: > 0.0 and <= 1.0"),
        (TrainParams, {"curriculum": {"kappa": 0.0}}, "train_gcpo.curriculum.kappa = 0.0 is out of range"),
        (TrainParams, {"curriculum": {"n_eval_goals": 0}}, "train_gcpo.curriculum.n_eval_goals = 0 is out of range; allowed: >= 1"),
        (TrainParams, {"curriculum": {"sampler": "her"}}, "train_gcpo.curriculum.sampler = 'her' is not allowed; allowed: one of 'mega'"),
        (TrainParams, {"ppo": {"n_envs": "many"}}, "train_gcpo.ppo.n_envs = 'many' has the wrong type; allowed: an integer"),
        (TrainParams, {"ppo": {"lr": True}}, "train_gcpo.ppo.lr = True has the wrong type"),
        (TrainParams, {"ppo": {"lrate": 0.1}}, "train_gcpo.ppo.lrate is not a known key; allowed:"),
        (TrainParams, {"curriculum": 3}, "train_gcpo.curriculum = 3 has the wrong type"),
        (BCParams, {"fraction": 0.0}, "pretrain_bc.fraction = 0.0 is out of range"),
        (BCParams, {"count": -1}, "pretrain_bc.count = -1 is out of range; allowed: >= 0"),
        (BCParams, {"count": 1.5}, "pretrain_bc.count = 1.5 has the wrong type; allowed: an integer"),
        (BCParams, {"count": "all"}, "pretrain_bc.count = 'all' has the wrong type; allowed: an integer"),
        (BCParams, {"goals": {"chi": [90]}}, "pretrain_bc.goals.chi = [90] must have exactly 2 entries"),
        (BCParams, {"goals": {"chi": [100, 90]}}, "pretrain_bc.goals.chi = [100.0, 90.0] has min 100 > max 90"),
        (BCParams, {"goals": {"chi": "90"}}, "pretrain_bc.goals.chi = '90' has the wrong type"),
        (BCParams, {"goals": {"chi": [90, True]}}, "pretrain_bc.goals.chi"),
        (BCParams, {"goals": {"psi": [0, 1]}}, "pretrain_bc.goals.psi is not a known key; allowed: chi, mu, v"),
        (BCParams, {"goals": [0, 1]}, "pretrain_bc.goals = [0, 1] has the wrong type"),
        (EnvParams, {"delta": -0.1}, "env.delta = -0.1 is out of range; allowed: > 0.0"),
        (EnvParams, {"n_r": 0}, "env.n_r = 0 is out of range; allowed: >= 1"),
        (TrainParams, {"curriculum": {"candidates": "replay"}}, "train_gcpo.curriculum.candidates = 'replay' is not allowed; allowed: one of 'mixture', 'buffer'"),
        (TrainParams, {"checkpoints": [400, 200]}, "train_gcpo.checkpoints = [400, 200] is not strictly increasing"),
        (TrainParams, {"checkpoints": [200, 200]}, "train_gcpo.checkpoints = [200, 200] is not strictly increasing"),
        (TrainParams, {"checkpoints": [0]}, "train_gcpo.checkpoints = (0,) is out of range; allowed: >= 1"),
        (TrainParams, {"checkpoints": [1.5]}, "train_gcpo.checkpoints[0] = 1.5 has the wrong type; allowed: an integer"),
        (TrainParams, {"checkpoints": 1000}, "train_gcpo.checkpoints = 1000 has the wrong type; allowed: a list"),
        (TrainParams, {"ppo": {"total_steps": 1000}, "checkpoints": [500, 1000]},
         "train_gcpo.checkpoints = [500, 1000] reaches train_gcpo.ppo.total_steps = 1000 (the final policy); allowed: budgets < total_steps"),
        (TrainParams, {"ppo": {"total_steps": 1000, "lr_schedule": "linear"}, "checkpoints": [500]},
         "train_gcpo.checkpoints = [500] with train_gcpo.ppo.lr_schedule = 'linear'"),
        (EnvParams, {"frame_stack": 0}, "env.frame_stack = 0 is out of range; allowed: >= 1 and <= 32"),
        (EnvParams, {"frame_stack": 33}, "env.frame_stack = 33 is out of range; allowed: >= 1 and <= 32"),
        (EnvParams, {"frame_stack": 2.0}, "env.frame_stack = 2.0 has the wrong type; allowed: an integer"),
        (EnvParams, {"frame_stack": "4"}, "env.frame_stack = '4' has the wrong type; allowed: an integer"),
        (EnvParams, {"reward_type": "XR"}, "env.reward_type = 'XR' is not allowed"),
        (CollectParams, {"grid": {"v": [300, 100, 10]}}, "collect_demos.grid.v = [300.0, 100.0, 10.0] has min 300.0 > max 100.0"),
        (CollectParams, {"grid": {"mu": [-10, 10, 0]}}, "collect_demos.grid.mu = [-10.0, 10.0, 0.0] has step 0.0; allowed: step > 0"),
        (CollectParams, {"grid": {"mu": [-10, 10]}}, "collect_demos.grid.mu = [-10, 10] must have exactly 3 entries"),
        (CollectParams, {"goal_space": "easy"}, "collect_demos.grid.v = [100.0, 300.0, 20.0] leaves the easy goal space"),
        (CollectParams, {"demonstrator": "lqr"}, "collect_demos.demonstrator = 'lqr' is not allowed; allowed: one of 'classic', 'energy'"),
    ],
)
def test_bad_params_give_one_clear_line(cls, data, message):
    name = {TrainParams: "train_gcpo", BCParams: "pretrain_bc", EnvParams: "env", CollectParams: "collect_demos"}[cls]
    with pytest.raises(ParamsError) as e:
        parse(cls, data, prefix=name)
    assert message in str(e.value)
    assert "\n" not in str(e.value)


def test_grid_size_of_paper():
    from gcpo.config import GridParams

    assert len(make_grid(GridParams(v=(100, 300, 10), mu=(-85, 85, 5), chi=(-170, 170, 5)))) == 50715


def test_missing_section_and_file(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text("env: {}\n")
    with pytest.raises(ParamsError, match="train_gcpo is missing"):
        load_section(TrainParams, "train_gcpo", p)
    with pytest.raises(ParamsError, match="does not exist"):
        load_section(TrainParams, "train_gcpo", tmp_path / "nope.yaml")


def test_seeds_validated(tmp_path):
    from gcpo.config import load_seeds

    assert load_seeds("params.yaml") == [0, 1]
    for bad, msg in [([], "non-empty"), ([0, -1], "holds -1"), ([1, 1], "repeats"), ("0", "wrong type")]:
        with pytest.raises(ParamsError, match=msg):
            load_seeds(params={"seeds": bad})


def test_outputs_keep_no_wall_clock():
    from gcpo.pipeline.common import WALL_CLOCK_KEYS, without_wall_clock

    m = {"seed": 0, "time_s": 1.0, "steps_per_s": 2.0, "train_time_s": 3.0, "wall_s": 4.0, "total_steps": 5,
         "env_workers": 2}
    assert without_wall_clock(m) == {"seed": 0, "total_steps": 5}
    assert WALL_CLOCK_KEYS == {"time_s", "train_time_s", "steps_per_s", "wall_s", "env_workers"}
