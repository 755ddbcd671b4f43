#!/usr/bin/env bash
# The paper's Table 7 (appendix D) as four DVC experiments: SAC+HER+MEGA, BC and GCPO on Reach and
# PointMaze, each under MR and NMR, on budgets that fit a 2-core machine.
#
#   scripts/table7.sh [--queue] [TASK_RT ...]     (TASK_RT: reach-MR reach-NMR pointmaze-MR pointmaze-NMR)
#
# The demonstrations are the paper's: flown for the Markovian goal (Minari's PointMaze data, the
# proportional controller on Reach) under both rewards, so that under NMR the policy learns the
# path condition from the reward, not from the demonstrations. DEMOS=same flies them under the
# run's own reward instead (the experiment is then named t7-<task>-<reward>-<reward>demos).
#
# Without --queue each experiment runs now, one after the other, in this workspace (params.yaml is
# restored from git before each); with --queue they are queued (start them with `dvc queue start`).
# Afterwards: `dvc exp show --json > exps.json && python -m gcpo.experiments collect --json exps.json`
# keeps them in reports/experiments.json, and `dvc repro report` writes the Table 7 section of
# reports/results.md. Environment: EXTRA (more -S options for every experiment).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

QUEUE=()
if [[ "${1:-}" == "--queue" ]]; then QUEUE=(--queue); shift; fi
RUNS=("$@")
[[ ${#RUNS[@]} -gt 0 ]] || RUNS=(reach-MR reach-NMR pointmaze-MR pointmaze-NMR)

# every task run: D^0 only (IRPO is the F-16's), 200 seeded evaluation goals, 50 for BC's quick look
COMMON=(-S pretrain_bc.demos=0 -S pretrain_bc.eval_goals=50 -S evaluate.n_goals=200)
# Reach: T_max 100 (panda-gym's 50 doubled for the NMR's waypoint); PyBullet steps ~300/s per core
REACH=(-S env.task=reach -S env.max_episode_steps=100 -S collect_demos.max_episode_steps=100
       -S warmup_value.max_steps=20000 -S train_gcpo.ppo.total_steps=100000 -S train_gcpo.curriculum.eval_freq=20000
       -S train_sac_her_mega.total_steps=30000 -S train_sac_her_mega.learning_starts=2000
       -S train_sac_her_mega.refit_every=2000)
# PointMaze: T_max 800 (the paper's); MuJoCo steps a few thousand per second per core
MAZE=(-S env.task=pointmaze -S env.max_episode_steps=800 -S collect_demos.max_episode_steps=800
      -S warmup_value.max_steps=50000 -S train_gcpo.ppo.total_steps=300000 -S train_gcpo.curriculum.eval_freq=50000
      -S train_sac_her_mega.total_steps=100000)
TARGETS=(evaluate@bc evaluate@gcpo evaluate@sac_her_mega)
read -r -a EXTRA_ARGS <<< "${EXTRA:-}"

for run in "${RUNS[@]}"; do
  task=${run%-*}; rt=${run#*-}
  case "$task" in
    reach) TASK=("${REACH[@]}") ;;
    pointmaze) TASK=("${MAZE[@]}") ;;
    *) echo "error: $run: allowed: reach-MR reach-NMR pointmaze-MR pointmaze-NMR" >&2; exit 2 ;;
  esac
  case "$rt" in MR|NMR) ;; *) echo "error: $run: the reward is MR or NMR" >&2; exit 2 ;; esac
  demos=MR name="t7-$task-${rt,,}"
  if [[ "${DEMOS:-MR}" == same ]]; then demos=$rt; [[ $rt == MR ]] || name="$name-${rt,,}demos"; fi
  [[ ${#QUEUE[@]} -gt 0 ]] || git checkout -- params.yaml
  echo "== $name"
  dvc exp run "${QUEUE[@]}" -n "$name" "${COMMON[@]}" "${TASK[@]}" -S env.reward_type="$rt" \
    -S collect_demos.reward_type="$demos" "${EXTRA_ARGS[@]}" "${TARGETS[@]}"
done
[[ ${#QUEUE[@]} -gt 0 ]] || git checkout -- params.yaml
