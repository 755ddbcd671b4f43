"""Re-record ``dvc.lock``'s code deps after a change that writes the same outputs, without re-running.

A change to a module in a stage's import closure (a log message, a temp-file clean-up, a faster
code path that computes the same bits) makes every stage that imports it stale, and re-running the
default pipeline to re-record the lock takes about an hour on 2 cores. When the change cannot
move an output, this script proves it on the tiny pipeline and then records the new code hashes:

1. the proof (``--against REV``): the tiny params (:func:`gcpo.repo.tiny_params` of this
   checkout's ``params.yaml``) run with ``dvc repro`` in a throw-away repo made from ``REV`` (a git
   worktree) and in one made from this checkout; every output must have the same hash, and every
   metrics file the same content once its timings (:data:`TIMING_KEYS`) are left out. A
   difference stops the script with the list of outputs that differ, and ``dvc.lock`` is not
   touched;
2. the re-record: every stage's deps are hashed anew and written to ``dvc.lock``; an output this
   checkout does not hold keeps the hash the lock has for it (DVC's ``commit --force`` with
   missing outputs allowed, without the run-cache entry, which needs the outputs), and params and
   outputs are checked unchanged afterwards.

    python scripts/relock_code_deps.py --against HEAD~1 [--work DIR]   # prove, then re-record
    python scripts/relock_code_deps.py --no-proof                        # re-record only

Commit the code change first (``REV`` is what it is compared with), then the new ``dvc.lock``.
Stages whose outputs are made *by* the changed code from other outputs, the ``report``, still
need running (``dvc repro -s -f report`` in a clone with the upstream outputs): their outputs
here are those of the old code. Exit status 0 when the lock was re-recorded, 1 when the proof
failed or a ``dvc`` or ``git`` command did, 2 for a bad option.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from itertools import groupby
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TIMING_KEYS = frozenset({"time_s", "train_time_s", "wall_s", "collect_wall_s", "mirror_wall_s", "steps_per_s"})
"""the metrics keys that hold wall-clock figures (and their ``_std`` over seeds)"""


def strip_timings(x: Any) -> Any:
    """``x`` (parsed JSON) without the :data:`TIMING_KEYS` entries (or their ``_std``), at any depth."""
    if isinstance(x, dict):
        return {k: strip_timings(v) for k, v in x.items() if k not in TIMING_KEYS and k.removesuffix("_std") not in TIMING_KEYS}
    if isinstance(x, list):
        return [strip_timings(v) for v in x]
    return x


def outs(repo: Path) -> dict[str, str | None]:
    """Every output of ``repo``'s ``dvc.lock``: path -> recorded hash."""
    import yaml

    lock = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    return {o["path"]: o.get("md5") for e in lock.values() for o in e.get("outs", [])}


def differences(a: Path, b: Path) -> list[str]:
    """The outputs of two pipeline repos that differ: a hash, or a metrics file's timing-free content."""
    oa, ob = outs(a), outs(b)
    diff = []
    for path in sorted(set(oa) | set(ob)):
        if oa.get(path) == ob.get(path):
            continue
        fa, fb = a / path, b / path
        if path.startswith("metrics/") and path.endswith(".json") and fa.is_file() and fb.is_file():
            if strip_timings(json.loads(fa.read_text())) == strip_timings(json.loads(fb.read_text())):
                continue
        diff.append(path)
    return diff


def prove(against: str, work: Path) -> list[str]:
    """Run the tiny pipeline at ``against`` and at this checkout; the outputs that differ."""
    from gcpo.config import read_params
    from gcpo.repo import make_pipeline_repo, run_in, tiny_params

    params = tiny_params(read_params(ROOT / "params.yaml"))
    tree = work / "against"
    subprocess.run(["git", "worktree", "add", "-q", "--detach", str(tree), against], cwd=ROOT, check=True)
    try:
        repos = {}
        for name, source in (("against", tree), ("checkout", ROOT)):
            dest = work / f"pipeline_{name}"
            env = make_pipeline_repo(dest, params, source=source)
            t0 = time.perf_counter()
            run_in(["dvc", "repro"], dest, env)
            print(f"{name}: tiny pipeline in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            repos[name] = dest
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, check=False)
    return differences(repos["against"], repos["checkout"])


def relock(repo: Path) -> None:
    """Hash every stage's deps anew into ``repo``'s ``dvc.lock``, keeping the recorded hashes of
    the outputs ``repo`` does not hold; raise if an output's or a params entry's record moved."""
    import yaml
    from dvc.repo import Repo

    before = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    dvc = Repo(str(repo))
    with dvc.lock:
        infos = list(dvc.stage.collect_granular(None))
        for dvcfile, group in groupby(infos, key=lambda i: i.stage.dvcfile):
            stages = [info.stage for info in group]
            for stage in stages:
                stage.save(allow_missing=True, run_cache=False)
            dvcfile.dump_stages(stages, update_pipeline=False)
    after = yaml.safe_load((repo / "dvc.lock").read_text())["stages"]
    for name, entry in before.items():
        for key in ("outs", "params", "cmd"):
            if entry.get(key) != after.get(name, {}).get(key):
                raise RuntimeError(f"dvc.lock: stage {name}'s {key} changed while re-recording its deps")
    moved = [(name, d["path"]) for name, entry in before.items() for d, e in zip(entry.get("deps", []), after[name]["deps"])
             if d.get("md5") != e.get("md5")]  # fmt: skip
    print(f"dvc.lock: {len(moved)} dep hashes re-recorded in {len({n for n, _ in moved})} stages", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--against", metavar="REV", help="the commit whose outputs this checkout's code must reproduce")
    g.add_argument("--no-proof", action="store_true", help="re-record without running the tiny pipelines")
    ap.add_argument("--work", type=Path, default=None, help="folder for the two tiny pipelines (default: a temporary one)")
    args = ap.parse_args(argv)
    try:
        if args.against:
            with tempfile.TemporaryDirectory(prefix="gcpo-relock-") as tmp:
                work = args.work or Path(tmp)
                work.mkdir(parents=True, exist_ok=True)
                diff = prove(args.against, work)
            if diff:
                print(f"error: the tiny pipeline at {args.against} and at this checkout differ in {', '.join(diff)}: "
                      "dvc.lock left as it is (re-run the stages instead)", file=sys.stderr)  # fmt: skip
                return 1
            print(f"the tiny pipeline at {args.against} and at this checkout write the same outputs", file=sys.stderr)
        relock(ROOT)
    except (subprocess.CalledProcessError, RuntimeError) as e:
        print(f"error: {e}".splitlines()[0], file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
