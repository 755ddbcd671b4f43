"""Pure speed knobs (``gcpo.config.SPEED_KNOBS``) change how fast a stage runs, never what it
writes; and every stage declares, as DVC params, every other key of the sections it reads.

The sections a stage reads are found in its script (``load_section(Cls, "name", ...)`` calls);
where a stage reads only part of a section, :data:`PARTIAL` says which keys and why (each such
claim is tested elsewhere, named there)."""

from __future__ import annotations

import ast
import runpy
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from gcpo.config import SPEED_KNOBS, outcome_dict, read_params, load_section, CollectParams

ROOT = Path(__file__).resolve().parents[1]
PARAMS = read_params(ROOT / "params.yaml")

PARTIAL: dict[str, dict[str, set[str]]] = {
    # the demonstrations' goal space, reward and T_max are collect_demos' own (CollectParams.env_kwargs)
    "collect_demos": {"env": {"delta", "n_r", "gamma"}},
    # the grid and the demonstrations' env of its rollouts; the rest of collect_demos made D^0, a data dep
    "refine_demos": {"collect_demos": {"grid", "goal_space", "reward_type", "max_episode_steps"},
                     # its learners see the current state (gcpo.pipeline.refine.refine_demos), never stacked
                     "env": {"goal_space", "reward_type", "delta", "n_r", "max_episode_steps", "gamma"}},
    # the PID's name; the demonstrator flies the evaluation goals as it flew the grid
    # (tests/rl/test_evaluation.py::test_a_demonstrator_flies_each_goal_as_its_demonstration_rollout)
    "evaluate_demonstrator": {"collect_demos": {"demonstrator"}},
    # uniform goals: only N and eval_freq of the curriculum (tests/rl/test_no_curriculum_params.py)
    "train_gcpo@gcpo_no_curriculum": {"train_gcpo": {"ppo", "curriculum.n_eval_goals", "curriculum.eval_freq"}},
}


def _sections_read(script: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(script.read_text())):
        if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "load_section":
            if len(node.args) >= 2 and isinstance(node.args[1], ast.Constant):
                names.add(node.args[1].value)
            elif len(node.args) >= 2 and isinstance(node.args[1], ast.Name) and node.args[1].id == "SECTION":
                names.add("collect_demos")
        if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", None)) == "load_seeds":
            names.add("seeds")
    return names


def _leaf_keys(d, prefix=""):
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict) and k != "grid":
            yield from _leaf_keys(v, key)
        else:
            yield key


def _stages() -> dict[str, dict]:
    raw = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    out = {}
    for name, st in raw.items():
        if "foreach" in st:
            for key, item in st["foreach"].items():
                params = []
                for p in st["do"].get("params", []):
                    for k, v in (item.items() if isinstance(item, dict) else []):
                        p = p.replace("${item." + k + "}", str(v))
                    params.append(p)
                out[f"{name}@{key}"] = {"cmd": st["do"]["cmd"].replace("${key}", key), "params": params}
        else:
            out[name] = {"cmd": st["cmd"], "params": st.get("params", [])}
    return out


def _covered(key: str, declared: set[str]) -> bool:
    parts = key.split(".")
    return any(".".join(parts[:i]) in declared for i in range(1, len(parts) + 1))


@pytest.mark.parametrize("stage", list(_stages()))
def test_each_stage_declares_what_it_reads_and_no_speed_knob(stage):
    st = _stages()[stage]
    script = ROOT / st["cmd"].split()[1]
    declared = set(st["params"])
    for section in _sections_read(script):
        if section == "seeds":
            assert "seeds" in declared, f"{stage} reads seeds but does not declare it"
            continue
        wanted = PARTIAL.get(stage, {}).get(section)
        keys = [k for k in _leaf_keys(PARAMS[section], section)]
        for key in keys:
            sub = key.split(".", 1)[1]
            if sub in SPEED_KNOBS.get(section, ()):
                assert not _covered(key, declared - {section}) and section not in declared, (
                    f"{stage} declares the speed knob {key}: changing it would re-run the stage for nothing"
                )
                continue
            if wanted is not None and not any(sub == w or sub.startswith(w + ".") for w in wanted):
                continue
            assert _covered(key, declared), f"{stage} reads {key} but dvc.yaml does not declare it"


def test_no_stage_declares_the_compute_section():
    """Where the work runs (``compute``: local processes or a Ray cluster) is speed only: changing
    it must re-run nothing, so no stage declares any of it; and every stage that fans work out
    reads it (the rest run in their own process)."""
    assert set(SPEED_KNOBS["compute"]) == set(PARAMS["compute"])  # the whole section is speed only
    stages = _stages()
    for stage, st in stages.items():
        declared = [p for p in st["params"] if p == "compute" or p.startswith("compute.")]
        assert not declared, f"{stage} declares {declared}: changing where it runs would re-run it for nothing"
    readers = {s for s, st in stages.items() if "compute" in _sections_read(ROOT / st["cmd"].split()[1])}
    assert readers == set(stages) - {"report"}, set(stages) - readers


def test_outputs_do_not_record_speed_knobs():
    c = load_section(CollectParams, "collect_demos", params=PARAMS)
    d = outcome_dict(c, "collect_demos")
    assert "n_workers" not in d and "chunk_size" not in d and d["grid"]["v"] == list(c.grid.v)


def test_collection_bytes_do_not_depend_on_workers_or_chunks(tmp_path):
    """The demonstration set's bytes (the stage's output) with 1 or 2 workers and any chunking."""
    stage = SimpleNamespace(**runpy.run_path(str(ROOT / "stages" / "collect_demos.py")))  # its main, not run
    base = {
        "env": {"task": "vvc", "goal_space": "easy", "reward_type": "NMR", "delta": 0.058, "n_r": 10, "max_episode_steps": 400,
                "gamma": 0.995, "frame_stack": 1},
        "collect_demos": {"seed": 0, "demonstrator": "classic", "goal_space": "easy", "reward_type": "NMR",
                          "max_episode_steps": 200, "grid": {"v": [180, 220, 40], "mu": [-10, 10, 10], "chi": [10, 20, 10]},
                          "mirror": True, "task_goals": 1000, "n_workers": 1, "chunk_size": 4},
        "compute": PARAMS["compute"],
    }
    outs = []
    for i, (workers, chunk) in enumerate([(1, 4), (2, 5), (2, 128)]):
        d = tmp_path / f"run{i}"
        d.mkdir()
        p = dict(base, collect_demos=dict(base["collect_demos"], n_workers=workers, chunk_size=chunk))
        (d / "params.yaml").write_text(yaml.safe_dump(p))
        argv = ["--params", str(d / "params.yaml"), "--out", str(d / "d0"), "--metrics", str(d / "m.json"),
                "--plots", str(d / "plots"), "--cache", str(d / "cache"), "--no-progress"]
        assert stage.main(argv) == 0
        outs.append({f.name: f.read_bytes() for f in sorted((d / "d0").iterdir())})
    assert outs[0] == outs[1] == outs[2]


def test_evaluation_results_do_not_depend_on_n_envs():
    """A batched policy forward rounds differently for different batch sizes; the evaluator's
    fixed-size blocks make the number of envs a pure speed knob."""
    import torch as th
    from gymnasium import spaces
    from stable_baselines3.common.policies import ActorCriticPolicy

    from gcpo.envs import N_FEATURES, get_goal_space
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
    from gcpo.rl import evaluate_policy_on_goals
    from gcpo.rl.policies import make_policy_kwargs

    th.manual_seed(0)
    policy = ActorCriticPolicy(spaces.Box(-np.inf, np.inf, (N_FEATURES,), np.float32),
                               spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32), lambda _: 1e-3,
                               **make_policy_kwargs())  # fmt: skip
    with th.no_grad():
        for p in policy.parameters():
            p.mul_(3.0)  # actions far from zero, so that rounding differences would show
    goals = get_goal_space("hard").sample(np.random.default_rng(3), 40)
    runs = [
        evaluate_policy_on_goals(policy, goals, env_kwargs={"goal_space": "hard", "max_episode_steps": 60}, n_envs=n,
                                 record_actions=True)  # fmt: skip
        for n in (16, 7, 1, 20)
    ]
    ref = runs[0]
    for r in runs[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(ref.actions, r.actions))
        assert np.array_equal(ref.final_achieved, r.final_achieved) and np.array_equal(ref.success, r.success)
