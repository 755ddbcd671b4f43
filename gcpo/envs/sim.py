"""A thin, fast wrapper around JSBSim's F-16, and the protocol the env needs from a simulator.

The model is loaded once per simulator; every reset afterwards is an *exact* reset
(``reset_to_initial_conditions`` + engine restart + trim), which is bit-identical to a freshly
loaded and trimmed model and costs ~6-8 ms instead of a full load. Property reads and writes
go through cached ``FGPropertyNode`` handles rather than string lookups.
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
    """Where every episode starts (REFERENCE: 5000 m, 200 m/s, level, heading 0, trimmed)."""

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
        # no output files, ever (the reference env writes a trace into the working directory)
        self.fdm.disable_output()
        if not self.fdm.load_model(aircraft):
            raise RuntimeError(f"JSBSim could not load aircraft {aircraft!r}")
        self.fdm.set_dt(dt)
        pm = self.fdm.get_property_manager()
        self._state_nodes = [pm.get_node(p.name, True) for p in STATE_PROPS]
        self._action_nodes = [pm.get_node(p.name, True) for p in ACTION_PROPS]
        self._set_ic()
        self.fdm["propulsion/set-running"] = -1
        if not self.fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed")
        self._trim()
        self._trim_action = self.read_action()
        self._first_reset = True

    def _set_ic(self) -> None:
        ic = self.initial
        self.fdm["ic/h-sl-ft"] = ic.altitude_m * M_TO_FT
        self.fdm["ic/vt-fps"] = ic.airspeed_mps * M_TO_FT
        self.fdm["ic/psi-true-deg"] = ic.heading_deg
        self.fdm["ic/gamma-deg"] = 0.0
        self.fdm["ic/phi-deg"] = 0.0

    def _trim(self) -> None:
        self.fdm.do_trim(1)  # full longitudinal trim

    @property
    def trim_action(self) -> np.ndarray:
        return self._trim_action.copy()

    def read_action(self) -> np.ndarray:
        return np.array([n.get_double_value() for n in self._action_nodes], dtype=np.float64)

    def reset(self) -> np.ndarray:
        if self._first_reset:
            # the constructor left the model freshly trimmed: nothing to do
            self._first_reset = False
        else:
            self.fdm.reset_to_initial_conditions(0)
            self.fdm["propulsion/set-running"] = -1
            self._trim()
        return self.state()

    def state(self) -> np.ndarray:
        n = self._state_nodes
        phi, theta, psi, vt, gamma, psi_gt, p, h = (x.get_double_value() for x in n)
        return np.array(
            [
                phi * _RAD,
                theta * _RAD,
                (psi * _RAD + 180.0) % 360.0 - 180.0,
                vt * FT_TO_M,
                gamma * _RAD,
                (psi_gt * _RAD + 180.0) % 360.0 - 180.0,
                p * _RAD,
                h,
            ],
            dtype=np.float64,
        )

    def step(self, action: np.ndarray) -> np.ndarray:
        for node, value in zip(self._action_nodes, action):
            node.set_double_value(float(value))
        run = self.fdm.run
        for _ in range(self.substeps):
            run()
        return self.state()

    def get(self, name: str) -> float:
        """Read any JSBSim property (for diagnostics and tests)."""
        return float(self.fdm[name])

    def set(self, name: str, value: float) -> None:
        """Write any JSBSim property (for diagnostics and tests)."""
        self.fdm[name] = value
