"""The ``compute`` section and its backends (gcpo/compute.py): the local one is what the stages
always ran; on a real two-node Ray cluster (on this machine) a grid collection and the whole tiny
pipeline write the local bytes, and a Ray worker killed mid-chunk loses and duplicates no goal."""

from __future__ import annotations

from dataclasses import replace

import contextlib
import os
import runpy
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from gcpo.compute import RAY_MISSING, ComputeError, run_jobs, start, worker_env
from gcpo.config import ComputeParams, ParamsError, load_section, make_grid, parse, read_params
from gcpo.config import GridParams
from gcpo.demos.collect import chunk_path, collect
from gcpo.demos.dataset import pack_episodes
from gcpo.determinism import PINNED_ISA, cpu_isa_report
from gcpo.pipeline.common import stage_seed
from gcpo.repo import PROJECT as ROOT, make_pipeline_repo, run_in, stages_ran, tiny_params

# one pytest-xdist worker runs every test of the session's tiny pipeline (tests/conftest.py)
pytestmark = pytest.mark.xdist_group("tiny_pipeline")

BASE = yaml.safe_load((ROOT / "params.yaml").read_text())
LOCAL = ComputeParams(backend="local", address=None, cpus_per_task=1, env_workers=1)
SPEC = ("pid", "classic")
ENV_KW = {"goal_space": "hard", "max_episode_steps": 400}
GOALS = make_grid(GridParams(v=(100.0, 300.0, 100.0), mu=(-60.0, 60.0, 30.0), chi=(-150.0, 150.0, 75.0)))
"""75 hard goals, most of them failed by the classic PID (400 steps each): chunks that run a while"""


def _compute(**kw) -> ComputeParams:
    return parse(ComputeParams, {**BASE["compute"], **kw}, prefix="compute", complete=True)


def _same(a: list, b: list) -> bool:
    pa, pb = pack_episodes(a), pack_episodes(b)
    return sorted(pa) == sorted(pb) and all(np.array_equal(pa[k], pb[k]) for k in pa)


# ----------------------------------------------------------------------- params
def test_the_section_is_read_whole_and_says_how_many_env_workers():
    c = load_section(ComputeParams, "compute", params=read_params(ROOT / "params.yaml"))
    assert c == LOCAL  # the default: the envs in the training process
    assert c.env_workers_for(2, cpus=2) == c.env_workers_for(1, cpus=2) == 1
    shared = replace(LOCAL, env_workers=0)  # the cores shared among the seeds
    assert shared.env_workers_for(2, cpus=2) == 1
    assert shared.env_workers_for(1, cpus=2) == 2
    assert _compute(backend="ray", env_workers=0, cpus_per_task=4).env_workers_for(2) == 4  # a task's CPUs
    assert _compute(env_workers=3).env_workers_for(2, cpus=16) == 3
    assert _compute(env_workers=0).env_workers_for(2, cpus=16) == 8
    assert _compute(env_workers=0).env_workers_for(3, cpus=2) == 1  # at least one
    assert _compute(env_workers=0).env_workers_for(1) == (os.cpu_count() or 1)
    with pytest.raises(ValueError, match="n_replicates=0"):
        c.env_workers_for(0)
    for address in (None, "auto", "10.0.0.5:6379", "ray://head.example:10001", "localhost:1"):
        assert _compute(backend="ray", address=address).address == address
    with pytest.raises(ParamsError, match=r"^compute\.address = 'ray://head' is not a Ray address; allowed: null, "):
        _compute(backend="ray", address="ray://head")


def test_workers_get_the_isa_pins_and_this_gcpo_first_on_their_path():
    env = worker_env({"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2", "OMP_NUM_THREADS": "1",
                      "PYTHONPATH": f"/elsewhere{os.pathsep}{ROOT}", "HOME": "/root"})  # fmt: skip
    assert env == {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2", "OMP_NUM_THREADS": "1",
                   "PYTHONPATH": f"{ROOT}{os.pathsep}/elsewhere"}  # fmt: skip
    assert set(PINNED_ISA) <= set(worker_env()) or os.environ.get("GCPO_NATIVE_ISA") == "1"


# ----------------------------------------------------------------------- no Ray, no cluster
def _stage_argv(tmp_path: Path, params: dict) -> list[str]:
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    return ["--params", str(tmp_path / "params.yaml"), "--out", str(tmp_path / "out"),
            "--metrics", str(tmp_path / "m.json")]  # fmt: skip


def test_ray_backend_without_ray_is_one_line_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as it does where Ray is not installed
    with pytest.raises(ComputeError) as e:
        start(_compute(backend="ray"))
    assert str(e.value) == RAY_MISSING == "compute.backend = 'ray' needs Ray: pip install -e .[ray]"
    start(LOCAL)  # the local backend needs nothing
    start(None)
    stage = SimpleNamespace(**runpy.run_path(str(ROOT / "stages" / "train_sac_her_mega.py")))
    params = dict(tiny_params(BASE), compute=dict(BASE["compute"], backend="ray"))
    assert stage.main(_stage_argv(tmp_path, params)) == 2
    assert capsys.readouterr().err.strip().splitlines() == [f"error: {RAY_MISSING}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.yaml"]


def test_a_cluster_that_does_not_answer_is_one_line(tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    params = dict(tiny_params(BASE), compute=dict(BASE["compute"], backend="ray", address=f"127.0.0.1:{port}"))
    p = subprocess.run([sys.executable, str(ROOT / "stages" / "train_sac_her_mega.py"), *_stage_argv(tmp_path, params)],
                       cwd=tmp_path, capture_output=True, text=True, timeout=120)  # fmt: skip
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert p.returncode == 2 and len(lines) == 1, p.stderr[-2000:]
    where = f"127.0.0.1:{port}"
    assert lines[0].startswith(f"error: compute.address = '{where}': no Ray cluster answers at {where} ("), lines[0]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["params.yaml"]


# ----------------------------------------------------------------------- local: as before
@pytest.mark.slow
def test_local_backend_runs_what_it_always_ran():
    here = os.getpid()
    assert run_jobs(os.getpid, [{}]) == [here]  # one job: in this process
    pids = run_jobs(os.getpid, [{}, {}, {}], compute=LOCAL)  # several: a fresh process each
    assert len(set(pids)) == 3 and here not in pids
    jobs = [dict(stage="train_gcpo", replicate=r) for r in (3, 0, 2)]
    assert run_jobs(stage_seed, jobs, compute=LOCAL) == [stage_seed(**j) for j in jobs]  # job order
    goals = GOALS[::5]
    one, s1 = collect(goals, SPEC, env_kwargs=ENV_KW, seed=5, n_workers=1, chunk_size=4, progress=False)
    none, s2 = collect(goals, SPEC, env_kwargs=ENV_KW, seed=5, n_workers=2, chunk_size=4, progress=False)
    local, s3 = collect(goals, SPEC, env_kwargs=ENV_KW, seed=5, n_workers=2, chunk_size=4, progress=False,
                        compute=LOCAL)  # fmt: skip
    assert (s1.n_workers, s2.n_workers, s3.n_workers) == (1, 2, 2)
    assert _same(one, none) and _same(one, local)


# ----------------------------------------------------------------------- a real Ray cluster
@contextlib.contextmanager
def _without_isa_pins():
    """The ISA pins out of this process's environment, so that the Ray nodes started meanwhile do
    not pass them on: the workers must get them from the stage (gcpo.compute.worker_env)."""
    pins = {k: os.environ.pop(k) for k in PINNED_ISA if k in os.environ}
    try:
        yield
    finally:
        os.environ.update(pins)


@pytest.fixture(scope="module")
def cluster(request):
    """Two Ray nodes on this machine, one CPU each; shut down after the module."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    t0 = time.perf_counter()
    with _without_isa_pins():
        c = Cluster(initialize_head=True, head_node_args={  # workers at the priority of local ones (not 15)
            "num_cpus": 1, "include_dashboard": False, "_system_config": {"worker_niceness": 0}})

        def shutdown() -> None:
            ray.shutdown()
            c.shutdown()

        request.addfinalizer(shutdown)
        c.add_node(num_cpus=1)
    c.wait_for_nodes()
    print(f"two-node Ray cluster at {c.address} up in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return c


def _kill_a_running_chunk(stop: threading.Event, killed: list[int]) -> None:
    """SIGKILL the first Ray worker of this test's cluster found flying a chunk (its process
    title is ``ray::_ray_chunk`` while it runs one)."""
    import psutil

    me = psutil.Process()
    while not stop.is_set():
        for p in me.children(recursive=True):
            try:
                if " ".join(p.cmdline()).startswith("ray::_ray_chunk"):
                    os.kill(p.pid, signal.SIGKILL)
                    killed.append(p.pid)
                    return
            except (psutil.Error, ProcessLookupError):
                continue
        time.sleep(0.01)


@pytest.mark.slow
def test_jobs_on_the_cluster_come_back_in_job_order_from_fresh_pinned_processes(cluster):
    ray_c = _compute(backend="ray", address=cluster.address)
    start(ray_c)
    jobs = [dict(stage="warmup_value", replicate=r) for r in (1, 0)]
    assert run_jobs(stage_seed, jobs, compute=ray_c) == [stage_seed(**j) for j in jobs]
    pids = run_jobs(os.getpid, [{}, {}], compute=ray_c)
    assert len(set(pids)) == 2 and os.getpid() not in pids  # a fresh worker per job, as locally
    assert run_jobs(cpu_isa_report, [{}], compute=ray_c) == [cpu_isa_report()]  # the same torch kernels


@pytest.mark.slow
def test_collection_on_the_cluster_is_the_local_one_and_survives_a_killed_worker(cluster, tmp_path):
    ray_c = _compute(backend="ray", address=cluster.address)
    local, _ = collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=5, n_workers=1, chunk_size=5, keep_failures=True,
                       progress=False)  # fmt: skip
    start(ray_c)
    stop, killed = threading.Event(), []
    killer = threading.Thread(target=_kill_a_running_chunk, args=(stop, killed), daemon=True)
    killer.start()
    try:
        eps, stats = collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=5, n_workers=1, chunk_size=5, keep_failures=True,
                             resume_dir=tmp_path / "resume", progress=False, compute=ray_c)  # fmt: skip
    finally:
        stop.set()
        killer.join()
    assert killed, "no Ray worker was caught flying a chunk"
    assert [e.index for e in eps] == list(range(len(GOALS)))  # every goal once, none lost, none twice
    assert _same(local, eps)  # the local bytes
    assert stats.flown_chunks == stats.chunks == 15 and stats.n_workers >= 2  # both nodes flew
    files = sorted(Path(stats.directory).glob("chunk_*.npz"))
    assert files == [chunk_path(Path(stats.directory), i) for i in range(15)]
    again, stats2 = collect(GOALS, SPEC, env_kwargs=ENV_KW, seed=5, n_workers=1, chunk_size=5, keep_failures=True,
                            resume_dir=tmp_path / "resume", progress=False, compute=ray_c)  # fmt: skip
    assert stats2.reused_chunks == 15 and stats2.flown_chunks == 0 and _same(local, again)


def _outs(lock: dict) -> dict[str, str]:
    """Every output's hash in a dvc.lock, less the metrics files (they hold wall-clock timings)."""
    return {o["path"]: o["md5"] for st in lock["stages"].values() for o in st["outs"]
            if not o["path"].startswith("metrics/")}  # fmt: skip


MAIN_CHAIN = {"collect_demos", "refine_demos", "pretrain_bc", "warmup_value", "train_gcpo@gcpo", "evaluate@gcpo"}


@pytest.mark.slow
def test_tiny_pipeline_on_the_cluster_writes_the_local_bytes(cluster, tiny_pipeline, tmp_path):
    params = tiny_params(BASE)
    params["compute"] = dict(params["compute"], backend="ray", address=cluster.address)
    d = tmp_path / "ray"
    env = make_pipeline_repo(d, params)
    # the main chain (every kind of stage: grid rollouts, BC, warm-up, training, evaluation) on Ray
    out = run_in(["dvc", "repro", "evaluate@gcpo"], d, env, timeout=1200)
    lock = yaml.safe_load((d / "dvc.lock").read_text())
    assert stages_ran(out) == set(lock["stages"]) == MAIN_CHAIN
    assert "_ray_job pid=" in out  # the seeds trained and evaluated in Ray workers
    local_outs = _outs({"stages": {k: v for k, v in tiny_pipeline.first_lock["stages"].items() if k in MAIN_CHAIN}})
    ray_outs = _outs(lock)
    assert ray_outs.keys() == local_outs.keys() and len(ray_outs) > 15
    assert {p: h for p, h in ray_outs.items() if local_outs[p] != h} == {}
    # env_workers 0: locally the cores went to the one seed's training envs, on Ray one per task CPU
    import json

    local_train = json.loads((tiny_pipeline.dir / "metrics/train_gcpo/gcpo.json").read_text())["per_seed"]["0"]
    ray_train = json.loads((d / "metrics/train_gcpo/gcpo.json").read_text())["per_seed"]["0"]
    assert (local_train["env_workers"], ray_train["env_workers"]) == (os.cpu_count() or 1, 1)
