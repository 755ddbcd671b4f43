import copy
import os
from types import SimpleNamespace

import pytest

os.environ.setdefault("DVC_NO_ANALYTICS", "1")

TINY_PIPELINE_GROUP = "tiny_pipeline"
"""the pytest-xdist group of the tests that share the session's tiny pipeline (and the Ray
cluster): one worker runs them all, so the pipeline is reproduced once"""


def pytest_collection_modifyitems(config, items):
    """Longest first, so that ``pytest -n 2`` starts the long runs on every worker at once and the
    fast tests fill in behind them: the tiny pipeline's group, then the modules with slow tests,
    then the rest. The sort is stable and by module, so a module's tests stay together and in
    their order (its module-scoped fixtures are set up once per worker)."""
    grouped = {it.module.__name__ for it in items if any(m.args == (TINY_PIPELINE_GROUP,) for m in it.iter_markers("xdist_group"))}
    slow = {it.module.__name__ for it in items if it.get_closest_marker("slow")}
    items.sort(key=lambda it: (it.module.__name__ not in grouped, it.module.__name__ not in slow))


@pytest.fixture(scope="session", autouse=True)
def _torch_single_thread():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


@pytest.fixture(scope="session")
def tiny_pipeline(tmp_path_factory):
    """The whole pipeline on the tiny params (:func:`gcpo.repo.tiny_params` of params.yaml),
    reproduced once, locally, in a throw-away repo: ``dir``, ``env`` (to run ``dvc`` there),
    ``first_output`` (what that ``dvc repro`` printed) and ``first_lock`` (its ``dvc.lock``,
    copied right after the run). Shared by the session's tests: tests/test_pipeline.py goes on
    changing the repo; others read ``first_lock`` only."""
    import yaml

    from gcpo.repo import PROJECT, make_pipeline_repo, run_in, tiny_params

    d = tmp_path_factory.mktemp("pipeline")
    params = tiny_params(yaml.safe_load((PROJECT / "params.yaml").read_text()))
    params["compute"]["env_workers"] = 0  # the cores shared among the seeds: the trainings' env workers run too
    env = make_pipeline_repo(d, params)
    out = run_in(["dvc", "repro"], d, env, timeout=1200)
    lock = copy.deepcopy(yaml.safe_load((d / "dvc.lock").read_text()))
    return SimpleNamespace(dir=d, env=env, first_output=out, first_lock=lock)
