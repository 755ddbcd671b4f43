"""The learner-bound benchmark's derived figures hang together; the update-cost benchmark compares the two
reference paths; the out-fly benchmark's per-goal comparison counts what it says."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import out_fly  # noqa: E402


def _script(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)  # fmt: skip


@pytest.mark.slow
def test_the_learner_bound_counts_the_updates_arithmetic_and_bounds_the_ratios(tmp_path):
    p = _script("learner_bound.py", "--rollouts", "1", "--env-seconds", "0.5", "--results-dir", str(tmp_path))
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)["result"]
    ppo = r["ppo"]
    assert r["steps"] == ppo["n_envs"] * ppo["n_steps"]
    # 5 epochs of forward + backward through two 128x128 MLPs and the reference's forward: ~1e6 FLOPs a step
    assert 2e5 * ppo["n_epochs"] < r["update_flops_per_step"] < 1e6 * ppo["n_epochs"]
    assert 1e4 < r["forward_flops_per_step"] < 2e5  # one row through the actor and the critic
    assert 0 < r["update_us_per_step_at_peak"] <= r["update_us_per_step"]  # nothing runs faster than the peak
    assert r["ratio_bound_update_at_peak"] < r["ratio_bound_no_learner"]  # (the measured ratio: timings, not tested)
    assert 1.0 < r["two_core_speedup_bound_learner_serial"] < r["two_core_speedup_bound_update_split"] <= 2.0
    assert r["learner_budget_us_per_step"] == pytest.approx(
        r["target_training_us_per_step"] - r["vec_env_only_us_per_step"], abs=0.11)


@pytest.mark.slow
def test_the_update_cost_benchmark_times_both_reference_paths_and_finds_the_same_update(tmp_path):
    p = _script("update_cost.py", "--repeats", "1", "--results-dir", str(tmp_path))
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)["result"]
    assert r["same_update"] is True
    assert r["rows_per_update"] == 4096 and r["minibatches_per_update"] == 20  # params.yaml: 16 x 256, 1024, 5 epochs
    assert set(r["update_us_per_step"]) == {"cached", "per_minibatch"} and all(v > 0 for v in r["update_us_per_step"].values())
    assert 0 < sum(r["op_share_cached_update"].values()) <= 1.0
    assert r["op_calls_cached_update"]["aten::tanh"] == 20 * 4 + 4 * 2  # 2 tanh per net per minibatch, 2 per reference block (4 of them)
    assert (tmp_path / "update_cost.json").exists()


def _result(success: list[bool], length: list[int]) -> SimpleNamespace:
    return SimpleNamespace(success_nmr=np.array(success), length_nmr=np.array(length))


def test_out_fly_compares_lengths_on_the_goals_both_fly_and_bins_them_by_the_turn():
    pid = _result([True, True, True, False, True], [100, 120, 200, 400, 150])
    pol = _result([True, True, False, True, True], [70, 130, 400, 180, 150])
    angles, dv = [10.0, 60.0, 100.0, 170.0, 180.0], [0.0, 50.0, -50.0, 20.0, 0.0]
    c = out_fly.compare(pid, pol, angles, dv)
    assert c["goals_both_succeed"] == 3 and c["goals_only_pid"] == 1 and c["goals_only_gcpo"] == 1
    assert c["gcpo_success_nmr"] == 0.8
    assert c["length_ratio_mean"] == pytest.approx((0.7 + 130 / 120 + 1.0) / 3, abs=1e-3)
    assert c["share_ratio_at_most_0.8"] == pytest.approx(1 / 3, abs=1e-3)
    assert c["mean_steps_saved"] == pytest.approx((30 - 10 + 0) / 3, abs=1e-3)
    bins = {tuple(b["angle_deg"]): b for b in c["by_angle"]}
    assert bins[(0.0, 45.0)]["goals_both_succeed"] == 1 and bins[(0.0, 45.0)]["share_at_most_0.8"] == 1.0
    assert bins[(45.0, 90.0)]["mean_abs_speed_change"] == 50.0
    assert bins[(90.0, 135.0)]["goals_both_succeed"] == 0 and bins[(90.0, 135.0)]["mean_ratio"] is None
    assert bins[(135.0, 180.0)]["goals_both_succeed"] == 1  # 180 deg lands in the last bin


def test_goal_demand_is_the_angle_between_the_velocity_directions_and_the_speed_change():
    angles, dv = out_fly.goal_demand(np.array([[200.0, 0.0, 0.0], [250.0, 0.0, 90.0], [150.0, -90.0, 0.0],
                                              [200.0, 0.0, 180.0]]), [200.0, 0.0, 0.0])  # fmt: skip
    assert angles == pytest.approx([0.0, 90.0, 90.0, 180.0], abs=1e-6)
    assert dv == [0.0, 50.0, -50.0, 0.0]


def test_out_fly_names_the_seed_folders_that_hold_no_policy(tmp_path):
    (tmp_path / "seed_0").mkdir()
    p = _script("out_fly.py", "--models", str(tmp_path), "--seeds", "0,1", "--no-save")
    assert p.returncode == 1
    assert p.stderr.strip().splitlines()[-1] == (
        f"error: --models {tmp_path}: no final_policy.pt in {tmp_path / 'seed_0'}, {tmp_path / 'seed_1'}")


def test_out_fly_keeps_another_runs_record_under_its_own_name_only(tmp_path):
    p = _script("out_fly.py", "--models", str(tmp_path), "--record-name", "other", "--no-save")
    assert p.returncode == 2 and "--record-name 'other': a name starting with 'out_fly'" in p.stderr


def test_pid_headroom_draws_seeded_gain_sets_within_the_spread():
    import pid_headroom

    from gcpo.demos.pid import EnergyGains

    a, b = pid_headroom.gain_sets(8, 2.0, 3), pid_headroom.gain_sets(8, 2.0, 3)
    assert a == b and a != pid_headroom.gain_sets(8, 2.0, 4)
    base = EnergyGains()
    factors = np.array([[s[g] / getattr(base, g) for g in pid_headroom.GAINS] for s in a])
    assert factors.shape == (8, len(pid_headroom.GAINS)) and np.all((factors >= 0.5) & (factors <= 2.0))
    assert len(np.unique(factors.round(6))) == factors.size  # every gain its own factor
    assert all(v == getattr(base, g) for v, g in zip(pid_headroom.gain_sets(1, 1.0, 0)[0].values(), pid_headroom.GAINS))
    with pytest.raises(ValueError, match="spread = 0.5"):
        pid_headroom.gain_sets(2, 0.5, 0)


def test_pid_headroom_takes_each_goals_shortest_success_and_compares_it_with_the_pids():
    import pid_headroom

    d_len, d_ok = np.array([100, 200, 400, 150]), np.array([True, True, False, True])
    lens = np.array([[70, 250, 300, 400], [90, 150, 400, 140]])
    oks = np.array([[True, True, True, False], [True, True, False, True]])
    angles = [10.0, 60.0, 100.0, 170.0]
    o = pid_headroom.headroom(d_len, d_ok, lens, oks, angles)
    # per goal: min(70, 90, 100) = 70; min(250, 150, 200) = 150; goal 2 only by a set (300); min(140, 150) = 140
    assert o["success_nmr"] == 1.0 and o["goals_reached_not_by_the_pid"] == 1 and o["goals_compared"] == 3
    assert o["length_ratio_mean"] == pytest.approx((0.7 + 0.75 + 140 / 150) / 3, abs=1e-3)
    assert o["share_ratio_at_most_0.8"] == pytest.approx(2 / 3, abs=1e-3)
    assert o["mean_length_on_compared_goals"] == pytest.approx((70 + 150 + 140) / 3, abs=1e-3)
    bins = {tuple(b["angle_deg"]): b for b in o["by_angle"]}
    assert bins[(90.0, 135.0)]["goals"] == 0 and bins[(135.0, 180.0)]["mean_ratio"] == pytest.approx(0.933, abs=1e-3)
    # one set alone: never clipped at the PID's length, compared where both reach the goal
    one = pid_headroom.headroom(d_len, d_ok, lens[:1], oks[:1], angles, with_default=False)
    assert one["goals_compared"] == 2 and one["length_ratio_mean"] == pytest.approx((0.7 + 1.25) / 2, abs=1e-3)
    assert one["success_nmr"] == 0.75
    # the best single set: the most successes first (set 0 and set 1 reach 3 each), then the shorter flights
    assert pid_headroom.best_single(d_len, d_ok, lens, oks) == 1


def test_min_time_offsets_pass_through_their_knots_and_are_linear_between():
    import min_time

    theta = np.array([[0.0, 0.0, 0.0, 0.0], [1.0, -1.0, 2.0, 0.5], [3.0, 1.0, 0.0, 0.0]])
    off = min_time.offsets(theta, 20, 10)
    assert off.shape == (20, 4)
    np.testing.assert_allclose(off[0], theta[0])
    np.testing.assert_allclose(off[10], theta[1])
    np.testing.assert_allclose(off[5], (theta[0] + theta[1]) / 2)
    np.testing.assert_allclose(off[15], (theta[1] + theta[2]) / 2)


def test_min_time_replays_the_pids_flight_exactly_and_never_reports_a_longer_one():
    """The real F-16: the PID's actions flown open loop succeed in its own number of steps (the
    simulator is deterministic), and the search keeps the best flight, so it is never longer."""
    import min_time

    from gcpo.envs import VelocityVectorControlEnv
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW

    env_p = out_fly.vvc_env()
    env = VelocityVectorControlEnv(**env_p.env_kwargs())
    goal = [220.0, 20.0, 40.0]
    actions, length = min_time.fly_pid(env, goal)
    assert length is not None and len(actions) == length
    assert min_time.replay(env, goal, actions, ACTION_LOW, ACTION_HIGH) == length
    # a flight that does not get there scores more than its length: every failure ranks below a success
    assert min_time.replay(env, goal, actions[: length // 2], ACTION_LOW, ACTION_HIGH) > length // 2 + 1
    args = SimpleNamespace(knot=10, sigma=0.25, pop=6, elite=0.5, iters=2, restarts=0)
    best, replayed, history = min_time.search(env, goal, actions, length, args, np.random.default_rng(0))
    assert replayed == length and best <= length and len(history) == 2 and history == sorted(history, reverse=True)
    args.restarts = 1  # once more from the best flight: twice the iterations, and never worse
    best2, _, history2 = min_time.search(env, goal, actions, length, args, np.random.default_rng(0))
    env.close()
    assert len(history2) == 4 and history2[:2] == history and history2 == sorted(history2, reverse=True) and best2 <= best


def test_min_time_refuses_a_bad_option_in_one_line():
    p = _script("min_time.py", "--pop", "2", "--no-save")
    assert p.returncode == 2 and p.stderr.strip().splitlines()[-1].endswith("--pop 2: allowed: >= 4")


def test_min_time_can_start_from_a_policys_flights_which_replay_exactly(tmp_path):
    """A policy's flights, as the evaluator flies them (clipped actions recorded), are open-loop
    sequences of the box: each success replays in its own length, so a search can start from it."""
    import min_time
    import torch as th
    from stable_baselines3.common.policies import ActorCriticPolicy

    from gcpo.envs import VelocityVectorControlEnv
    from gcpo.envs.props import ACTION_HIGH, ACTION_LOW
    from gcpo.pipeline.models import policy_spaces, save_policy
    from gcpo.rl.policies import make_policy_kwargs

    env_p = out_fly.vvc_env()
    th.manual_seed(0)
    policy = ActorCriticPolicy(*policy_spaces(env_p), lambda _: 1e-3, **make_policy_kwargs(log_std_init=-1.0))
    (tmp_path / "seed_3").mkdir()
    save_policy(policy, tmp_path / "seed_3" / "final_policy.pt")
    goals = np.array([[220.0, 20.0, 40.0], [180.0, -10.0, -30.0]])
    flights = min_time.policy_flights(tmp_path, 3, goals, env_p, 2)
    env = VelocityVectorControlEnv(**env_p.env_kwargs())
    assert len(flights) == 2
    for goal, (actions, length) in zip(goals, flights):
        assert actions.ndim == 2 and actions.shape[1] == 4 and len(actions) > 0
        assert np.all(actions >= ACTION_LOW - 1e-6) and np.all(actions <= ACTION_HIGH + 1e-6)
        score = min_time.replay(env, [float(x) for x in goal], actions, ACTION_LOW, ACTION_HIGH)
        assert score == length if length is not None else score > len(actions)  # a failure scores above its length
    env.close()
    p = _script("min_time.py", "--goals", "1", "--start-models", str(tmp_path), "--start-seed", "0", "--no-save")
    assert p.returncode == 1
    assert p.stderr.strip().splitlines()[-1] == f"error: --start-models {tmp_path}: no final_policy.pt in {tmp_path / 'seed_0'}"
