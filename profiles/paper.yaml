# The paper's setting (its Tables 4 and 6): the 50,715-goal demonstration grid, three IRPO
# iterations (D_E^0..D_E^3), 300 BC epochs at batch 4096, PPO at lr 1e-4 / batch 4096 /
# n_steps 2048 / 64 envs with gSDE exploration for 2e8 steps, 5 seeds.
#     cp profiles/paper.yaml params.yaml && dvc repro
# What it needs (benchmarks/train_scaling.py projects it from per-core rates measured on a 2-core
# machine; docs/benchmarks.md lists the figures and the assumptions): about 125 hours (5.2 days)
# on 2 cores; about 22 hours on one 64-core machine (compute.env_workers 0: the 5 seeds of a
# training stage get 12 env workers each, 60 cores); about 20 hours on four 64-core machines as a
# Ray cluster (compute.backend ray, address auto, cpus_per_task 16; the repository on a shared
# filesystem). A seed's training splits its env steps, its rollouts' policy forward, its PPO
# update (on as many threads) and its curriculum's evaluation rounds over its env workers; SB3's
# bookkeeping and the mixture fits stay on one core (about 4 % of a 1-worker step), so a 2e8-step
# training takes about 1.5 hours at 12 env workers and 8 at 1 (3 variants, one after another; the
# projection scales Amdahl's law by the measured 2-worker efficiency, 0.66). More nodes shorten
# the grid rollouts and BC, not the trainings: a cluster pays off by running experiments side by side
# (README, "Many experiments").
seeds:
- 0
- 1
- 2
- 3
- 4
env:
  task: vvc
  goal_space: hard
  reward_type: NMR
  delta: 0.058
  n_r: 10
  max_episode_steps: 400
  gamma: 0.995
  frame_stack: 1
collect_demos:
  seed: 0
  demonstrator: classic
  goal_space: hard
  reward_type: NMR
  max_episode_steps: 1200
  grid:
    v:
    - 100
    - 300
    - 10
    mu:
    - -85
    - 85
    - 5
    chi:
    - -170
    - 170
    - 5
  mirror: true
  task_goals: 1000
  n_workers: 0
  chunk_size: 128
refine_demos:
  seed: 0
  iterations: 3
  bc:
    batch_size: 4096
    epochs: 300
    lr: 0.001
    ent_weight: 0.01
    l2_weight: 0.0
    val_fraction: 0.1
    eval_goals: 0
  warmup:
    max_steps: 1000000
    lr: 0.001
    patience: 3
    min_delta: 0.005
    n_envs: 64
    n_steps: 2048
    batch_size: 4096
    n_epochs: 5
    gae_lambda: 0.95
    max_grad_norm: 0.5
    log_std: -1.6
    reward_scale: 0.01
    use_sde: true
    sde_sample_freq: -1
  ppo:
    total_steps: 50000000
    n_envs: 64
    n_steps: 2048
    batch_size: 4096
    n_epochs: 5
    lr: 0.0001
    lr_schedule: constant
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    kl_coef: 0.001
    log_std: -1.6
    reward_scale: 0.01
    use_sde: true
    sde_sample_freq: -1
  eval_goals: 32
  mirror: true
  n_workers: 0
  chunk_size: 128
pretrain_bc:
  demos: 0
  fraction: 1.0
  count: 0
  goals:
    v: null
    mu: null
    chi: null
  batch_size: 4096
  epochs: 300
  lr: 0.001
  ent_weight: 0.01
  l2_weight: 0.0
  val_fraction: 0.1
  eval_goals: 1000
warmup_value:
  max_steps: 2000000
  lr: 0.001
  patience: 3
  min_delta: 0.005
  n_envs: 64
  n_steps: 2048
  batch_size: 4096
  n_epochs: 5
  gae_lambda: 0.95
  max_grad_norm: 0.5
  log_std: -1.6
  reward_scale: 0.01
  use_sde: true
  sde_sample_freq: -1
train_gcpo:
  ppo:
    total_steps: 200000000
    n_envs: 64
    n_steps: 2048
    batch_size: 4096
    n_epochs: 5
    lr: 0.0001
    lr_schedule: constant
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    kl_coef: 0.001
    log_std: -1.6
    reward_scale: 0.01
    use_sde: true
    sde_sample_freq: -1
  curriculum:
    sampler: mega
    n_eval_goals: 32
    eval_freq: 1000000
    kappa: 0.9
    n_components: 3
    min_goals: 10
    n_candidates: 20
    candidates: mixture
    reg_covar: 0.001
  checkpoints: []
train_sac_her_mega:
  total_steps: 10000000
  n_envs: 16
  learning_starts: 5000
  batch_size: 512
  train_freq: 4
  gradient_steps: 1
  lr: 0.0003
  n_sampled_goal: 4
  refit_every: 5000
  n_candidates: 20
evaluate:
  seed: 12345
  n_goals: 1000
  n_envs: 16
compute:  # where the work runs (speed only); on a cluster: backend ray, address auto
  backend: local
  address: null
  cpus_per_task: 1
  env_workers: 0
