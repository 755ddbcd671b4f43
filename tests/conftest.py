import copy
import os
from types import SimpleNamespace

import pytest

os.environ.setdefault("DVC_NO_ANALYTICS", "1")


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
