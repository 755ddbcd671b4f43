"""The simulator's reset restores the captured trim exactly, whatever the previous episode did."""

import math

import numpy as np

from gcpo.envs.sim import JSBSimF16


def _catalog(sim: JSBSimF16) -> dict[str, float]:
    out = {}
    for line in sim.fdm.query_property_catalog("").strip().split("\n"):
        name = line.split(" ")[0]
        # the frame counter keeps counting across resets; JSBSim never initialises the gear's
        # side friction coefficient (memory garbage, unused in the air)
        if name == "simulation/frame" or name.endswith("side_friction_coeff"):
            continue
        try:
            out[name] = float(sim.fdm[name])
        except Exception:  # noqa: BLE001 - write-only or non-numeric properties
            pass
    return out


def _same(a: dict[str, float], b: dict[str, float]) -> list[str]:
    return [k for k in a if not (a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])))]


def test_every_jsbsim_property_is_restored_after_any_episode():
    sim = JSBSimF16()
    sim.reset()
    first = _catalog(sim)
    rng = np.random.default_rng(0)
    for _ in range(6):
        for _ in range(int(rng.integers(5, 300))):
            a = rng.uniform([-1, -1, -1, 0], [1, 1, 1, 1])
            sim.step(a)
        sim.reset()
        assert _same(first, _catalog(sim)) == []
    # a fresh simulator starts from the same state
    fresh = JSBSimF16()
    fresh.reset()
    assert _same(first, _catalog(fresh)) == []


def test_restored_state_is_trimmed_level_flight():
    sim = JSBSimF16()
    s = sim.reset()
    assert abs(s[3] - 200.0) < 1e-6 and abs(s[7] - 5000.0) < 1e-6  # v [m/s], h [m]
    assert abs(s[4]) < 1e-6 and abs(s[5]) < 1e-6  # mu, chi [deg]
    for name in ("accelerations/udot-ft_sec2", "accelerations/wdot-ft_sec2", "accelerations/vdot-ft_sec2"):
        assert abs(sim.get(name)) < 1e-3, name
    for name in ("accelerations/pdot-rad_sec2", "accelerations/qdot-rad_sec2", "accelerations/rdot-rad_sec2"):
        assert abs(sim.get(name)) < 1e-5, name
    # the restored commands are the trimmed ones
    assert np.array_equal(sim.read_action(), sim.trim_action)


def test_reset_recovers_from_a_diverged_simulation():
    sim = JSBSimF16()
    sim.reset()
    first = _catalog(sim)
    sim.set("fcs/pitch-trim-cmd-norm", math.nan)
    for _ in range(5):
        sim.step(sim.trim_action)
    sim.reset()
    assert _same(first, _catalog(sim)) == []
