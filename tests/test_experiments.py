"""Many experiments with DVC (gcpo.experiments): the grid's options, the queue, the table, sharing.

The fast tests check the ``--set`` parsing and validation, the queue-status parsing and polling
(on a fake ``dvc``), and the table rendered from a recorded ``dvc exp show --json``. The slow ones
run DVC on the real pipeline in a throw-away repo: a queued grid (two cells and one that fails),
and ``scripts/experiments_across_machines.sh`` (two clones push their cells, a third pulls them).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcpo.experiments import (
    Axis,
    ExperimentError,
    QueueTask,
    _check_remotes,
    abbreviations,
    cell_names,
    changed_params,
    check_keys,
    collect_rows,
    experiment_records,
    git_curves,
    grid_cells,
    main,
    merge_records,
    metric_value,
    param_value,
    parse_queue_status,
    parse_set,
    parse_sets,
    queue_command,
    read_curve,
    read_records,
    render_table,
    split_values,
    wait_for_queue,
)
from gcpo.repo import PROJECT, make_pipeline_repo, override, run_in, stages_ran, tiny_params

KAPPA = "train_gcpo.curriculum.kappa"
N = "train_gcpo.curriculum.n_eval_goals"
NMR = "metrics/evaluate/gcpo.json:success_rate_nmr"

SMALLER = {
    # the mixture is fitted from the first successes, so kappa changes the policy on this budget
    "train_gcpo": {"curriculum": {"min_goals": 1, "n_components": 1}},
}
"""over gcpo.repo.TINY, for these tests: the stages before train_gcpo are the session's tiny
pipeline's (tests/conftest.py), whose run-cache gives them to the base runs below"""


# ---------------------------------------------------------------------------- --set options
def test_set_splits_values_at_top_level_commas():
    assert parse_set(f"{KAPPA}=0.3,0.6,0.9") == Axis(KAPPA, ("0.3", "0.6", "0.9"))
    assert parse_set("collect_demos.grid.v=[150,250,50], [100,300,20]").values == ("[150,250,50]", "[100,300,20]")
    assert parse_set("other.yaml:a.b=x").file == "other.yaml" and parse_set("other.yaml:a.b=x").dotted == "a.b"
    assert parse_set(f"{KAPPA}=0.3").file == "params.yaml"
    assert split_values("'a,b',c") == ["'a,b'", "c"] and split_values("{a: 1, b: 2}") == ["{a: 1, b: 2}"]


@pytest.mark.parametrize(
    "option, says",
    [
        ("kappa", "is not key=v1,v2,... (no '=')"),
        (f"{KAPPA}=", "has an empty value"),
        (f"{KAPPA}=0.3,,0.9", "has an empty value"),
        ("x y=1", "'x y' is not a params key"),
        ("+new.key=1", "is not a params key"),
        (f"{KAPPA}=[1,2", "unclosed '['"),
        (f"{KAPPA}=1]", "unbalanced ']'"),
        (f"{KAPPA}=choice(0.3,0.9)", "write the values out"),
        (f"{KAPPA}=0.3,0.3", "repeats the value 0.3"),
    ],
)
def test_bad_set_is_one_line_naming_it(option, says):
    with pytest.raises(ExperimentError) as e:
        parse_set(option)
    assert e.value.status == 2 and says in str(e.value) and "\n" not in str(e.value)
    assert repr(option) in str(e.value) or option.partition("=")[0] in str(e.value)


def test_a_key_given_twice_or_no_set_is_refused():
    with pytest.raises(ExperimentError, match="given twice"):
        parse_sets([f"{KAPPA}=0.3", f"{KAPPA}=0.9"])
    with pytest.raises(ExperimentError, match="given twice"):
        parse_sets([f"{KAPPA}=0.3", f"params.yaml:{KAPPA}=0.9"])
    with pytest.raises(ExperimentError, match="at least one --set"):
        parse_sets([])


def test_keys_are_checked_against_the_params_dvc_tracks():
    known = {"params.yaml": [KAPPA, N, "seeds", "collect_demos.grid.v"]}
    check_keys(parse_sets([f"{KAPPA}=0.3", "collect_demos.grid=[1]", "seeds=[0]"]), known)  # a leaf, a section
    check_keys([parse_set("other.yaml:anything=1")], known)  # a file DVC does not track: -S adds the key
    with pytest.raises(ExperimentError) as e:
        check_keys([parse_set("train_gcpo.curriculum.kapa=0.3")], known)
    assert str(e.value) == ("--set train_gcpo.curriculum.kapa: params.yaml has no key train_gcpo.curriculum.kapa "
                            f"(did you mean {KAPPA}?)")  # fmt: skip
    with pytest.raises(ExperimentError, match=f"did you mean {KAPPA}"):
        check_keys([parse_set("curriculum.kappa=0.3")], known)


def test_grid_is_the_cross_product_with_readable_names():
    cells = grid_cells(parse_sets([f"{N}=32,96,320", f"{KAPPA}=0.9,0.99,0.995"]))
    assert len(cells) == 9 and cells[0] == ((N, "32"), (KAPPA, "0.9")) and cells[1] == ((N, "32"), (KAPPA, "0.99"))
    names = cell_names("t3", cells)
    assert names[0] == "t3-n32-k0.9" and names[-1] == "t3-n320-k0.995" and len(set(names)) == 9
    assert queue_command(cells[0], names[0], ["evaluate@gcpo"]) == [
        "exp", "run", "--queue", "-S", f"{N}=32", "-S", f"{KAPPA}=0.9", "-n", "t3-n32-k0.9",
        "evaluate@gcpo"]  # fmt: skip
    assert queue_command(cells[0], None, []) == ["exp", "run", "--queue", "-S", f"{N}=32", "-S", f"{KAPPA}=0.9"]
    # initials that clash: the last component; a value a ref name cannot hold: cleaned
    assert abbreviations(["a.kappa", "b.kl_coef"]) == {"a.kappa": "kappa", "b.kl_coef": "kl_coef"}
    assert abbreviations(["a.x", "b.x"]) == {"a.x": "a_x", "b.x": "b_x"}
    assert cell_names("g", [(("collect_demos.grid.v", "[150, 250, 50]"),)]) == ["g-v150_250_50"]
    with pytest.raises(ExperimentError, match="is not a name"):
        cell_names("bad name", cells)
    with pytest.raises(ExperimentError, match="would both be named g-vab"):
        cell_names("g", [(("v", "[a b]"),), (("v", "'ab'"),)])


def test_cli_dry_run_prints_the_table3_commands_and_bad_options_exit_2(capsys):
    assert main(["grid", "--set", f"{N}=32,96,320", "--set", f"{KAPPA}=0.9,0.99,0.995", "--name-prefix", "t3",
                 "--dry-run", "evaluate@gcpo"]) == 0  # fmt: skip
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 9
    assert out[0] == f"dvc exp run --queue -S {N}=32 -S {KAPPA}=0.9 -n t3-n32-k0.9 evaluate@gcpo"
    assert out[-1] == f"dvc exp run --queue -S {N}=320 -S {KAPPA}=0.995 -n t3-n320-k0.995 evaluate@gcpo"
    assert main(["grid", "--set", "kappa"]) == 2
    assert capsys.readouterr().err == "error: --set 'kappa' is not key=v1,v2,... (no '=')\n"
    assert main(["grid", "--set", f"{KAPPA}=0.3", "-j", "2"]) == 2
    assert "give --start too" in capsys.readouterr().err


# ---------------------------------------------------------------------------- the queue
STATUS = """\
Task     Name         Created    Status
98ddb72  t3-n32-k0.3  05:26 PM   Success
d71ac35  t3-n32-k0.6  05:26 PM   Running
31cdf76               05:27 PM   Queued
085e64b  old-one      Dec 14, 2026  Failed

Worker status: 1 active, 1 idle
"""  # the layout of dvc queue status (its table, a blank line, the worker line)


def test_queue_status_is_parsed_by_its_columns():
    tasks, workers = parse_queue_status(STATUS)
    assert [t.status for t in tasks] == ["Success", "Running", "Queued", "Failed"]
    assert tasks[2] == QueueTask("31cdf76", "", "Queued") and tasks[3].name == "old-one"
    assert workers == (1, 1)
    assert parse_queue_status("No experiment tasks in the queue.\n\nWorker status: 0 active, 0 idle\n") == ([], (0, 0))


class FakeDvc:
    """What wait_for_queue and report_failures use of gcpo.experiments.Dvc: canned queue statuses."""

    def __init__(self, repo: Path, statuses: list[str], logs: dict[str, str] | None = None) -> None:
        self.repo = repo
        self.statuses = statuses
        self.logs = logs or {}
        self.starts: list[int] = []

    def queue_status(self) -> tuple[list[QueueTask], tuple[int, int] | None]:
        text = self.statuses.pop(0) if len(self.statuses) > 1 else self.statuses[0]
        return parse_queue_status(text)

    def start_queue(self, jobs: int) -> None:
        self.starts.append(jobs)

    def run(self, args: list[str], *, check: bool = True, **_: Any) -> subprocess.CompletedProcess[str]:
        if args[:2] == ["queue", "logs"] and args[2] in self.logs:
            return subprocess.CompletedProcess(args, 0, self.logs[args[2]], "")
        return subprocess.CompletedProcess(args, 255, "", f"ERROR: No output logs found for experiment '{args[2]}'")


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.t += s


def _status(rows: list[tuple[str, str]], workers: tuple[int, int]) -> str:
    lines = ["Task     Name    Created    Status"]
    lines += [f"abc{i:04d}  {n:<6}  05:26 PM   {s}" for i, (n, s) in enumerate(rows)]
    return "\n".join(lines) + f"\n\nWorker status: {workers[0]} active, {workers[1]} idle\n"


def _wait(dvc: FakeDvc, idents: list[str], **kw: Any) -> dict[str, str]:
    clock = Clock()
    return wait_for_queue(dvc, idents, jobs=2, poll=5.0, log=open(os.devnull, "w"), sleep=clock.sleep, clock=clock,
                          **kw)  # fmt: skip


def test_wait_polls_until_its_experiments_finish(tmp_path):
    dvc = FakeDvc(tmp_path, [
        _status([("a", "Queued"), ("b", "Queued")], (0, 0)),
        _status([("a", "Running"), ("b", "Running")], (2, 0)),
        _status([("a", "Success"), ("b", "Running"), ("zz", "Running")], (1, 1)),  # zz: not ours
        _status([("a", "Success"), ("b", "Failed"), ("zz", "Running")], (1, 1)),
    ])  # fmt: skip
    assert _wait(dvc, ["a", "b"]) == {"a": "Success", "b": "Failed"}
    assert dvc.starts == []


def test_wait_restarts_workers_that_exited_with_experiments_queued(tmp_path):
    stuck = _status([("a", "Success"), ("b", "Queued")], (0, 0))
    dvc = FakeDvc(tmp_path, [stuck] * 8 + [_status([("a", "Success"), ("b", "Success")], (0, 1))])
    assert _wait(dvc, ["a", "b"], stale=30.0) == {"a": "Success", "b": "Success"}
    assert dvc.starts == [2]  # once, after 30 s with no worker


def test_wait_says_when_dvc_lost_a_running_experiment(tmp_path):
    dvc = FakeDvc(tmp_path, [_status([("a", "Success"), ("b", "Running")], (0, 0))])
    with pytest.raises(ExperimentError) as e:
        _wait(dvc, ["a", "b"], stale=30.0)
    msg = str(e.value)
    assert msg.startswith("b: 'Running' in dvc queue status, but no queue worker has been alive for 30 s")
    assert "dvc queue kill b" in msg and "\n" not in msg


def test_wait_gives_up_after_its_timeout(tmp_path):
    dvc = FakeDvc(tmp_path, [_status([("a", "Running")], (1, 0))])
    with pytest.raises(ExperimentError, match=r"still queued or running after 60 s: a"):
        _wait(dvc, ["a"], timeout=60.0)


def test_queueing_waits_for_idle_workers_to_exit(tmp_path, capsys):
    from gcpo.experiments import wait_for_workers_to_exit

    idle = _status([("a", "Success")], (0, 1))
    clock = Clock()
    dvc = FakeDvc(tmp_path, [idle, idle, _status([("a", "Success")], (0, 0))])
    tasks = wait_for_workers_to_exit(dvc, sleep=clock.sleep, clock=clock)
    assert [t.name for t in tasks] == ["a"] and clock.t == 4.0
    assert "waiting for the queue's idle workers to exit" in capsys.readouterr().err
    busy = FakeDvc(tmp_path, [_status([("a", "Running")], (1, 0))])  # busy workers: queue now
    assert wait_for_workers_to_exit(busy, sleep=clock.sleep, clock=clock)[0].status == "Running"


def test_failed_experiments_are_one_line_with_their_log_tail(tmp_path, capsys):
    from gcpo.experiments import report_failures

    log = ("Running stage 'train_gcpo@gcpo':\nerror: train_gcpo.curriculum.kappa = 1.5 is out of range; allowed: "
           "> 0.0 and <= 1.0\nERROR: failed to reproduce 'train_gcpo@gcpo': failed to run: python ..., "
           "exited with 2\n")  # fmt: skip
    dvc = FakeDvc(tmp_path, [""], logs={"g-k1.5": log})
    report_failures(dvc, {"g-k0.3": "Success"})  # nothing failed: nothing said
    with pytest.raises(ExperimentError) as e:
        report_failures(dvc, {"g-k0.3": "Success", "g-k1.5": "Failed", "g-k2": "Failed"})
    assert str(e.value) == ("2 of 3 experiments failed: g-k1.5, g-k2 (g-k1.5: its log ends: "
                            "train_gcpo.curriculum.kappa = 1.5 is out of range; allowed: > 0.0 and <= 1.0; "
                            "dvc queue logs g-k1.5 for the whole log)")  # fmt: skip
    assert "--- dvc queue logs g-k1.5 (tail)" in capsys.readouterr().err


# ---------------------------------------------------------------------------- the table
_BC_MISSING = {"error": {"type": "FileNotFoundError", "msg": "[Errno 2] No such file or directory: "
                         "'metrics/evaluate/bc.json'"}}  # fmt: skip


def _data(rev: str, ts: str | None, kappa: float, min_goals: int, nmr: float | None) -> dict[str, Any]:
    curriculum = {"n_eval_goals": 8, "kappa": kappa, "min_goals": min_goals}
    metrics = {} if nmr is None else {
        "metrics/evaluate/gcpo.json": {"data": {"success_rate_nmr": nmr, "success_rate_nmr_std": 0.0}},
        "metrics/evaluate/bc.json": _BC_MISSING}  # fmt: skip
    return {"rev": rev, "timestamp": ts, "params": {"params.yaml": {"data": {"seeds": [0], "train_gcpo": {
        "curriculum": curriculum}}}}, "metrics": metrics}  # fmt: skip


def _exp(name: str, state: str, task: str, rc: int | None, rev: str, ts: str, kappa: float, min_goals: int,
         nmr: float | None, error: dict | None = None) -> dict[str, Any]:  # fmt: skip
    log = None if state == "queued" else "<repo>/.dvc/tmp/exps/run/<rev>/<rev>.out"
    executor = {"state": state, "name": None if state == "failed" else "dvc-task",
                "local": {"root": None, "log": log, "pid": None if rc is None else 300, "returncode": rc,
                          "task_id": task}}  # fmt: skip
    return {"executor": executor, "name": name, "revs": [
        {"rev": rev, "name": name, "error": error, "data": _data(rev, ts, kappa, min_goals, nmr), "experiments": None}]}


BASE = "54b96cd4068eabf1d84ef6c6b5e4b6fa7fcebd13"
SHOWN = [
    {"rev": "workspace", "name": None, "error": None, "data": _data("workspace", None, 0.9, 10, 0.0),
     "experiments": None},
    {"rev": BASE, "name": "master", "error": None, "data": _data(BASE, "2026-12-15T17:26:29", 0.9, 10, 0.0),
     "experiments": [
         _exp("m1-k0.9", "success", "a8d96d5b4973da5fc587190d801d40c007d665cb", 0,
              "ed5b7442fedb88e4d1c19501a26fffcb726a453f", "2026-12-15T17:28:47", 0.9, 1, 0.25),
         _exp("m1-k0.3", "success", "377a54efea31b6b521c1f962dc1feaca0ef84f68", 0,
              "674b3e9c187192f529f0911dc4fbb0189f77f2d9", "2026-12-15T17:28:47", 0.3, 1, 0.0),
         _exp("later-k0.7", "queued", "fce725c5f448f874894ce3d6888551057dc9f229", None,
              "fce725c5f448f874894ce3d6888551057dc9f229", "2026-12-15T17:37:04", 0.7, 10, None),
         # a failed experiment: DVC reports its baseline's metric files for it
         _exp("bad-m0-k0.5", "failed", "6e8bb4a47f9e5f814e8d24e3db46223a85a308cf", 255,
              "6e8bb4a47f9e5f814e8d24e3db46223a85a308cf", "2026-12-15T17:36:31", 0.5, 0, 0.0,
              error={"msg": "Experiment run failed", "type": ""}),
     ]},
]  # fmt: skip
"""a recorded ``dvc exp show --json`` (DVC 3.67.1, a tiny pipeline repo: two finished experiments,
one queued, one whose stage rejected min_goals = 0), trimmed to the keys the table reads"""


def test_rows_of_a_recorded_exp_show():
    rows = collect_rows(SHOWN)
    assert [(r.name, r.kind, r.state) for r in rows] == [
        ("master", "baseline", "done"), ("m1-k0.9", "experiment", "done"), ("m1-k0.3", "experiment", "done"),
        ("later-k0.7", "experiment", "queued"), ("bad-m0-k0.5", "experiment", "failed")]  # fmt: skip
    assert param_value(rows[2], KAPPA) == 0.3 and metric_value(rows[1], NMR) == 0.25
    assert changed_params(rows) == [KAPPA, "train_gcpo.curriculum.min_goals"]
    assert [r.name for r in collect_rows(SHOWN, baseline=False)][0] == "m1-k0.9"


def test_table_renders_metrics_failed_queued_and_not_run():
    text = render_table(collect_rows(SHOWN), [KAPPA, "train_gcpo.curriculum.min_goals"],
                        [NMR, "metrics/evaluate/bc.json:success_rate_nmr"], std=True)  # fmt: skip
    assert text.splitlines() == [
        "| experiment | kappa | min_goals | metrics/evaluate/gcpo.json:success_rate_nmr "
        "| metrics/evaluate/bc.json:success_rate_nmr | state |",
        "|---|---|---|---|---|---|",
        "| master (baseline) | 0.9 | 10 | 0 ± 0 | not run | done |",
        "| m1-k0.3 | 0.3 | 1 | 0 ± 0 | not run | done |",
        "| bad-m0-k0.5 | 0.5 | 0 | failed | failed | failed |",
        "| later-k0.7 | 0.7 | 10 | queued | queued | queued |",
        "| m1-k0.9 | 0.9 | 1 | 0.25 ± 0 | not run | done |",
    ]  # fmt: skip
    only = render_table(collect_rows(SHOWN), [KAPPA], [NMR], name_prefix="m1-").splitlines()
    assert only[0] == "| experiment | kappa | success_rate_nmr | state |" and len(only) == 5
    assert "| — |" in render_table(collect_rows(SHOWN), ["no.such.key"], [])
    with pytest.raises(ExperimentError, match="is not FILE:KEY"):
        render_table(collect_rows(SHOWN), [], ["success_rate_nmr"])


def test_table_cli_reads_a_saved_exp_show_and_writes_the_markdown(tmp_path, capsys):
    saved = tmp_path / "shown.json"
    saved.write_text(json.dumps(SHOWN))
    out = tmp_path / "reports" / "table3.md"
    assert main(["table", "--json", str(saved), "--metric", NMR, "--no-baseline", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed == out.read_text()
    # the params that differ, then the metric
    assert printed.splitlines()[0] == "| experiment | kappa | min_goals | success_rate_nmr | state |"
    assert main(["table", "--json", str(tmp_path / "missing.json")]) == 2


# ---------------------------------------------------------------------------- collect
def test_records_keep_params_changes_and_metrics_of_finished_experiments_only():
    recs = {r["name"]: r for r in experiment_records(SHOWN)}
    assert sorted(recs) == ["bad-m0-k0.5", "later-k0.7", "m1-k0.3", "m1-k0.9"]
    done = recs["m1-k0.3"]
    assert done["state"] == "done" and done["baseline"] == BASE
    assert done["changed"] == {KAPPA: 0.3, "train_gcpo.curriculum.min_goals": 1}
    assert done["params"][KAPPA] == 0.3 and done["params"]["seeds"] == [0]
    # the metrics files kept are those that read; a file DVC could not read is left out
    assert done["metrics"] == {"metrics/evaluate/gcpo.json": {"success_rate_nmr": 0.0, "success_rate_nmr_std": 0.0}}
    assert recs["m1-k0.9"]["changed"] == {"train_gcpo.curriculum.min_goals": 1}
    # a failed experiment's metrics are its baseline's (DVC): none are kept, nor a queued one's
    assert recs["bad-m0-k0.5"]["metrics"] == {} and recs["later-k0.7"]["metrics"] == {}
    assert [r["name"] for r in experiment_records(SHOWN, name_prefix="m1-")] == ["m1-k0.9", "m1-k0.3"]


CURVE_CSV = ("seed,timesteps,eval_success_rate,eval_success_rate_mr,behaviour_goal_difficulty\n"
             "0,0,0.25,0.375,0.0338931\n0,102400,0.5,0.5,0.0243\n1,0,0.125,0.25,0.0339\n")


def test_a_training_curve_keeps_its_seeds_steps_success_and_difficulty():
    assert read_curve(CURVE_CSV) == {"seed": [0, 0, 1], "timesteps": [0, 102400, 0], "success": [0.25, 0.5, 0.125],
                                     "difficulty": [0.033893, 0.0243, 0.0339]}  # fmt: skip
    assert read_curve("seed,timesteps\n0,0\n") is None  # a column missing
    assert read_curve(CURVE_CSV.replace("0.0243", "x")) is None


def test_records_take_the_training_curves_of_the_experiments_commits(tmp_path):
    repo = tmp_path / "repo"
    f = repo / "plots" / "train_gcpo" / "gcpo" / "curve.csv"
    f.parent.mkdir(parents=True)
    f.write_text(CURVE_CSV)
    git = ["git", "-C", str(repo)]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "exp"], check=True)
    rev = subprocess.run([*git, "rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()
    f.write_text("changed after the commit\n")  # the commit's file is read, not the work tree's
    assert git_curves(repo, rev) == {"gcpo": read_curve(CURVE_CSV)}  # the variant the commit lacks is left out
    assert git_curves(repo, "0" * 40) == {} and git_curves(tmp_path / "none", rev) == {}
    asked = []
    recs = {r["name"]: r for r in experiment_records(SHOWN, curves=lambda r: asked.append(r) or {"gcpo": {"r": r}})}
    done = [n for n, r in recs.items() if r["state"] == "done"]
    assert sorted(n for n, r in recs.items() if "curves" in r) == sorted(done)  # none of a failed or queued one
    assert recs["m1-k0.3"]["curves"] == {"gcpo": {"r": recs["m1-k0.3"]["rev"]}} and len(asked) == len(done)
    assert all("curves" not in r for r in experiment_records(SHOWN))


def test_merge_keeps_finished_experiments_and_replaces_them_by_name():
    old = [{"name": "a", "state": "done", "v": 1}, {"name": "b", "state": "done", "v": 1}]
    new = [{"name": "b", "state": "failed", "v": 2}, {"name": "c", "state": "done", "v": 2},
           {"name": "a", "state": "done", "v": 3}, {"name": "d", "state": "queued", "v": 2}]  # fmt: skip
    assert [(r["name"], r["v"]) for r in merge_records(old, new)] == [("a", 3), ("b", 1), ("c", 2)]


def test_collect_cli_adds_to_the_experiments_file_and_refuses_a_bad_one(tmp_path, capsys):
    saved = tmp_path / "shown.json"
    saved.write_text(json.dumps(SHOWN))
    out = tmp_path / "reports" / "experiments.json"
    out.parent.mkdir()
    out.write_text(json.dumps({"experiments": [{"name": "elsewhere", "state": "done", "params": {},
                                                "changed": {}, "metrics": {}}]}))  # fmt: skip
    assert main(["collect", "--json", str(saved), "--name-prefix", "m1-", "--out", str(out),
                 "--curves-from", str(tmp_path)]) == 0  # no git repository there: no curves  # fmt: skip
    assert capsys.readouterr().out.strip() == f"{out}: 3 experiments (2 read: 2 done; training curves of 0)"
    assert [r["name"] for r in read_records(out)] == ["elsewhere", "m1-k0.3", "m1-k0.9"]
    out.write_text("[1, 2]")
    assert main(["collect", "--json", str(saved), "--out", str(out)]) == 2
    assert "not an experiments file" in capsys.readouterr().err
    assert out.read_text() == "[1, 2]"  # left as it was


def test_sharing_needs_a_dvc_remote_and_a_git_remote(tmp_path):
    class Remotes(FakeDvc):
        def __init__(self, dvc_remotes: str, default: str, git_remotes: str) -> None:
            super().__init__(tmp_path, [""])
            self.out = {("remote", "list"): dvc_remotes, ("remote", "default"): default, ("remote",): git_remotes}

        def run(self, args: list[str], *, check: bool = True, **_: Any) -> subprocess.CompletedProcess[str]:
            text = self.out[tuple(args)]
            return subprocess.CompletedProcess(args, 0 if text else 1, text, "")

    ok = Remotes("shared\t/srv/dvc\n", "shared\n", "origin\n")
    assert _check_remotes(ok, "origin", None) == "shared"
    assert _check_remotes(ok, str(tmp_path), "shared") == "shared"  # a path is a git remote too
    with pytest.raises(ExperimentError, match="no default DVC remote: the experiments' refs would travel without"):
        _check_remotes(Remotes("", "", "origin\n"), "origin", None)
    with pytest.raises(ExperimentError, match="--dvc-remote other: no such DVC remote"):
        _check_remotes(ok, "origin", "other")
    with pytest.raises(ExperimentError, match="'upstream' is neither a git remote of this repository"):
        _check_remotes(ok, "upstream", None)


# ---------------------------------------------------------------------------- with DVC
def _params() -> dict[str, Any]:
    return override(tiny_params(yaml.safe_load((PROJECT / "params.yaml").read_text())), SMALLER)


def _exps(args: list[str], cwd: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "gcpo.experiments", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=900)  # fmt: skip


def _cache(tiny_pipeline) -> str:
    """The session's tiny pipeline's DVC cache: its run-cache holds every stage of that pipeline, so
    a base run below restores the stages whose params and code it shares (collect_demos to
    warmup_value) instead of running them, and the first base run's train_gcpo@gcpo and
    evaluate@gcpo serve the second. The cells of a grid are new params: they run."""
    return str(tiny_pipeline.dir / ".dvc" / "cache")


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_pipeline")  # after the tiny pipeline, on its worker (tests/conftest.py)
def test_grid_queues_runs_and_tabulates_its_cells(tmp_path, tiny_pipeline):
    d = tmp_path / "repo"
    env = make_pipeline_repo(d, _params())
    run_in(["dvc", "cache", "dir", "--local", _cache(tiny_pipeline)], d, env)
    run_in(["dvc", "repro", "evaluate@gcpo"], d, env, timeout=900)  # the main chain, once
    run_in(["git", "add", "-A"], d, env)
    run_in(["git", "commit", "-qm", "base run"], d, env)

    # a cell, and one whose stage rejects its kappa (first: it fails while g-k0.3 runs): the grid
    # runs both and names the failure
    p = _exps(["grid", "--set", f"{KAPPA}=1.5,0.3", "--name-prefix", "g", "--start", "-j", "2", "--poll", "3",
               "--timeout", "600", "evaluate@gcpo"], d, env)  # fmt: skip
    assert p.returncode == 1, p.stdout + p.stderr
    last = p.stderr.strip().splitlines()[-1]
    assert last == ("error: 1 of 2 experiments failed: g-k1.5 (g-k1.5: its log ends: train_gcpo.curriculum.kappa "
                    "= 1.5 is out of range; allowed: > 0.0 and <= 1.0; dvc queue logs g-k1.5 for the whole log)"), \
        p.stderr
    assert "queued g-k0.3: train_gcpo.curriculum.kappa=0.3" in p.stdout

    shown = json.loads(run_in(["dvc", "exp", "show", "--json"], d, env))
    rows = {r.name: r for r in collect_rows(shown)}
    base = rows.pop(next(n for n, r in rows.items() if r.kind == "baseline"))
    assert {n: r.state for n, r in rows.items()} == {"g-k0.3": "done", "g-k1.5": "failed"}
    assert param_value(base, KAPPA) == 0.9
    assert param_value(rows["g-k0.3"], KAPPA) == 0.3  # the params it ran with
    assert 0.0 <= metric_value(rows["g-k0.3"], NMR) <= 1.0
    # its own run: only the stages kappa feeds re-ran (the rest came from the cache), on its own model
    ran = stages_ran(run_in(["dvc", "queue", "logs", "g-k0.3"], d, env))
    assert ran == {"train_gcpo@gcpo", "evaluate@gcpo"}, ran
    # and the cell trained its own policy: two models (the baseline's, and the cell's)
    entry = next(e for e in shown if e.get("rev") != "workspace")
    hashes = {x["name"]: x["revs"][0]["data"]["outs"]["models/gcpo"]["hash"] for x in entry["experiments"]
              if x["name"] == "g-k0.3"}  # fmt: skip
    assert len({entry["data"]["outs"]["models/gcpo"]["hash"], *hashes.values()}) == 2, hashes

    out = d.parent / "table.md"
    p = _exps(["table", "--param", KAPPA, "--metric", NMR, "--name-prefix", "g-", "--out", str(out)], d, env)
    assert p.returncode == 0, p.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "| experiment | kappa | success_rate_nmr | state |"
    assert [ln.split(" | ")[0] for ln in lines[2:]] == ["| master (baseline)", "| g-k0.3", "| g-k1.5"]
    assert lines[-1] == "| g-k1.5 | 1.5 | failed | failed |"
    assert lines[3].endswith("| done |") and float(lines[3].split(" | ")[2]) >= 0.0

    # collect keeps the cell's training curve, read from its experiment commit: its own, not the baseline's
    kept = d.parent / "experiments.json"
    p = _exps(["collect", "--name-prefix", "g-", "--out", str(kept)], d, env)
    assert p.returncode == 0 and p.stdout.strip().endswith("(2 read: 1 done, 1 failed; training curves of 1)"), p.stdout
    (rec,) = read_records(kept)
    ours = read_curve((d / "plots" / "train_gcpo" / "gcpo" / "curve.csv").read_text())
    assert rec["name"] == "g-k0.3" and set(rec["curves"]["gcpo"]["seed"]) == {0}
    assert rec["curves"]["gcpo"] != ours and len(rec["curves"]["gcpo"]["timesteps"]) == len(ours["timesteps"])


@pytest.mark.slow
@pytest.mark.xdist_group("tiny_pipeline")
def test_experiments_across_machines_script(tmp_path, tiny_pipeline):
    work = tmp_path / "work"
    env = dict(os.environ, PYTHON=sys.executable, BASE_TARGETS="evaluate@gcpo", KAPPAS="0.3",
               BASE_CACHE=_cache(tiny_pipeline), GCPO_TINY_EXTRA="{}")  # the script's own params are SMALLER's
    p = subprocess.run(["bash", str(PROJECT / "scripts" / "experiments_across_machines.sh"), str(work)], env=env,
                       capture_output=True, text=True, timeout=900)  # fmt: skip
    assert p.returncode == 0, (p.stdout + p.stderr)[-4000:]
    # the analyst sees both machines' cells with metrics
    table = (work / "table.md").read_text().splitlines()
    cells = {ln.split(" | ")[0][2:]: ln for ln in table[2:]}
    assert set(cells) == {"main (baseline)", "t3-n8-k0.3", "t3-n12-k0.3"}, table
    for name in ("t3-n8-k0.3", "t3-n12-k0.3"):
        assert cells[name].endswith("| done |") and "not run" not in cells[name], cells[name]
        assert 0.0 <= float(cells[name].split(" | ")[3]) <= 1.0
    # each machine has its own cache: A never saw B's model, the analyst has it from the DVC remote
    lock = yaml.safe_load((work / "analyst" / "dvc.lock").read_text())["stages"]
    md5 = next(o["md5"] for o in lock["train_gcpo@gcpo"]["outs"] if o["path"] == "models/gcpo")  # B's t3-n12-k0.3
    assert md5.endswith(".dir") and f"restored models/gcpo ({md5}, as recorded)" in p.stdout
    obj = Path("files", "md5", md5[:2], md5[2:])  # the directory's listing in a DVC cache (and remote)
    assert (work / "analyst" / ".dvc" / "cache" / obj).is_file() and (work / "dvc-remote" / obj).is_file()
    assert not (work / "machine-a" / ".dvc" / "cache" / obj).exists()
    assert (work / "analyst" / "models" / "gcpo" / "seed_0" / "final_policy.pt").stat().st_size > 0
    applied = yaml.safe_load((work / "analyst" / "params.yaml").read_text())["train_gcpo"]["curriculum"]
    assert applied["n_eval_goals"] == 12 and applied["kappa"] == 0.3
    assert "dvc exp apply t3-n12-k0.3 restored models/gcpo" in p.stdout
