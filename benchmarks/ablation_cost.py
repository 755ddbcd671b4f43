"""What an ablation costs: a full ``dvc repro`` against the N/kappa re-run that follows it.

    python benchmarks/ablation_cost.py [--tiny] [--keep DIR]

Copies the project into a temporary git repo (``--keep DIR`` to choose it and leave it), runs
``dvc repro`` on ``params.yaml`` (``--tiny``: on the tiny override ``gcpo.repo.TINY``, a few
minutes), commits, then changes ``train_gcpo.curriculum.n_eval_goals``
and ``train_gcpo.curriculum.kappa`` (the paper's Table 3 axes) and runs ``dvc repro`` again.
Prints JSON and writes ``benchmarks/results/ablation_cost.json`` (``record.py``): the wall time of
each, their ratio, the stages each ran, and whether the re-run skipped every stage upstream of
``train_gcpo`` (it must).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import record
import yaml

from gcpo.repo import PROJECT, make_pipeline_repo, run_in, stages_ran, tiny_params

UPSTREAM = {"collect_demos", "refine_demos", "pretrain_bc", "warmup_value"}


def _timed_repro(d: Path, env: dict[str, str]) -> tuple[float, list[str]]:
    t = time.perf_counter()
    out = run_in(["dvc", "repro"], d, env)
    return time.perf_counter() - t, sorted(stages_ran(out))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tiny", action="store_true", help="use the tests' tiny params override")
    ap.add_argument("--keep", type=Path, default=None, help="build the repo here and keep it")
    record.add_arguments(ap)
    a = ap.parse_args(argv)

    d = a.keep or Path(tempfile.mkdtemp(prefix="gcpo-ablation-"))
    params = yaml.safe_load((PROJECT / "params.yaml").read_text())
    if a.tiny:
        params = tiny_params(params)
    env = make_pipeline_repo(d, params)

    full_s, full_stages = _timed_repro(d, env)
    # the first figure at once (stderr), so that a long run that is stopped later still leaves it
    print(json.dumps({"repo": str(d), "full_repro_s": round(full_s, 1), "full_stages": full_stages}),
          file=sys.stderr, flush=True)
    run_in(["git", "add", "-A"], d, env)
    run_in(["git", "commit", "-qm", "full run"], d, env)

    cur = params["train_gcpo"]["curriculum"]
    cur["n_eval_goals"] = int(cur["n_eval_goals"]) * 3
    cur["kappa"] = 0.99 if float(cur["kappa"]) != 0.99 else 0.9
    (d / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    re_s, re_stages = _timed_repro(d, env)

    result = {
        "profile": "tiny" if a.tiny else "params.yaml",
        "repo": str(d),
        "full_repro_s": round(full_s, 1),
        "ablation_rerun_s": round(re_s, 1),
        "rerun_over_full": round(re_s / full_s, 3),
        "ablation": {"train_gcpo.curriculum.n_eval_goals": cur["n_eval_goals"], "train_gcpo.curriculum.kappa": cur["kappa"]},
        "full_stages": full_stages,
        "rerun_stages": re_stages,
        "rerun_skipped_upstream": not (set(re_stages) & UPSTREAM),
    }
    record.save("ablation_cost", result, a)
    if a.keep is None:
        shutil.rmtree(d, ignore_errors=True)
    return 0 if result["rerun_skipped_upstream"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
