# The GCPO pipeline. Every stage lists exactly the params sections it reads, so that an edit
# re-runs only what depends on it:
#   train_gcpo.curriculum.*   -> train_gcpo@gcpo, train_gcpo_no_pretrain (and train_gcpo@gcpo_no_curriculum
#                                for N and eval_freq), their evaluate@*, report
#   pretrain_bc.fraction, .count, .goals -> pretrain_bc and everything after it, never the demonstrations
#   collect_demos.grid        -> everything
# Every key of a section is required (gcpo/config.py validates them); speed-only keys (SPEED_KNOBS) are never declared.
# Code deps are each stage's import closure (every gcpo file its script can import, function-level
# imports included; a folder only when all of it is in the closure): `python -m gcpo.codedeps` checks
# them, `python -m gcpo.codedeps --write` regenerates them, tests/test_codedeps.py fails on a missing one.
# Main chain:  dvc repro evaluate@gcpo      Whole comparison:  dvc repro

stages:
  collect_demos:
    cmd: python stages/collect_demos.py --params params.yaml --out data/demos/d0 --metrics metrics/collect_demos.json --plots plots/collect_demos
    deps:
      - stages/collect_demos.py
      - gcpo/__init__.py
      - gcpo/codedeps.py
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/collect.py
      - gcpo/demos/dataset.py
      - gcpo/demos/mirror.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/demos/tasks.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/figures.py
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/collect.py
      - gcpo/pipeline/common.py
      - gcpo/quality.py
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:               # not n_workers / chunk_size: speed only, the same bytes for any value
      - collect_demos.seed
      - collect_demos.demonstrator
      - collect_demos.goal_space
      - collect_demos.reward_type
      - collect_demos.max_episode_steps
      - collect_demos.grid
      - collect_demos.mirror
      - collect_demos.task_goals  # read only for env.task reach / pointmaze (the F-16's outputs never record it)
      - env.task
      - env.delta         # the demonstrations are judged with the task's tolerance, look-back and
      - env.n_r           # failure penalty; their goal space, reward and T_max are collect_demos'
      - env.gamma
    outs:
      - data/demos/d0
    metrics:
      - metrics/collect_demos.json:
          cache: false
    plots:
      - plots/collect_demos/lengths.csv:
          cache: false
          x: length
          y: count
      - plots/collect_demos/lengths.png:
          cache: false
      - plots/collect_demos/coverage.png:
          cache: false

  refine_demos:
    cmd: python stages/refine_demos.py --params params.yaml --d0 data/demos/d0 --out data/demos/refined --metrics metrics/refine_demos.json --plots plots/refine_demos
    deps:
      - data/demos/d0
      - stages/refine_demos.py
      - gcpo/__init__.py
      - gcpo/codedeps.py
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/collect.py
      - gcpo/demos/dataset.py
      - gcpo/demos/mirror.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/figures.py
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/bc.py
      - gcpo/pipeline/callbacks.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/models.py
      - gcpo/pipeline/refine.py
      - gcpo/pipeline/train.py
      - gcpo/pipeline/warmup.py
      - gcpo/quality.py
      - gcpo/rl
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:               # not n_workers / chunk_size: speed only
      - refine_demos.seed
      - refine_demos.iterations
      - refine_demos.bc
      - refine_demos.warmup
      - refine_demos.ppo
      - refine_demos.eval_goals
      - refine_demos.mirror
      - collect_demos.grid  # the grid its rollouts fly, with the demonstrations' env
      - collect_demos.goal_space
      - collect_demos.reward_type
      - collect_demos.max_episode_steps
      - env.task            # reach / pointmaze: no refinement (D^0 passes through)
      - env.goal_space      # not env.frame_stack: the refinement's learners see the current state
      - env.reward_type
      - env.delta
      - env.n_r
      - env.max_episode_steps
      - env.gamma
    outs:
      - data/demos/refined
    metrics:
      - metrics/refine_demos.json:
          cache: false
    plots:
      - plots/refine_demos/iterations.csv:
          cache: false
          x: iteration
          y: coverage_pct
      - plots/refine_demos/iterations.png:
          cache: false

  pretrain_bc:
    cmd: python stages/pretrain_bc.py --params params.yaml --demos data/demos --out models/bc --metrics metrics/pretrain_bc.json --plots plots/pretrain_bc
    deps:
      - data/demos/d0
      - data/demos/refined
      - stages/pretrain_bc.py
      - gcpo/__init__.py
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/dataset.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/figures.py
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/bc.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/models.py
      - gcpo/quality.py
      - gcpo/rl
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:
      - pretrain_bc
      - env
      - seeds
    outs:
      - models/bc
    metrics:
      - metrics/pretrain_bc.json:
          cache: false
    plots:
      - plots/pretrain_bc/loss.csv:
          cache: false
          x: epoch
          y: val_loss
      - plots/pretrain_bc/loss.png:
          cache: false

  warmup_value:
    cmd: python stages/warmup_value.py --params params.yaml --bc models/bc --out models/warmup --metrics metrics/warmup_value.json --plots plots/warmup_value
    deps:
      - models/bc
      - stages/warmup_value.py
      - gcpo/__init__.py
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/models.py
      - gcpo/pipeline/warmup.py
      - gcpo/quality.py
      - gcpo/rl
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:
      - warmup_value
      - env
      - seeds
    outs:
      - models/warmup
    metrics:
      - metrics/warmup_value.json:
          cache: false
    plots:
      - plots/warmup_value/explained_variance.csv:
          cache: false
          x: steps
          y: explained_variance

  train_gcpo:
    # GCPO w/o curriculum (uniform goals) reads only N and eval_freq of the curriculum section, so a
    # kappa, sampler or mixture ablation does not re-run it (tests/rl/test_no_curriculum_params.py)
    foreach:
      gcpo: {cur_a: train_gcpo.curriculum, cur_b: train_gcpo.curriculum}
      gcpo_no_curriculum: {cur_a: train_gcpo.curriculum.n_eval_goals, cur_b: train_gcpo.curriculum.eval_freq}
    do:
      cmd: python stages/train_gcpo.py --variant ${key} --params params.yaml --init models/warmup --demos data/demos/d0 --out models/${key} --metrics metrics/train_gcpo/${key}.json --plots plots/train_gcpo/${key}
      deps:
        - models/warmup
        - data/demos/d0
        - stages/train_gcpo.py
        - gcpo/__init__.py
        - gcpo/compute.py
        - gcpo/config.py
        - gcpo/curriculum
        - gcpo/demos/__init__.py
        - gcpo/demos/dataset.py
        - gcpo/demos/pid.py
        - gcpo/demos/rollout.py
        - gcpo/determinism.py
        - gcpo/envs
        - gcpo/figures.py
        - gcpo/files.py
        - gcpo/pipeline/__init__.py
        - gcpo/pipeline/callbacks.py
        - gcpo/pipeline/common.py
        - gcpo/pipeline/models.py
        - gcpo/pipeline/train.py
        - gcpo/quality.py
        - gcpo/rl
        - gcpo/stage_cli.py
        - gcpo/tasks
      params:
        - train_gcpo.ppo
        - ${item.cur_a}
        - ${item.cur_b}
        - train_gcpo.checkpoints
        - env
        - seeds
      outs:
        - models/${key}
      metrics:
        - metrics/train_gcpo/${key}.json:
            cache: false
      plots:
        - plots/train_gcpo/${key}/curve.csv:
            cache: false
            x: timesteps
            y: eval_success_rate
        - plots/train_gcpo/${key}/goals.csv:
            cache: false
            x: timesteps
            y: mu
        - plots/train_gcpo/${key}/success.png:
            cache: false
        - plots/train_gcpo/${key}/difficulty.png:
            cache: false
        - plots/train_gcpo/${key}/goals.png:
            cache: false

  train_gcpo_no_pretrain:
    cmd: python stages/train_gcpo.py --variant gcpo_no_pretrain --params params.yaml --out models/gcpo_no_pretrain --metrics metrics/train_gcpo/gcpo_no_pretrain.json --plots plots/train_gcpo/gcpo_no_pretrain
    deps:
      - stages/train_gcpo.py
      - gcpo/__init__.py
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/dataset.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/figures.py
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/callbacks.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/models.py
      - gcpo/pipeline/train.py
      - gcpo/quality.py
      - gcpo/rl
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:
      - train_gcpo
      - env
      - seeds
    outs:
      - models/gcpo_no_pretrain
    metrics:
      - metrics/train_gcpo/gcpo_no_pretrain.json:
          cache: false
    plots:
      - plots/train_gcpo/gcpo_no_pretrain/curve.csv:
          cache: false
          x: timesteps
          y: eval_success_rate
      - plots/train_gcpo/gcpo_no_pretrain/success.png:
          cache: false

  train_sac_her_mega:
    cmd: python stages/train_sac_her_mega.py --params params.yaml --out models/sac_her_mega --metrics metrics/train_sac_her_mega.json
    deps:
      - stages/train_sac_her_mega.py
      - gcpo/__init__.py
      - gcpo/baselines
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/callbacks.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/models.py
      - gcpo/pipeline/sac.py
      - gcpo/quality.py
      - gcpo/rl
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:
      - train_sac_her_mega
      - env
      - seeds
    outs:
      - models/sac_her_mega
    metrics:
      - metrics/train_sac_her_mega.json:
          cache: false

  evaluate:
    foreach:
      bc: {models: models/bc}
      gcpo: {models: models/gcpo}
      gcpo_no_curriculum: {models: models/gcpo_no_curriculum}
      gcpo_no_pretrain: {models: models/gcpo_no_pretrain}
      sac_her_mega: {models: models/sac_her_mega}
    do:
      cmd: python stages/evaluate.py --method ${key} --params params.yaml --models ${item.models} --metrics metrics/evaluate/${key}.json --plots plots/evaluate/${key}
      deps:
        - ${item.models}
        - stages/evaluate.py
        - gcpo/__init__.py
        - gcpo/baselines
        - gcpo/compute.py
        - gcpo/config.py
        - gcpo/curriculum
        - gcpo/demos/__init__.py
        - gcpo/demos/pid.py
        - gcpo/demos/rollout.py
        - gcpo/determinism.py
        - gcpo/envs
        - gcpo/figures.py
        - gcpo/files.py
        - gcpo/pipeline/__init__.py
        - gcpo/pipeline/common.py
        - gcpo/pipeline/evaluate.py
        - gcpo/quality.py
        - gcpo/rl
        - gcpo/stage_cli.py
        - gcpo/tasks
      params:             # not n_envs: speed only, the same results for any value
        - evaluate.seed
        - evaluate.n_goals
        - env
        - seeds
      metrics:
        - metrics/evaluate/${key}.json:
            cache: false
      plots:
        - plots/evaluate/${key}/achieved.csv:
            cache: false
            x: v
            y: mu
        - plots/evaluate/${key}/achieved_goals.png:
            cache: false

  evaluate_demonstrator:    # the demonstrator itself (collect_demos.demonstrator; a task's own) on the same goals
    cmd: python stages/evaluate_demonstrator.py --params params.yaml --metrics metrics/evaluate/demonstrator.json --plots plots/evaluate/demonstrator
    deps:
      - stages/evaluate_demonstrator.py
      - gcpo/__init__.py
      - gcpo/baselines
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/pid.py
      - gcpo/demos/rollout.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/figures.py
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/evaluate.py
      - gcpo/quality.py
      - gcpo/rl
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:             # not n_envs: speed only; no seeds: the demonstrator is flown once
      - collect_demos.demonstrator
      - evaluate.seed
      - evaluate.n_goals
      - env
    metrics:
      - metrics/evaluate/demonstrator.json:
          cache: false
    plots:
      - plots/evaluate/demonstrator/achieved.csv:
          cache: false
          x: v
          y: mu
      - plots/evaluate/demonstrator/achieved_goals.png:
          cache: false

  report:
    cmd: python stages/report.py --params params.yaml --metrics metrics --plots plots --demos data/demos --bc models/bc --experiments reports/experiments.json --out reports/results.md
    deps:
      - metrics/evaluate/bc.json
      - metrics/evaluate/gcpo.json
      - metrics/evaluate/gcpo_no_curriculum.json
      - metrics/evaluate/gcpo_no_pretrain.json
      - metrics/evaluate/sac_her_mega.json
      - metrics/evaluate/demonstrator.json
      - data/demos/d0       # the sets' summaries (no timings, unlike metrics/refine_demos.json)
      - data/demos/refined
      - models/bc           # seed_*/metrics.json: the demonstrations BC used
      - reports/experiments.json    # the experiments' results (python -m gcpo.experiments collect), tracked by git
      - plots/train_gcpo/gcpo/curve.csv                 # the training curves: what the curriculum changes
      - plots/train_gcpo/gcpo_no_curriculum/curve.csv
      - plots/collect_demos/coverage.png                # the figures the report shows (copied to reports/figures)
      - plots/collect_demos/lengths.png
      - plots/refine_demos/iterations.png
      - plots/pretrain_bc/loss.png
      - plots/train_gcpo/gcpo/success.png
      - plots/train_gcpo/gcpo/difficulty.png
      - plots/train_gcpo/gcpo/goals.png
      - plots/train_gcpo/gcpo_no_curriculum/success.png
      - plots/train_gcpo/gcpo_no_pretrain/success.png
      - plots/evaluate/gcpo/achieved_goals.png
      - plots/evaluate/bc/achieved_goals.png
      - plots/evaluate/sac_her_mega/achieved_goals.png
      - stages/report.py
      - gcpo/__init__.py
      - gcpo/compute.py
      - gcpo/config.py
      - gcpo/curriculum
      - gcpo/demos/__init__.py
      - gcpo/demos/pid.py
      - gcpo/determinism.py
      - gcpo/envs
      - gcpo/experiments.py
      - gcpo/figures.py
      - gcpo/files.py
      - gcpo/pipeline/__init__.py
      - gcpo/pipeline/ablations.py
      - gcpo/pipeline/common.py
      - gcpo/pipeline/report.py
      - gcpo/quality.py
      - gcpo/stage_cli.py
      - gcpo/tasks
    params:
      - pretrain_bc         # which cells of the ablation tables this run fills
      - train_gcpo.curriculum
      - env
      - seeds
    outs:
      - reports/results.md:
          cache: false
      - reports/figures:
          cache: false

plots:
  - difficulty of behavioural goals:
      template: linear
      x: timesteps
      y:
        plots/train_gcpo/gcpo/curve.csv: behaviour_goal_difficulty
        plots/train_gcpo/gcpo_no_curriculum/curve.csv: behaviour_goal_difficulty
  - demonstration length over refinement:
      x: iteration
      y:
        plots/refine_demos/iterations.csv: length_mean
  - GCPO success against the training budget:
      x: steps
      y:
        reports/figures/budget_curve.csv: success_rate_nmr
  - online success per source of behavioural goals:
      template: scatter
      x: timesteps
      y:
        reports/figures/curriculum_course.csv: online_success
