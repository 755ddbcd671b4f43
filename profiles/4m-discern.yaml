# The 4M recipe with DISCERN behavioural goals (profiles/4m.yaml with
# train_gcpo.curriculum.sampler: discern; the report's discern-ep2-lr6e-4-ls1.0-4m runs, seeds 0-5:
# every seed above 85 % by 4*10^6 steps, and ahead of uniform goals at the 1.6M checkpoint, see the
# report's budget curve). The GCPO chain alone, from the default run's cached
# stages (about 25 minutes on 2 quiet cores, the 2 seeds in parallel):
#     dvc exp run -n discern-ep2-lr6e-4-ls1.0-4m -S train_gcpo.ppo.total_steps=4000000 \
#         -S 'train_gcpo.checkpoints=[1600000]' -S train_gcpo.ppo.n_epochs=2 \
#         -S train_gcpo.ppo.lr=0.0006 -S train_gcpo.ppo.log_std=-1.0 \
#         -S train_gcpo.curriculum.sampler=discern evaluate@gcpo
# or every GCPO training at this budget:
#     cp profiles/4m-discern.yaml params.yaml && dvc repro

seeds: [0, 1]             # every learning stage runs once per seed (in parallel); figures are mean +- std

env:                      # the task that learning stages train and evaluate on (paper Table 5)
  task: vvc               # vvc (the F-16) | reach | pointmaze (paper appendix D; README "Other tasks")
  goal_space: hard        # easy | medium | hard
  reward_type: NMR        # MR (eq. 4) | NMR (eq. 5)
  delta: 0.058            # success tolerance on the goal distance
  n_r: 10                 # NMR look-back
  max_episode_steps: 400  # T_max
  gamma: 0.995            # the one discount: failure penalty, PPO, warm-up, refinement, SAC
  frame_stack: 1          # states the policy sees, newest first (paper appendix F); not the demonstrations'

collect_demos:            # PID demonstrations D^0 on a goal grid (paper appendix A.5)
  seed: 0
  demonstrator: classic   # classic (the paper's D_E^0 regime) | energy (energy management: most hard goals)
  goal_space: hard
  reward_type: NMR
  max_episode_steps: 400  # T_max of the task: demonstrations the learner can match (the reference: 1200)
  grid:                   # [min, max, step]; the paper's: v 100..300/10, mu -85..85/5, chi -170..170/5
    v: [100, 300, 20]
    mu: [-80, 80, 10]
    chi: [-170, 170, 20]
  mirror: true
  task_goals: 1000        # env.task reach / pointmaze: goals its demonstrator flies (the paper's 1000 demonstrations)
  n_workers: 0            # 0 = every core (speed only)
  chunk_size: 128         # speed only

refine_demos:             # IRPO: D^0 -> D^1 -> ... -> D^K (each iteration: BC, warm-up, KL-PPO, grid rollout)
  seed: 0
  iterations: 1
  bc:                     # BC on D^{k-1}
    batch_size: 2048
    epochs: 20
    lr: 0.001
    ent_weight: 0.01
    l2_weight: 0.0
    val_fraction: 0.1
    eval_goals: 0
  warmup:                 # value warm-up, policy frozen
    max_steps: 60000
    lr: 0.001
    patience: 3
    min_delta: 0.005
    n_envs: 16              # envs per rollout (n_envs x n_steps transitions per update)
    n_steps: 256
    batch_size: 1024
    n_epochs: 5
    gae_lambda: 0.95
    max_grad_norm: 0.5
    log_std: -1.6
    reward_scale: 0.01
    use_sde: false
    sde_sample_freq: -1
  ppo:                    # KL-PPO, goals uniform on the desired space
    total_steps: 500000
    n_envs: 16              # envs per rollout (n_envs x n_steps transitions per update)
    n_steps: 256
    batch_size: 1024
    n_epochs: 5
    lr: 0.0003
    lr_schedule: constant
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    kl_coef: 0.001
    log_std: -1.6
    reward_scale: 0.01
    use_sde: false
    sde_sample_freq: -1
  eval_goals: 32          # online evaluations of the KL-PPO (at its start and its end)
  mirror: true
  n_workers: 0            # speed only
  chunk_size: 128         # speed only

pretrain_bc:              # imitation's BC (paper Table 6a)
  demos: 1                # which D^k: 0 = the PID set, 1 = after one IRPO refinement (paper Table 2 rows)
  fraction: 1.0           # 0.1 / 0.5 / 1.0 ablation
  count: 0                # demonstrations drawn after the filter and the fraction (0 = all; the paper's 1000)
  goals:                  # keep the demonstrations whose goal lies in [min, max] per axis (null = any)
    v: null
    mu: null
    chi: null             # [90, 90]: the paper's D_[chi=90] (appendix E.1)
  batch_size: 2048
  epochs: 30
  lr: 0.001
  ent_weight: 0.01
  l2_weight: 0.0
  val_fraction: 0.1
  eval_goals: 200

warmup_value:             # value net on online rollouts, policy frozen (appendix C)
  max_steps: 200000
  lr: 0.001
  patience: 3
  min_delta: 0.005
  n_envs: 16              # envs per rollout (n_envs x n_steps transitions per round)
  n_steps: 256
  batch_size: 1024
  n_epochs: 5
  gae_lambda: 0.95
  max_grad_norm: 0.5
  log_std: -1.6
  reward_scale: 0.01
  use_sde: false          # the frozen policy's exploration: SB3's diagonal noise (true: gSDE)
  sde_sample_freq: -1

train_gcpo:               # KL-regularised PPO + online self-curriculum (Algorithm 1)
  ppo:
    total_steps: 4000000
    n_envs: 16              # envs per rollout (n_envs x n_steps transitions per update)
    n_steps: 256
    batch_size: 1024
    n_epochs: 2             # 2 passes over each rollout (5 in the default run)
    lr: 0.0006              # 3e-4 in the default run
    lr_schedule: constant     # constant | linear (lr -> 0 over total_steps)
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    kl_coef: 0.01           # lambda; the paper's 1e-3 (profiles/paper.yaml) lets 1.6M steps drift far from BC
    log_std: -1.0           # initial action std about 0.37 (the default run: -1.6, about 0.2)
    reward_scale: 0.01
    use_sde: true           # gSDE exploration, as the paper's PPO (Table 6b); false: SB3's diagonal noise
    sde_sample_freq: -1     # gSDE noise redrawn once per rollout
  curriculum:
    sampler: discern      # mega | rig | discern | none | expert (the default run: mega)
    n_eval_goals: 32      # N
    eval_freq: 100000
    kappa: 0.9
    n_components: 3
    min_goals: 10
    n_candidates: 20      # M
    candidates: mixture   # MEGA's candidates from: mixture (the fitted p_ag) | buffer (the achieved goals)
    reg_covar: 0.001
  checkpoints: [1600000]   # the default budget: the budget curve from one run

train_sac_her_mega:       # the off-policy baseline: SAC + HER (Markovian reward) + MEGA goals
  total_steps: 100000
  n_envs: 4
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
  n_envs: 16              # speed only

compute:                  # where the work runs; speed only: no stage declares it, no output depends on it
  backend: local          # local (processes on this machine) | ray (tasks on a Ray cluster)
  address: null           # ray: the cluster (null: a Ray instance started for the stage; "auto": the running cluster; "ray://host:10001" or "host:6379")
  cpus_per_task: 1        # ray: CPUs each task reserves
  env_workers: 1          # env worker processes per training seed (1 = in the training process; 0 = the cores shared among the seeds)
