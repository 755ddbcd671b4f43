"""The JSBSim properties the environment reads and writes, as a typed table.

Every observation and action channel of :class:`gcpo.envs.VelocityVectorControlEnv` is one
row here, with its unit and the bounds that the gymnasium spaces are derived from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FT_TO_M = 0.3048
"""feet to metres"""
M_TO_FT = 1.0 / FT_TO_M
"""metres to feet"""


@dataclass(frozen=True)
class Prop:
    """One JSBSim property, with what it means and its bounds in the unit the env exposes."""

    name: str
    """JSBSim property path"""
    description: str
    """meaning and unit as exposed by the env"""
    low: float
    """lower bound of the exposed value"""
    high: float
    """upper bound of the exposed value"""


# --- state, in the order of the ``observation`` vector (units as exposed, not JSBSim's) ---
ROLL = Prop("attitude/phi-rad", "roll phi [deg]", -180.0, 180.0)
PITCH = Prop("attitude/theta-rad", "pitch theta [deg]", -90.0, 90.0)
YAW = Prop("attitude/psi-rad", "yaw psi [deg], wrapped to [-180, 180)", -180.0, 180.0)
AIRSPEED = Prop("velocities/vt-fps", "true airspeed v [m/s]", 0.0, 1000.0)
PATH_ELEVATION = Prop("flight-path/gamma-rad", "flight-path elevation mu [deg]", -90.0, 90.0)
PATH_AZIMUTH = Prop(
    "flight-path/psi-gt-rad", "flight-path azimuth chi [deg], wrapped to [-180, 180)", -180.0, 180.0
)
ROLL_RATE = Prop("velocities/p-rad_sec", "roll rate p [deg/s]", -720.0, 720.0)
ALTITUDE = Prop("position/h-sl-meters", "altitude above sea level h [m]", -1000.0, 30000.0)

STATE_PROPS: tuple[Prop, ...] = (
    ROLL,
    PITCH,
    YAW,
    AIRSPEED,
    PATH_ELEVATION,
    PATH_AZIMUTH,
    ROLL_RATE,
    ALTITUDE,
)
"""the ``observation`` vector, in order"""

# --- actions: normalised commands into the F-16's own flight-control system ---
AILERON = Prop("fcs/aileron-cmd-norm", "aileron command (+-1 ~ +-pi rad/s roll rate)", -1.0, 1.0)
ELEVATOR = Prop(
    "fcs/elevator-cmd-norm",
    "elevator command, added to the trim (-1 ~ 10 deg/s pitch-up rate at 200 m/s)",
    -1.0,
    1.0,
)
RUDDER = Prop("fcs/rudder-cmd-norm", "rudder command", -1.0, 1.0)
THROTTLE = Prop(
    "fcs/throttle-cmd-norm", "throttle command (0.5 = full military power, 1 = full afterburner)", 0.0, 1.0
)
ACTION_PROPS: tuple[Prop, ...] = (AILERON, ELEVATOR, RUDDER, THROTTLE)

STATE_LOW = np.array([p.low for p in STATE_PROPS], dtype=np.float32)
STATE_HIGH = np.array([p.high for p in STATE_PROPS], dtype=np.float32)
ACTION_LOW = np.array([p.low for p in ACTION_PROPS], dtype=np.float32)
ACTION_HIGH = np.array([p.high for p in ACTION_PROPS], dtype=np.float32)
