"""A thin, fast wrapper around JSBSim's F-16, and the protocol the env needs from a simulator.

The model is loaded and trimmed once per simulator. The trim's solution (body velocities,
attitude and the trimmed commands) becomes the simulator's initial condition, and every reset,
the first one included, restores it: ``reset_to_initial_conditions`` with that condition, the
trimmed commands, the engine restarted, and ten initialisation passes in JSBSim's trim mode
(what the trim's last iteration does, so the flight-control filters and the engine start
settled). A reset runs no trim, and every episode of every simulator starts from the
bit-identical state. Property reads and writes go through cached ``FGPropertyNode`` handles
rather than string lookups, and :meth:`JSBSimF16.step_values` steps on plain floats (the env's
per-step path: no arrays built; the same numbers as :meth:`JSBSimF16.step`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gcpo.envs.props import ACTION_PROPS, M_TO_FT, STATE_PROPS, FT_TO_M

_RAD = 180.0 / math.pi


class Simulator(Protocol):
    """What :class:`gcpo.envs.VelocityVectorControlEnv` needs from a flight simulator."""

    def reset(self) -> np.ndarray:
        """Return to the trimmed initial condition; return the state vector."""

    def step(self, action: np.ndarray) -> np.ndarray:
        """Apply the 4 normalised commands for one agent step; return the state vector."""

    @property
    def trim_action(self) -> np.ndarray:
        """The commands that hold the trimmed flight condition."""


@dataclass(frozen=True)
class InitialCondition:
    """Where every episode starts: trimmed level flight (5000 m, 200 m/s, heading 0 by default)."""

    altitude_m: float = 5000.0
    """altitude above sea level [m]"""
    airspeed_mps: float = 200.0
    """true airspeed [m/s]"""
    heading_deg: float = 0.0
    """true heading [deg]"""


def _silence_jsbsim() -> None:
    import jsbsim

    jsbsim.FGJSBBase().debug_lvl = 0


class JSBSimF16:
    """The JSBSim F-16 at a fixed step: ``substeps`` calls of ``run()`` at ``dt`` per agent step.

    The state vector is ``(phi, theta, psi, v, mu, chi, p, h)`` in deg, m/s, deg/s and m, with
    psi and chi wrapped to [-180, 180).
    """

    def __init__(
        self,
        *,
        dt: float = 1.0 / 60.0,
        substeps: int = 6,
        initial: InitialCondition = InitialCondition(),
        aircraft: str = "f16",
    ) -> None:
        import jsbsim

        if dt <= 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        _silence_jsbsim()
        self.dt = dt
        self.substeps = substeps
        self.initial = initial
        self.fdm = jsbsim.FGFDMExec(jsbsim.get_default_root_dir(), None)
        self.fdm.set_debug_level(0)
        # no output files, ever: no data-logging directive of a model or script writes into the working dir
        self.fdm.disable_output()
        if not self.fdm.load_model(aircraft):
            raise RuntimeError(f"JSBSim could not load aircraft {aircraft!r}")
        self.fdm.set_dt(dt)
        pm = self.fdm.get_property_manager()
        self._state_nodes = [pm.get_node(p.name, True) for p in STATE_PROPS]
        self._action_nodes = [pm.get_node(p.name, True) for p in ACTION_PROPS]
        # bound methods, looked up once (the per-step path calls them 12 times a step)
        self._state_getters = [n.get_double_value for n in self._state_nodes]
        self._action_setters = [n.set_double_value for n in self._action_nodes]
        self._run = self.fdm.run
        self._set_ic()
        self.fdm["propulsion/set-running"] = -1
        if not self.fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed")
        self._trim()
        self._capture_trim()
        for model in self._INERT_MODELS:
            self.fdm[f"simulation/models/{model}/enabled"] = 0
        self._restore_trim()
        self._trim_action = self.read_action()

    def _set_ic(self) -> None:
        ic = self.initial
        self.fdm["ic/h-sl-ft"] = ic.altitude_m * M_TO_FT
        self.fdm["ic/vt-fps"] = ic.airspeed_mps * M_TO_FT
        self.fdm["ic/psi-true-deg"] = ic.heading_deg
        self.fdm["ic/gamma-deg"] = 0.0
        self.fdm["ic/phi-deg"] = 0.0

    def _trim(self) -> None:
        self.fdm.do_trim(1)  # full trim

    # the trim's solution: the attitude and body velocities it found, and its commands
    _TRIM_IC = (("ic/phi-rad", "attitude/phi-rad"), ("ic/theta-rad", "attitude/theta-rad"),
                ("ic/psi-true-rad", "attitude/psi-rad"), ("ic/u-fps", "velocities/u-fps"),
                ("ic/v-fps", "velocities/v-fps"), ("ic/w-fps", "velocities/w-fps"))  # fmt: skip
    _TRIM_COMMANDS = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
                      "fcs/pitch-trim-cmd-norm", "fcs/throttle-cmd-norm")  # fmt: skip
    _INERT_MODELS = ("FGGroundReactions", "FGExternalReactions", "FGBuoyantForces", "FGInput")
    """JSBSim models switched off after the trim: they add nothing in the air (no gear contact,
    no external or buoyant forces, no socket input; trajectories are bit-identical without them)
    and each costs time every step. An episode ends at altitude 0 m, so the gear is missed only
    in the last steps before a crash."""
    _SETTLE_PASSES = 10
    """initialisation passes in trim mode per restore: 1 leaves the pitch channel unsettled, and
    below 8 the previous episode still shows in the last bits of the aerodynamic rates"""

    def _capture_trim(self) -> None:
        """Make the freshly trimmed state the initial condition that every reset restores."""
        fdm = self.fdm
        solution = [(ic, fdm[prop]) for ic, prop in self._TRIM_IC]  # read all before writing any
        for ic, value in solution:  # attitude first: the body velocities are set in its frame
            fdm[ic] = value
        self._commands = [(name, fdm[name]) for name in self._TRIM_COMMANDS]

    def _restore_trim(self) -> None:
        fdm = self.fdm
        fdm.reset_to_initial_conditions(0)
        for name, value in self._commands:
            fdm[name] = value
        fdm["propulsion/set-running"] = -1
        fdm.set_trim_status(True)
        try:
            for _ in range(self._SETTLE_PASSES):
                fdm.run_ic()
        finally:
            fdm.set_trim_status(False)

    @property
    def trim_action(self) -> np.ndarray:
        return self._trim_action.copy()

    def read_action(self) -> np.ndarray:
        return np.array([n.get_double_value() for n in self._action_nodes], dtype=np.float64)

    def reset(self) -> np.ndarray:
        self._restore_trim()
        return self.state()

    def reset_values(self) -> list[float]:
        """:meth:`reset`, with the state as a list of 8 floats (the env's path)."""
        self._restore_trim()
        return self.state_values()

    def state(self) -> np.ndarray:
        return np.array(self.state_values(), dtype=np.float64)

    def state_values(self) -> list[float]:
        """The state vector as a list of 8 plain floats (the same numbers as :meth:`state`)."""
        g = self._state_getters
        phi, theta, psi, vt, gamma, psi_gt, p, h = g[0](), g[1](), g[2](), g[3](), g[4](), g[5](), g[6](), g[7]()
        return [
            phi * _RAD,
            theta * _RAD,
            (psi * _RAD + 180.0) % 360.0 - 180.0,
            vt * FT_TO_M,
            gamma * _RAD,
            (psi_gt * _RAD + 180.0) % 360.0 - 180.0,
            p * _RAD,
            h,
        ]

    def step(self, action: np.ndarray) -> np.ndarray:
        a0, a1, a2, a3 = (float(value) for value in action)
        return np.array(self.step_values(a0, a1, a2, a3), dtype=np.float64)

    def step_values(self, aileron: float, elevator: float, rudder: float, throttle: float) -> list[float]:
        """:meth:`step` on the 4 commands as plain floats, with the state as a list of 8 floats.

        The env's per-step path: no arrays built, the same numbers as :meth:`step`.
        """
        set_a, set_e, set_r, set_t = self._action_setters
        set_a(aileron)
        set_e(elevator)
        set_r(rudder)
        set_t(throttle)
        run = self._run
        for _ in range(self.substeps):
            run()
        return self.state_values()

    def get(self, name: str) -> float:
        """Read any JSBSim property (for diagnostics and tests)."""
        return float(self.fdm[name])

    def set(self, name: str, value: float) -> None:
        """Write any JSBSim property (for diagnostics and tests)."""
        self.fdm[name] = value
