#!/usr/bin/env bash
# Many experiments across machines, end to end on this machine: a shared git remote and a shared
# DVC remote, two "machines" that each run their share of a grid and push their experiments, and an
# analyst who pulls them all, tabulates them side by side and applies one.
#
#   scripts/experiments_across_machines.sh [WORKDIR]
#
# Everything is made under WORKDIR (default: a new temporary folder), which is left in place:
#   origin/    the pipeline repo (gcpo.repo.make_pipeline_repo on the tiny params) that runs the
#              base pipeline (dvc repro) once, commits dvc.lock and pushes (git push, dvc push)
#   remote.git the shared git remote (a bare repository); dvc-remote/ the shared DVC remote
#   machine-a/, machine-b/  separate clones (each with its own DVC cache): dvc pull the base, run
#              their cells of the grid (python -m gcpo.experiments grid ... --start), dvc exp push
#   analyst/   a clone that runs nothing: dvc exp pull, the table of every cell, dvc exp apply
#
# The grid is train_gcpo.curriculum.n_eval_goals x kappa: machine A runs N=NA, machine B N=NB, both
# kappa in KAPPAS. Environment: PYTHON (default: the project's .venv/bin/python, else python3),
# GCPO_TINY_EXTRA (a JSON params override merged over gcpo.repo.TINY and this script's own),
# NA / NB / KAPPAS (the grid), JOBS (queue workers per machine, default 2), BASE_TARGETS (the
# stages the base run reproduces, default: the whole pipeline; evaluate@gcpo is the main chain,
# after which dvc exp apply names the never-run stages' outputs as missing), BASE_CACHE (a DVC cache
# directory for origin's base run, e.g. the cache of an earlier run of the same params: DVC's
# run-cache then restores its stages instead of running them; default: origin's own new cache;
# the machines and the analyst always have their own).
set -euo pipefail

PROJECT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
if [[ -z "${PYTHON:-}" ]]; then
  if [[ -x "$PROJECT/.venv/bin/python" ]]; then PYTHON="$PROJECT/.venv/bin/python"; else PYTHON=python3; fi
fi
WORK=${1:-$(mktemp -d "${TMPDIR:-/tmp}/gcpo-exps.XXXXXX")}
mkdir -p "$WORK"
WORK=$(cd "$WORK" && pwd)
NA=${NA:-8}
NB=${NB:-12}
KAPPAS=${KAPPAS:-0.3,0.6}
JOBS=${JOBS:-2}
BASE_TARGETS=${BASE_TARGETS:-}
export DVC_NO_ANALYTICS=1 PYTHONDONTWRITEBYTECODE=1
export PATH="$(dirname "$PYTHON"):$PATH"  # the project's dvc, which the queue's workers run too
T0=$SECONDS

for d in origin remote.git dvc-remote machine-a machine-b analyst; do
  if [[ -e "$WORK/$d" ]]; then echo "error: $WORK/$d exists: give an empty WORKDIR" >&2; exit 2; fi
done

say() { printf '\n== %s (%d s)\n' "$*" "$((SECONDS - T0))"; }
exps() { PYTHONPATH="$1" "$PYTHON" -m gcpo.experiments --repo "$1" "${@:2}"; }
identity() { git -C "$1" config user.email "$2@gcpo" && git -C "$1" config user.name "$2"; }

say "the pipeline repo on tiny params: $WORK/origin"
# TINY, and a curriculum that fits its mixture from the first successes (min_goals 1, one
# component), so that kappa changes the trained policy even on this budget
"$PYTHON" -c '
import json, os, sys
from pathlib import Path

import yaml

from gcpo.repo import PROJECT, make_pipeline_repo, override, tiny_params

params = tiny_params(yaml.safe_load((PROJECT / "params.yaml").read_text()))
params = override(params, {"train_gcpo": {"curriculum": {"min_goals": 1, "n_components": 1}}})
params = override(params, json.loads(os.environ.get("GCPO_TINY_EXTRA") or "{}"))
make_pipeline_repo(Path(sys.argv[1]), params)
' "$WORK/origin"

say "the shared remotes: git $WORK/remote.git, DVC $WORK/dvc-remote"
git init -q --bare "$WORK/remote.git"
git -C "$WORK/remote.git" symbolic-ref HEAD refs/heads/main
mkdir -p "$WORK/dvc-remote"
cd "$WORK/origin"
git remote add origin "$WORK/remote.git"
dvc remote add -q -d shared "$WORK/dvc-remote"
if [[ -n "${BASE_CACHE:-}" ]]; then dvc cache dir --local "$BASE_CACHE"; fi  # untracked: no clone inherits it
git add .dvc/config && git commit -qm "the shared DVC remote"

say "the base pipeline, once: dvc repro ${BASE_TARGETS:-(all of it)}, then git push + dvc push"
# shellcheck disable=SC2086  # BASE_TARGETS: stage names, split on spaces
PYTHONPATH="$WORK/origin" dvc repro -q $BASE_TARGETS
git add -A && git commit -qm "base run: dvc.lock, metrics, plots"
git push -q origin HEAD:refs/heads/main
dvc push

run_machine() {  # name, N of its cells
  local dir="$WORK/machine-$1"
  git clone -q "$WORK/remote.git" "$dir"
  identity "$dir" "machine-$1"
  # shellcheck disable=SC2086
  (cd "$dir" && dvc pull ${BASE_TARGETS:+--with-deps $BASE_TARGETS})
  exps "$dir" grid --set "train_gcpo.curriculum.n_eval_goals=$2" --set "train_gcpo.curriculum.kappa=$KAPPAS" \
    --name-prefix t3 --start -j "$JOBS" --poll 3 evaluate@gcpo
}
say "machines A and B at once: clone, dvc pull, cells N=$NA (A) and N=$NB (B) x kappa=$KAPPAS"
run_machine a "$NA" >"$WORK/machine-a.log" 2>&1 &
pid_a=$!
run_machine b "$NB" >"$WORK/machine-b.log" 2>&1 &
pid_b=$!
failed=""
wait "$pid_a" || failed+=" A"
wait "$pid_b" || failed+=" B"
for m in a b; do sed "s/^/  [machine $m] /" "$WORK/machine-$m.log"; done
if [[ -n "$failed" ]]; then
  echo "error: machine$failed failed (logs: $WORK/machine-a.log, $WORK/machine-b.log)" >&2
  exit 1
fi
for m in a b; do
  say "machine $m: dvc exp push (git refs to remote.git, outputs to dvc-remote)"
  exps "$WORK/machine-$m" share push origin
done

say "the analyst: clone, dvc exp pull (refs + outputs), the table"
git clone -q "$WORK/remote.git" "$WORK/analyst"
identity "$WORK/analyst" analyst
exps "$WORK/analyst" share pull origin
exps "$WORK/analyst" table --name-prefix t3 --param train_gcpo.curriculum.n_eval_goals \
  --param train_gcpo.curriculum.kappa --metric metrics/evaluate/gcpo.json:success_rate_nmr \
  --metric metrics/train_gcpo/gcpo.json:final_eval_success_rate --out "$WORK/table.md" >/dev/null

cells=()
for n in "$NA" "$NB"; do
  IFS=, read -ra ks <<<"$KAPPAS"
  for k in "${ks[@]}"; do cells+=("t3-n$n-k$k"); done
done
for c in "${cells[@]}"; do
  row=$(grep "^| $c |" "$WORK/table.md" || true)
  if [[ -z "$row" ]]; then echo "error: the analyst does not see experiment $c (table: $WORK/table.md)" >&2; exit 1; fi
  if [[ "$row" != *"| done |" ]] || [[ "$row" == *"not run"* ]]; then
    echo "error: experiment $c has no metrics at the analyst: $row" >&2; exit 1
  fi
done

apply=${cells[${#cells[@]}-1]}
say "the analyst applies $apply: its artifacts from the DVC remote"
cd "$WORK/analyst"
set +e
applied=$(dvc exp apply "$apply" 2>&1)
rc=$?
set -e
if ((rc)); then
  # dvc exp apply checks out every output of the pipeline: after a base that ran part of it
  # (BASE_TARGETS), it names the outputs of the stages that never ran as missing (and restores the
  # rest); a missing output that dvc.lock records is an error
  missing=$(printf '%s\n' "$applied" | sed -n '/Checkout failed for following targets:/,/Is your cache up to date/p' \
    | sed '1d;$d')
  recorded=$("$PYTHON" -c '
import sys, yaml
outs = {o["path"] for s in yaml.safe_load(open("dvc.lock"))["stages"].values() for o in s.get("outs", [])}
print(" ".join(t for t in sys.argv[1:] if t in outs))' $missing)
  if [[ -z "$BASE_TARGETS" || -z "$missing" || -n "$recorded" ]]; then
    printf '%s\n' "$applied" >&2
    echo "error: dvc exp apply $apply failed" >&2
    exit 1
  fi
  echo "note: dvc exp apply restored every output dvc.lock records; it names those of the stages the base" \
    "never ran (BASE_TARGETS=$BASE_TARGETS) as missing:" $missing
else
  printf '%s\n' "$applied"
fi
model=$(find models/gcpo -name final_policy.pt | sort | head -n 1)
if [[ -z "$model" ]]; then echo "error: dvc exp apply $apply restored no models/gcpo" >&2; exit 1; fi
if ! dvc status -q train_gcpo@gcpo evaluate@gcpo; then
  echo "error: after dvc exp apply $apply, dvc status train_gcpo@gcpo evaluate@gcpo is not clean" >&2; exit 1
fi
ref=$(git for-each-ref --format='%(refname)' refs/exps | grep "/$apply\$")
lock_md5() {  # the hash dvc.lock (on stdin) records for models/gcpo
  "$PYTHON" -c 'import sys, yaml
outs = yaml.safe_load(sys.stdin)["stages"]["train_gcpo@gcpo"]["outs"]
print(next(o["md5"] for o in outs if o["path"] == "models/gcpo"))'
}
want=$(git show "$ref:dvc.lock" | lock_md5)
have=$(lock_md5 <dvc.lock)
if [[ "$want" != "$have" ]]; then echo "error: models/gcpo is $have, experiment $apply recorded $want" >&2; exit 1; fi

say "summary"
cat "$WORK/table.md"
echo
echo "cells: machine A ${cells[*]:0:${#cells[@]}/2}; machine B ${cells[*]:${#cells[@]}/2}"
echo "the analyst sees all ${#cells[@]} with metrics ($WORK/table.md)"
echo "dvc exp apply $apply restored models/gcpo ($have, as recorded), e.g. $model ($(wc -c <"$model") bytes)"
echo "work dir: $WORK ($((SECONDS - T0)) s)"
