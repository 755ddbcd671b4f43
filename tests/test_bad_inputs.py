"""Every bad input stops a stage with one line (``error: ...`` on stderr, exit status 2), writes
nothing and damages nothing; a killed stage leaves nothing a later run would trust.

The params-file cases run through :func:`gcpo.config.read_params` / :func:`load_section` (what
every stage calls first), and a sample of them through every stage script in a subprocess; the
input-file cases through the stage scripts' ``main`` in this process.
"""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from gcpo.config import (
    CollectParams,
    ComputeParams,
    EnvParams,
    ParamsError,
    RefineParams,
    SACParams,
    TrainParams,
    WarmupParams,
    load_section,
    load_seeds,
    read_params,
)
from gcpo.files import staged_dir, sweep_stale
from gcpo.repo import tiny_params

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "params.yaml").read_text())
SECTION_CLASSES = {
    "env": EnvParams, "collect_demos": CollectParams, "refine_demos": RefineParams, "warmup_value": WarmupParams,
    "train_gcpo": TrainParams, "train_sac_her_mega": SACParams, "compute": ComputeParams,
}


def _with(path: str, value, base=None) -> dict:
    """``base`` (params.yaml) with the dotted key ``path`` set to ``value`` (``...`` deletes it)."""
    d = copy.deepcopy(BASE if base is None else base)
    *parents, last = path.split(".")
    node = d
    for k in parents:
        node = node[k]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return d


def _write(tmp_path: Path, data) -> Path:
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False) if not isinstance(data, str) else data)
    return p


# ----------------------------------------------------------------------- the params file itself
FILE_CASES = [
    ("not YAML", "env: [1, 2\n", "is not valid YAML at line"),
    ("tab-indented", "env:\n\tgoal_space: hard\n", "is not valid YAML"),
    ("a list", "- 1\n- 2\n", "must hold a mapping of sections"),
    ("a scalar", "42\n", "must hold a mapping of sections"),
    ("duplicate key", "seeds: [0]\nseeds: [1]\n", "key 'seeds' is given twice (line 2)"),
    ("nested duplicate", "env:\n  delta: 0.1\n  delta: 0.2\n", "key 'delta' is given twice (line 3)"),
    ("unknown section", "sedes: [0, 1]\n", "sedes in"),
    ("misspelt section", "train_gcop: {}\n", "train_gcop in"),
]


@pytest.mark.parametrize("name, text, message", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_params_file_is_one_line(tmp_path, name, text, message):
    p = _write(tmp_path, text)
    with pytest.raises(ParamsError) as e:
        read_params(p)
    assert message in str(e.value) and "\n" not in str(e.value)
    assert str(p) in str(e.value) or "is given twice" in str(e.value)


def test_params_file_not_a_file_or_not_text(tmp_path):
    with pytest.raises(ParamsError, match="is not a file"):
        read_params(tmp_path)
    b = tmp_path / "binary.yaml"
    b.write_bytes(bytes(range(256)))
    with pytest.raises(ParamsError, match="cannot be read as UTF-8 text"):
        read_params(b)
    with pytest.raises(ParamsError, match="does not exist"):
        read_params(tmp_path / "nope.yaml")


def test_missing_section_names_the_file_passed(tmp_path):
    p = _write(tmp_path, _with("train_gcpo", ...))
    with pytest.raises(ParamsError) as e:
        load_section(TrainParams, "train_gcpo", params=read_params(p))
    assert f"train_gcpo is missing from {p}" in str(e.value)


def test_seeds_are_required(tmp_path):
    p = _write(tmp_path, _with("seeds", ...))
    with pytest.raises(ParamsError, match=f"seeds is missing from {p}"):
        load_seeds(params=read_params(p))


def _all_keys(d: dict, prefix: str = ""):
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        yield key
        if isinstance(v, dict):
            yield from _all_keys(v, key)


REQUIRED = [k for s in SECTION_CLASSES for k in _all_keys(BASE[s], s)] + [
    k for s in ("pretrain_bc", "evaluate") for k in _all_keys(BASE[s], s)
]


@pytest.mark.parametrize("key", REQUIRED)
def test_every_key_is_required(tmp_path, key):
    """No effective value comes from a default the params file does not show."""
    from gcpo.config import BCParams, EvaluateParams

    section = key.split(".")[0]
    cls = {**SECTION_CLASSES, "pretrain_bc": BCParams, "evaluate": EvaluateParams}[section]
    raw = read_params(_write(tmp_path, _with(key, ...)))
    with pytest.raises(ParamsError) as e:
        load_section(cls, section, params=raw)
    assert f"{key} is missing" in str(e.value)


# ----------------------------------------------------------------------- values the types accept
VALUE_CASES = [
    ("warmup_value.max_steps", 0, WarmupParams, "warmup_value.max_steps = 0 is out of range"),
    ("warmup_value.max_steps", 4096, WarmupParams, "leaves no round to train the value net; allowed: >= 2 * n_envs * n_steps = 8192"),
    ("train_gcpo.ppo.batch_size", 1, TrainParams, "train_gcpo.ppo.batch_size = 1 does not fit a rollout"),
    ("train_gcpo.ppo.batch_size", 8192, TrainParams, "allowed: 2 <= batch_size <= 4096"),
    ("train_gcpo.ppo.n_steps", 1, TrainParams, None),  # 16 x 1 = 16 < batch 1024
    ("refine_demos.ppo.batch_size", 1, RefineParams, "refine_demos.ppo.batch_size = 1"),
    ("refine_demos.warmup.batch_size", 1, RefineParams, "refine_demos.warmup.batch_size = 1"),
    ("collect_demos.max_episode_steps", 10**30, CollectParams, "collect_demos.max_episode_steps = 1000000000000000000000000000000 is out of range"),
    ("collect_demos.max_episode_steps", 1e30, CollectParams, "has the wrong type; allowed: an integer"),
    ("env.max_episode_steps", True, EnvParams, "env.max_episode_steps = True has the wrong type"),
    ("env.n_r", 500, EnvParams, "env.n_r = 500 exceeds env.max_episode_steps = 400"),
    ("env.frame_stack", -1, EnvParams, "env.frame_stack = -1 is out of range"),
    ("env.frame_stack", None, EnvParams, "env.frame_stack = None has the wrong type; allowed: an integer"),
    ("collect_demos.grid.mu", [-10, 10, 100], CollectParams, "is not a whole number of steps"),
    ("collect_demos.grid.v", [100, 300, 30], CollectParams, "so the max would be left out"),
    ("train_gcpo.curriculum.min_goals", 2, TrainParams, "min_goals = 2 is below train_gcpo.curriculum.n_components = 3"),
    ("train_gcpo.ppo.gamma", 0.99, TrainParams, "train_gcpo.ppo.gamma is not a known key"),
    ("refine_demos.bc_epochs", 3, RefineParams, "refine_demos.bc_epochs is not a known key"),
    ("compute.backend", "dask", ComputeParams, "compute.backend = 'dask' is not allowed; allowed: one of 'local', 'ray'"),
    ("compute.backend", None, ComputeParams, "compute.backend = None has the wrong type; allowed: a string"),
    ("compute.address", "head", ComputeParams, "compute.address = 'head' is not a Ray address; allowed: null, 'auto', "
     "'host:port' or 'ray://host:port' (port 1..65535)"),
    ("compute.address", "ray://head:0", ComputeParams, "compute.address = 'ray://head:0' is not a Ray address"),
    ("compute.address", 6379, ComputeParams, "compute.address = 6379 has the wrong type; allowed: str or NoneType"),
    ("compute.cpus_per_task", 0, ComputeParams, "compute.cpus_per_task = 0 is out of range; allowed: >= 1 and <= 1024"),
    ("compute.cpus_per_task", 0.5, ComputeParams, "compute.cpus_per_task = 0.5 has the wrong type; allowed: an integer"),
    ("compute.env_workers", -1, ComputeParams, "compute.env_workers = -1 is out of range; allowed: >= 0 and <= 1024"),
    ("compute.workers", 2, ComputeParams, "compute.workers is not a known key; allowed: address, backend, cpus_per_task, "
     "env_workers"),
]


@pytest.mark.parametrize("key, value, cls, message", VALUE_CASES, ids=[f"{c[0]}={c[1]!r}"[:60] for c in VALUE_CASES])
def test_bad_values_stop_before_any_work(tmp_path, key, value, cls, message):
    section = key.split(".")[0]
    raw = read_params(_write(tmp_path, _with(key, value)))
    with pytest.raises(ParamsError) as e:
        load_section(cls, section, params=raw)
    assert "\n" not in str(e.value)
    if message:
        assert message in str(e.value)


def test_collect_n_r_against_its_own_cap():
    raw = _with("collect_demos.max_episode_steps", 5)
    collect = load_section(CollectParams, "collect_demos", params=raw)
    with pytest.raises(ParamsError, match="env.n_r = 10 exceeds collect_demos.max_episode_steps = 5"):
        collect.env_kwargs(load_section(EnvParams, "env", params=raw))


def test_collect_env_kwargs_carry_the_task_tolerance():
    """One builder of env kwargs: the demonstrations are judged with the task's delta and N_r."""
    raw = _with("env.delta", 0.1)
    kw = load_section(CollectParams, "collect_demos", params=raw).env_kwargs(load_section(EnvParams, "env", params=raw))
    assert kw["delta"] == 0.1 and kw["n_r"] == 10 and kw["max_episode_steps"] == BASE["collect_demos"]["max_episode_steps"]


# ----------------------------------------------------------------------- through the stage scripts
STAGES = {
    "collect_demos": ["--out", "{t}/out", "--metrics", "{t}/m.json", "--plots", "{t}/plots"],
    "refine_demos": ["--d0", "{t}/d0", "--out", "{t}/out", "--metrics", "{t}/m.json", "--plots", "{t}/plots", "--cache", "{t}/cache"],
    "pretrain_bc": ["--demos", "{t}/demos", "--out", "{t}/out", "--metrics", "{t}/m.json", "--plots", "{t}/plots"],
    "warmup_value": ["--bc", "{t}/bc", "--out", "{t}/out", "--metrics", "{t}/m.json", "--plots", "{t}/plots"],
    "train_gcpo": ["--variant", "gcpo", "--init", "{t}/warm", "--out", "{t}/out", "--metrics", "{t}/m.json", "--plots", "{t}/plots"],
    "train_sac_her_mega": ["--out", "{t}/out", "--metrics", "{t}/m.json"],
    "evaluate": ["--method", "bc", "--models", "{t}/models", "--metrics", "{t}/m.json", "--plots", "{t}/plots"],
    "evaluate_demonstrator": ["--metrics", "{t}/m.json", "--plots", "{t}/plots"],
    "report": ["--metrics", "{t}/metrics", "--plots", "{t}/plots", "--out", "{t}/out/results.md"],
}


def _argv(tmp_path: Path, stage: str, params: Path, *extra: str) -> list[str]:
    """The stage script's arguments: ``params``, then its paths of :data:`STAGES` under ``tmp_path``."""
    return ["--params", str(params), *(a.format(t=tmp_path) for a in STAGES[stage]), *extra]


def _stage(tmp_path: Path, stage: str, params: Path, *extra: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "stages" / f"{stage}.py"), *_argv(tmp_path, stage, params, *extra)]
    return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=timeout)


def _stage_here(tmp_path: Path, stage: str, params: Path, *extra: str) -> subprocess.CompletedProcess:
    """:func:`_stage` in this process: the script's ``main(argv)`` from ``tmp_path``, its stderr
    captured (the cases below stop before any work; a fresh process per case would spend its
    seconds on imports)."""
    import contextlib
    import importlib.util
    import io

    argv = _argv(tmp_path, stage, params, *extra)
    spec = importlib.util.spec_from_file_location(f"_stage_{stage}", ROOT / "stages" / f"{stage}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    err, cwd = io.StringIO(), os.getcwd()
    os.chdir(tmp_path)
    try:
        with contextlib.redirect_stderr(err):
            code = module.main(argv)
    finally:
        os.chdir(cwd)
    return subprocess.CompletedProcess(argv, code, "", err.getvalue())


def _assert_one_line(p: subprocess.CompletedProcess, *needles: str) -> None:
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2, p.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), p.stderr[-2000:]
    for n in needles:
        assert n in lines[0], lines[0]


def _nothing_written(tmp_path: Path, keep: set[str]) -> None:
    extra = {p.name for p in tmp_path.iterdir()} - keep
    assert not extra, extra


@pytest.mark.slow
@pytest.mark.parametrize("stage", list(STAGES))
def test_every_stage_refuses_a_bad_params_file_and_writes_nothing(tmp_path, stage):
    for text, needle in [("env: [1, 2\n", "is not valid YAML"), ("sedes: [0]\n", "sedes in")]:
        p = tmp_path / "params.yaml"
        p.write_text(text)
        _assert_one_line(_stage(tmp_path, stage, p), needle, str(p))
        _nothing_written(tmp_path, {"params.yaml"})
    (tmp_path / "params.yaml").unlink()
    d = tmp_path / "params.yaml"
    d.mkdir()
    _assert_one_line(_stage(tmp_path, stage, d), "is not a file")
    d.rmdir()


def _demo_set(path: Path) -> None:
    """A real, small demonstration set (the classic PID on two easy goals)."""
    import numpy as np

    from gcpo.demos.collect import collect
    from gcpo.demos.dataset import DemoSet

    eps, _ = collect(np.array([[200.0, 0.0, 0.0], [180.0, 5.0, 10.0], [210.0, -5.0, -10.0]]), ("pid", "classic"),
                  env_kwargs={"goal_space": "easy", "max_episode_steps": 400}, seed=0, n_workers=1, progress=False)
    DemoSet.from_episodes(eps, source="pid", iteration=0).save(path)


@pytest.mark.slow
def test_stages_name_missing_or_corrupt_inputs(tmp_path):
    params = _write(tmp_path, tiny_params(BASE))
    keep = {"params.yaml"}
    # missing folders
    _assert_one_line(_stage_here(tmp_path, "refine_demos", params), "--d0", "does not exist")
    _assert_one_line(_stage_here(tmp_path, "pretrain_bc", params), "--demos", "does not exist")
    _assert_one_line(_stage_here(tmp_path, "warmup_value", params), "--bc", "does not exist")
    _assert_one_line(_stage_here(tmp_path, "train_gcpo", params), "--init", "does not exist")
    _assert_one_line(_stage_here(tmp_path, "evaluate", params), "--models", "does not exist")
    _assert_one_line(_stage_here(tmp_path, "report", params), "--metrics", "does not exist")
    _nothing_written(tmp_path, keep)
    # a demos root without the chosen set: blames pretrain_bc.demos, not --demos
    (tmp_path / "demos").mkdir()
    keep.add("demos")
    _assert_one_line(_stage_here(tmp_path, "pretrain_bc", params), "pretrain_bc.demos = 1 names")
    # a fraction that keeps fewer than 2 demonstrations, then a truncated demonstration set
    _demo_set(tmp_path / "demos" / "d0")
    few = _with("pretrain_bc.fraction", 0.01, _with("pretrain_bc.demos", 0, tiny_params(BASE)))
    _assert_one_line(_stage_here(tmp_path, "pretrain_bc", _write(tmp_path, few)), "pretrain_bc.fraction = 0.01 keeps 1 of the")
    d0 = _with("pretrain_bc.demos", 0, tiny_params(BASE))
    many = _with("pretrain_bc.count", 50, d0)  # the set holds 3
    _assert_one_line(_stage_here(tmp_path, "pretrain_bc", _write(tmp_path, many)), "pretrain_bc.count = 50, but 3", "allowed: 0")
    none = _with("pretrain_bc.goals", {"v": None, "mu": None, "chi": [90.0, 90.0]}, d0)
    _assert_one_line(_stage_here(tmp_path, "pretrain_bc", _write(tmp_path, none)), "pretrain_bc.goals = {'chi': [90.0, 90.0]} keeps 0")
    npz = tmp_path / "demos" / "d0" / "demos.npz"
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])
    _assert_one_line(_stage_here(tmp_path, "pretrain_bc", _write(tmp_path, _with("pretrain_bc.demos", 0, tiny_params(BASE)))), str(npz))
    params = _write(tmp_path, tiny_params(BASE))
    # garbage models; seeds naming a seed the models lack
    for name, rel, stage in [("bc", "seed_0/policy.pt", "warmup_value"), ("warm", "seed_0/model.zip", "train_gcpo"),
                             ("models", "seed_0/policy.pt", "evaluate")]:
        f = tmp_path / name / rel
        f.parent.mkdir(parents=True)
        f.write_bytes(os.urandom(512))
        keep.add(name)
        _assert_one_line(_stage_here(tmp_path, stage, params), str(f))
    two = _write(tmp_path, {**tiny_params(BASE), "seeds": [0, 7]})
    _assert_one_line(_stage_here(tmp_path, "evaluate", two), "names seed 7", "no seed_7", "holds seeds [0]")
    # metrics that are not JSON
    bad = tmp_path / "metrics" / "evaluate" / "bc.json"
    bad.parent.mkdir(parents=True)
    bad.write_text("{not json")
    keep.add("metrics")
    _assert_one_line(_stage_here(tmp_path, "report", params), str(bad), "is not valid JSON")
    _nothing_written(tmp_path, keep)


@pytest.mark.slow
def test_collect_refuses_to_replace_a_file_and_report_keeps_foreign_figures(tmp_path):
    params = _write(tmp_path, tiny_params(BASE))
    (tmp_path / "out").write_text("precious")
    _assert_one_line(_stage(tmp_path, "collect_demos", params), "--out", "is not a folder")
    assert (tmp_path / "out").read_text() == "precious"
    (tmp_path / "out").unlink()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("precious")
    _assert_one_line(_stage(tmp_path, "collect_demos", params), "holds no demonstration set")
    assert (tmp_path / "out" / "notes.txt").read_text() == "precious"
    # report: only its own figures are touched
    m = tmp_path / "metrics" / "evaluate" / "bc.json"
    m.parent.mkdir(parents=True)
    m.write_text('{"per_seed": {"0": {"n_goals": 8, "success_rate_nmr": 0.5, "success_rate_mr": 0.5, '
                 '"mean_length": 10.0, "mean_smoothness": 0.01}}}')
    figs = tmp_path / "out" / "figures"
    figs.mkdir()
    (figs / "mine.png").write_bytes(b"user's")
    p = _stage(tmp_path, "report", params)
    assert p.returncode == 0, p.stderr[-2000:]
    assert (figs / "mine.png").read_bytes() == b"user's"
    assert (tmp_path / "out" / "results.md").exists()


# ----------------------------------------------------------------------- killed stages
_HOLD = """
import sys, time

from gcpo.files import staged_dir
with staged_dir({final!r}) as tmp:
    (tmp / "half.bin").write_bytes(b"x" * 1000)
    print("inside", flush=True)
    time.sleep(60)
"""


def _kill_inside(final: Path) -> None:
    p = subprocess.Popen([sys.executable, "-c", _HOLD.format(root=str(ROOT), final=str(final))], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "inside"
    p.send_signal(signal.SIGKILL)
    p.wait()


def test_a_killed_writer_leaves_no_output_and_the_next_run_sweeps_it(tmp_path):
    final = tmp_path / "models"
    _kill_inside(final)
    assert not final.exists()
    left = list(tmp_path.glob(".models.tmp-*"))
    assert len(left) == 1  # the half-written folder, under a name no stage reads
    with staged_dir(final) as tmp:
        (tmp / "ok").write_text("complete")
    assert not list(tmp_path.glob(".models.*"))
    assert (final / "ok").read_text() == "complete"
    # a second kill keeps the previous complete output
    _kill_inside(final)
    assert (final / "ok").read_text() == "complete"


def test_a_kill_between_the_renames_of_a_commit_loses_nothing(tmp_path):
    final = tmp_path / "models"
    old = tmp_path / ".models.old-999999999"  # a previous output, renamed aside by a run since killed
    old.mkdir()
    (old / "ok").write_text("previous")
    sweep_stale(final)
    assert (final / "ok").read_text() == "previous" and not old.exists()


def test_a_failed_block_leaves_the_old_output(tmp_path):
    final = tmp_path / "models"
    with staged_dir(final) as tmp:
        (tmp / "ok").write_text("v1")
    with pytest.raises(RuntimeError):
        with staged_dir(final) as tmp:
            (tmp / "ok").write_text("half")
            raise RuntimeError("boom")
    assert (final / "ok").read_text() == "v1"
    assert not list(tmp_path.glob(".models.*"))


@pytest.mark.slow
def test_a_killed_training_stage_is_swept_and_rerun(tmp_path):
    """SIGKILL a real training stage half-way: its temporary folder is left, no output; the next
    run removes the leftover and writes a complete output."""
    params = _write(tmp_path, _with("train_sac_her_mega.total_steps", 20_000, tiny_params(BASE)))
    args = [a.format(t=tmp_path) for a in STAGES["train_sac_her_mega"]]
    cmd = [sys.executable, str(ROOT / "stages" / "train_sac_her_mega.py"), "--params", str(params), *args]
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while not list(tmp_path.glob(".out.tmp-*")) and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    for child in subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split():
        os.kill(int(child), signal.SIGKILL)  # the seed's worker process, if the pool had one
    assert list(tmp_path.glob(".out.tmp-*")) and not (tmp_path / "out").exists()
    params = _write(tmp_path, tiny_params(BASE))
    p = _stage(tmp_path, "train_sac_her_mega", params)
    assert p.returncode == 0, p.stderr[-2000:]
    assert (tmp_path / "out" / "seed_0" / "model.zip").exists()
    assert not list(tmp_path.glob(".out.*"))
