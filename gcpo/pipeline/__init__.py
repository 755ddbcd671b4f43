"""The stage bodies: what each DVC stage does, one module per stage, above the library layers
(envs, curriculum, demos, rl, baselines) and below the scripts in ``stages/``, which parse their
arguments, validate the params sections they read, check their inputs and call their module's
``run``.

- :mod:`~gcpo.pipeline.collect`: ``collect_demos``, the PID demonstrator on the goal grid -> D^0
- :mod:`~gcpo.pipeline.refine`: ``refine_demos``, IRPO refinement D^0 -> D^1 .. D^K
- :mod:`~gcpo.pipeline.bc`: ``pretrain_bc``, behavioural cloning on D^k
- :mod:`~gcpo.pipeline.warmup`: ``warmup_value``, the value net trained with the BC policy frozen
- :mod:`~gcpo.pipeline.train`: ``train_gcpo``, KL-PPO with the self-curriculum, and its ablations
- :mod:`~gcpo.pipeline.sac`: ``train_sac_her_mega``, the SAC + HER + MEGA baseline
- :mod:`~gcpo.pipeline.evaluate`: ``evaluate``, one method's policies on the fixed evaluation goals
- :mod:`~gcpo.pipeline.report`: ``report``, the results table beside the paper's, with the figures

and their shared plumbing:

- :mod:`~gcpo.pipeline.common`: stage seeds, progress lines, replicates in parallel processes,
  metrics without timings and their flat summary over seeds, the variant and method names
- :mod:`~gcpo.pipeline.models`: the policy spaces, the KL-PPO factory and its learning rate,
  saving policies and byte-reproducible SB3 models

Each per-replicate function takes the validated parameter sections of :mod:`gcpo.config`, one
replicate seed and an output folder, and writes its files atomically; the refinement composes
the BC, warm-up and training functions with its own budgets.
"""
