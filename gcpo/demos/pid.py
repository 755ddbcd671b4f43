"""Hand-written demonstrators that fly the VVC environment through its own action interface.

Both controllers read only the environment's ``Dict`` observation (``observation`` =
``(phi, theta, psi, v, mu, chi, p, h)`` in deg, m/s, deg/s, m, and ``desired_goal`` =
``(v_g, mu_g, chi_g)``) and return the four commands a policy returns (aileron, elevator,
rudder, throttle in ``Box([-1, -1, -1, 0], [1, 1, 1, 1])``), so behavioural cloning can imitate
their trajectories one to one. They are deterministic: the same goal and the same observations
give the same actions. Their only memory is their integrators and mode flags, cleared by
:meth:`Demonstrator.reset`.

The response of the F-16's fly-by-wire to the commands that the controllers assume (at the
env's start condition; the constants and tables below encode it):

- aileron: a roll-rate command, ``+-1`` ~ ``+-180`` deg/s (less near Mach 1); the controllers
  send ``p_cmd / 180``.
- elevator: a pitch-rate command on top of the trim. ``0`` holds the pitch rate at 0 (the FCS's
  integrator balances gravity in the aircraft's plane of symmetry); negative pulls. The steady
  rate is ``q ~ 10 deg/s * |e|^0.75`` (``-0.1`` -> 1.7 deg/s, ``-0.5`` -> 6 deg/s, ``-1`` ->
  9.5 deg/s at 200 m/s) after a lag of about 0.5 s; :func:`elevator_for_pitch_rate` inverts it.
  A full pull-up holds a radius of about 1050 m from 120 to 250 m/s (~11 deg/s at 200 m/s,
  ~14 deg/s at 250 m/s); above ~300 m/s the g limit binds.
- throttle: ``0.5`` full military power (~10.5 klb), ``1.0`` full afterburner (~21 klb, a
  thrust-to-weight ratio of about 1 for the 9.4 t aircraft); :func:`thrust_ratio` and
  :func:`throttle_for_thrust_ratio` interpolate the thrust table.

Two demonstrators (:data:`DEMONSTRATORS`, built by :func:`make_demonstrator`):

``classic`` (:class:`ClassicPID`, gains :class:`ClassicGains`)
    A textbook cascade of three decoupled loops::

        speed:       e_v = v_g - v
                     throttle = trim + k_ff_mu sin(mu_g) + kp_v e_v + ki_v int(e_v)         in [0, 1]
        path angle:  e_mu = mu_g - mu
                     mu_dot_cmd = kp_mu e_mu + ki_mu int(e_mu)                 |.| <= mu_rate_max
                     q_cmd = mu_dot_cmd cos(phi) + (g / v) sin(phi) tan(phi)   (level-turn pull)
                     elevator = elevator_for_pitch_rate(q_cmd)
        track:       e_chi = wrap(chi_g - chi)
                     phi_cmd = kp_chi e_chi + ki_chi int(e_chi)                    |.| <= phi_max
                     p_cmd = kp_phi (phi_cmd - phi) - kd_p p                         |.| <= p_max
                     aileron = p_cmd / 180
        rudder = 0 (the FCS's yaw damper coordinates the turns)

    Every integrator integrates conditionally (anti-windup against the fly-by-wire and actuator
    limits): it is frozen while its loop's output is saturated (throttle at 0 or 1, flight-path
    rate at ``mu_rate_max`` or elevator at the FCS's limit, bank at ``phi_max``) in the direction
    its error would push it further, and its contribution is bounded by the loop's output range.
    It has no energy management: each loop acts on its own error, so a steep climb can run out
    of speed and a slow steep dive overspeed (what ``energy`` plans for).

``energy`` (:class:`EnergyPID`, gains :class:`EnergyGains`)
    Lift-vector steering straight at the goal direction, plus energy management.

    1. *Steering* towards a target direction ``w`` (the goal's, unless a zoom or bleed replaces
       its elevation). With the velocity direction ``u``, the angle ``theta = angle(u, w)`` and
       the unit vector ``e`` normal to ``u`` towards ``w``:

       - rotate the velocity at ``omega = min(k_dir theta, omega_max)`` about ``u x e``;
       - bank so that the lift line contains ``a_n = v omega_b e - g_perp``
         (``omega_b = min(k_bank theta, omega_max)``, ``g_perp`` gravity's part normal to
         ``u``): the roll error about ``u`` from the lift vector to ``a_n``, times ``kp_roll``,
         is the roll-rate command. Steep dives are entered inverted, reversals as a banked pull:
         the shortest rotation of the velocity vector in whatever plane it lies. Because
         ``k_bank < k_dir``, gravity keeps the wings level against small errors instead of the
         bank chasing them; below a rotation rate of ``q_bidir`` only the lift *line* is aligned
         (push rather than roll inverted), and the roll rate fades out when ``|a_n|`` is too
         small to define a direction;
       - pull the pitch rate ``q = omega (e . l)`` (``l``: the present lift direction; the FCS
         balances gravity in its own plane), through :func:`elevator_for_pitch_rate`.

    2. *Energy.* Predict the speed on arrival at the goal direction after a full pull along the
       great-circle arc (:meth:`EnergyPID.arrival`): the arc of radius
       ``R = max(v^2 / (v^2 / r_min + g (1 - e_up)), v / omega_pull)`` climbs
       ``dh = R (sin(mu) sin(theta) + e_up (1 - cos(theta)))`` in ``t_man = theta R / v``, so
       ``v_arr^2 = v^2 - 2 g dh``; thrust minus the pull's drag adds
       ``g (T/W - D_pull/W) t_man`` (``v_hi`` at full afterburner, ``v_lo`` at idle).

       - *steer* (default): the throttle closes ``v_g - v_arr`` over ``max(t_man, t_min)``
         with a feed-forward that blends from the pull's drag to the level drag plus
         ``sin(mu)`` near the goal direction, and a PI term there;
       - *zoom*: even full afterburner arrives too slow (``v_hi < v_g - zoom_margin``, a steep
         climb or a fast goal): full afterburner and dive to ``mu_zoom`` on the goal's track
         until ``v_hi > v_g + zoom_exit``, then pull up;
       - *bleed*: even idle arrives too fast (``v_lo > v_g + bleed_margin``, a slow steep dive
         or a slow goal): idle and climb at ``mu_bleed`` until ``v_lo < v_g - bleed_exit`` (or
         the speed falls to ``v_safe``), then dive.

       After a zoom or bleed has ended, starting that mode again needs ``rearm_margin`` more
       speed error: the manoeuvre is committed to, not undone by a small misprediction.
       Below ``v_safe`` it never climbs.

    Rudder 0, as in ``classic``. (``benchmarks/pid_success.py`` measures how many goals each
    demonstrator reaches, and in how many steps.)

Typical use (``classic`` takes the env's trimmed throttle; ``energy`` uses its thrust model)::

    env = VelocityVectorControlEnv("hard", "NMR", max_episode_steps=1200)
    demo = make_demonstrator("energy", trim_throttle=float(env.trim_action[3]))
    obs, _ = env.reset(seed=0, options={"goal": goal})
    demo.reset(goal)
    while True:
        obs, r, term, trunc, info = env.step(demo.act(obs))
        if term or trunc:
            break
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Protocol, runtime_checkable

import numpy as np

from gcpo.envs.props import ACTION_HIGH, ACTION_LOW

DEMONSTRATORS: tuple[str, ...] = ("classic", "energy")
"""the names :func:`make_demonstrator` knows (the one list of them: ``gcpo.config`` reads it)"""

TRIM_THROTTLE = 0.366
"""throttle that holds the env's start condition (5000 m, 200 m/s, level), as ``do_trim`` finds it"""

G = 9.80665
"""gravity [m/s^2]"""

ELEVATOR_MIN = -0.92
"""most negative (pull) elevator command that still changes the FCS input (trim -0.072 + cmd >= -1)"""
ELEVATOR_MAX = 0.51
"""most positive (push) elevator command that still changes the FCS input (trim -0.072 + cmd <= 0.44)"""

_R = math.pi / 180.0
_D = 180.0 / math.pi

# thrust [klb] against throttle command at 5000 m, ~200 m/s; the aircraft's weight
_THR_TABLE = (0.0, 0.1, 0.2, 0.3, 0.366, 0.45, 0.5, 0.6, 0.8, 1.0)
_THRUST_KLB = (-0.55, -0.12, 1.16, 3.31, 5.24, 8.34, 10.56, 12.55, 16.57, 20.62)
_WEIGHT_KLB = 20.63


def elevator_for_pitch_rate(q_deg: float) -> float:
    """Elevator command that makes the F-16's FCS hold the pitch rate ``q_deg`` [deg/s].

    The inverse of the steady response ``q = 10 deg/s * |e|^0.75 * sign(-e)``
    (negative elevator pulls), clipped to [:data:`ELEVATOR_MIN`, :data:`ELEVATOR_MAX`].
    """
    e = -math.copysign((min(abs(q_deg), 20.0) / 10.0) ** (4.0 / 3.0), q_deg)
    return min(max(e, ELEVATOR_MIN), ELEVATOR_MAX)


def thrust_ratio(throttle: float) -> float:
    """Thrust-to-weight ratio of the F-16 at ``throttle`` (the thrust table, at 5000 m, ~200 m/s)."""
    return float(np.interp(throttle, _THR_TABLE, _THRUST_KLB)) / _WEIGHT_KLB


def throttle_for_thrust_ratio(tw: float) -> float:
    """Throttle command in [0, 1] that gives the thrust-to-weight ratio ``tw`` (clipped)."""
    return float(np.interp(tw * _WEIGHT_KLB, _THRUST_KLB, _THR_TABLE))


def wrap180(angle_deg: float) -> float:
    """Wrap an angle in degrees to [-180, 180)."""
    return (angle_deg + 180.0) % 360.0 - 180.0


# small 3-vector helpers in plain math (act() runs once per env step: numpy is slower here)
def _direction(mu_deg: float, chi_deg: float) -> tuple[float, float, float]:
    """Unit velocity direction in north-east-down axes."""
    cm = math.cos(mu_deg * _R)
    return (cm * math.cos(chi_deg * _R), cm * math.sin(chi_deg * _R), -math.sin(mu_deg * _R))


def _lift_direction(phi_deg: float, theta_deg: float, psi_deg: float) -> tuple[float, float, float]:
    """The body's negative z axis (where the lift points) in north-east-down axes."""
    sf, cf = math.sin(phi_deg * _R), math.cos(phi_deg * _R)
    st, ct = math.sin(theta_deg * _R), math.cos(theta_deg * _R)
    sp, cp = math.sin(psi_deg * _R), math.cos(psi_deg * _R)
    return (-(cf * st * cp + sf * sp), -(cf * st * sp - sf * cp), -(cf * ct))


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b) -> tuple[float, float, float]:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _reject(a, u) -> tuple[float, float, float]:
    """The part of ``a`` normal to the unit vector ``u``."""
    k = _dot(a, u)
    return (a[0] - k * u[0], a[1] - k * u[1], a[2] - k * u[2])


def _unit(a, fallback) -> tuple[float, float, float]:
    n = _norm(a)
    return (a[0] / n, a[1] / n, a[2] / n) if n > 1e-9 else fallback


def _angle(u, w) -> float:
    """Angle [rad] between unit vectors (atan2 form: accurate near 0 and pi)."""
    return math.atan2(_norm(_cross(u, w)), _dot(u, w))


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _action(aileron: float, elevator: float, rudder: float, throttle: float) -> np.ndarray:
    a = np.array([aileron, elevator, rudder, throttle], dtype=np.float32)
    if not np.isfinite(a).all():
        raise FloatingPointError(f"demonstrator produced a non-finite action {a.tolist()} (non-finite observation?)")
    return np.clip(a, ACTION_LOW, ACTION_HIGH)


def _goal_of(obs: dict[str, np.ndarray], goal: np.ndarray | None) -> tuple[float, float, float]:
    """The goal an action is computed for: the observation's own ``desired_goal`` (what a policy
    sees), else the one given to ``reset``."""
    g = obs.get("desired_goal", goal)
    if g is None:
        raise ValueError("no goal: the observation has no 'desired_goal' and reset(goal) was not called")
    g = np.asarray(g, dtype=np.float64).reshape(-1)
    return float(g[0]), float(g[1]), float(g[2])


@runtime_checkable
class Demonstrator(Protocol):
    """A deterministic controller for :class:`gcpo.envs.VelocityVectorControlEnv`."""

    def reset(self, goal: np.ndarray) -> None:
        """Start a new episode towards ``goal = (v_g, mu_g, chi_g)``: clear all memory."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The float32 action ``(aileron, elevator, rudder, throttle)`` in the env's box for one
        observation dict (computed from it and the controller's own memory only)."""


class _Integrator:
    """A clamped integrator with conditional integration (anti-windup)."""

    __slots__ = ("value", "limit")

    def __init__(self, limit: float) -> None:
        self.value = 0.0
        self.limit = limit

    def update(self, error: float, dt: float, saturated_low: bool, saturated_high: bool) -> None:
        """Integrate ``error`` unless the loop output is saturated in the direction it would push."""
        if (error > 0 and saturated_high) or (error < 0 and saturated_low):
            return
        self.value = _clip(self.value + error * dt, -self.limit, self.limit)


# ---------------------------------------------------------------------------------------- classic
@dataclass(frozen=True)
class ClassicGains:
    """Gains and limits of the classic cascaded PID (:class:`ClassicPID`)."""

    kp_v: float = 0.1
    """throttle per m/s of speed error"""
    ki_v: float = 0.004
    """throttle per m/s*s of integrated speed error"""
    k_ff_mu: float = 0.6
    """throttle feed-forward per unit sin(mu_g) (a climb needs thrust, a dive less)"""
    kp_mu: float = 1.5
    """commanded flight-path rate [deg/s] per deg of flight-path angle error"""
    ki_mu: float = 0.08
    """commanded flight-path rate [deg/s] per deg*s of integrated flight-path angle error"""
    mu_rate_max: float = 8.0
    """largest commanded flight-path rate [deg/s]"""
    kp_chi: float = 4.0
    """bank-angle command [deg] per deg of track error"""
    ki_chi: float = 0.05
    """bank-angle command [deg] per deg*s of integrated track error"""
    phi_max: float = 60.0
    """largest commanded bank angle [deg]"""
    kp_phi: float = 3.0
    """roll-rate command [deg/s] per deg of bank-angle error"""
    kd_p: float = 0.2
    """roll-rate damping: subtracted roll-rate command per deg/s of measured roll rate"""
    p_max: float = 120.0
    """largest commanded roll rate [deg/s]"""


class ClassicPID:
    """The classic cascade: speed -> throttle PI, flight-path angle -> pitch rate -> elevator,
    track error -> bank angle -> aileron (roll loop on the bank error with roll-rate damping).

    See the module docstring for the loop equations and :class:`ClassicGains` for the gains.
    ``trim_throttle`` is the throttle that holds the start condition (``env.trim_action[3]``).
    """

    def __init__(self, gains: ClassicGains = ClassicGains(), *, dt: float = 0.1, trim_throttle: float | None = None):
        if not dt > 0:
            raise ValueError(f"dt={dt!r} must be > 0")
        self.gains = gains
        self.dt = float(dt)
        self.trim_throttle = TRIM_THROTTLE if trim_throttle is None else float(trim_throttle)
        self.reset(None)

    def reset(self, goal: np.ndarray | None) -> None:
        self._goal = None if goal is None else np.asarray(goal, dtype=np.float64).reshape(3).copy()
        k = self.gains
        # each integrator's contribution is bounded by its loop's output range
        self._iv = _Integrator(0.6 / max(k.ki_v, 1e-9))
        self._imu = _Integrator(k.mu_rate_max / max(k.ki_mu, 1e-9))
        self._ichi = _Integrator(k.phi_max / max(k.ki_chi, 1e-9))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        k = self.gains
        phi, theta, psi, v, mu, chi, p, h = (float(x) for x in obs["observation"])
        vg, mug, chig = _goal_of(obs, self._goal)
        dt = self.dt

        # speed -> throttle (PI around the trim throttle, plus a climb feed-forward)
        ev = vg - v
        thr_u = self.trim_throttle + k.k_ff_mu * math.sin(mug * _R) + k.kp_v * ev + k.ki_v * self._iv.value
        throttle = _clip(thr_u, 0.0, 1.0)
        self._iv.update(ev, dt, thr_u <= 0.0, thr_u >= 1.0)

        # flight-path angle -> pitch rate -> elevator
        emu = mug - mu
        mdot_u = k.kp_mu * emu + k.ki_mu * self._imu.value
        mdot = _clip(mdot_u, -k.mu_rate_max, k.mu_rate_max)
        phic = _clip(phi, -80.0, 80.0) * _R
        turn = (G / max(v, 50.0)) * math.sin(phic) * math.tan(phic) * _D  # pitch rate of a level turn
        q_cmd = mdot * math.cos(phi * _R) + turn
        elevator = elevator_for_pitch_rate(q_cmd)
        sat_hi = mdot_u >= k.mu_rate_max or elevator <= ELEVATOR_MIN  # pulling as hard as allowed
        sat_lo = mdot_u <= -k.mu_rate_max or elevator >= ELEVATOR_MAX
        self._imu.update(emu, dt, sat_lo, sat_hi)

        # track -> bank angle -> roll rate -> aileron
        echi = wrap180(chig - chi)
        phi_u = k.kp_chi * echi + k.ki_chi * self._ichi.value
        phi_cmd = _clip(phi_u, -k.phi_max, k.phi_max)
        self._ichi.update(echi, dt, phi_u <= -k.phi_max, phi_u >= k.phi_max)
        p_cmd = _clip(k.kp_phi * (phi_cmd - phi) - k.kd_p * p, -k.p_max, k.p_max)
        aileron = p_cmd / 180.0
        return _action(aileron, elevator, 0.0, throttle)


# ----------------------------------------------------------------------------------------- energy
@dataclass(frozen=True)
class EnergyGains:
    """Gains, limits and aircraft model of the energy-managed lift-vector controller (:class:`EnergyPID`)."""

    k_dir: float = 1.0
    """commanded rotation rate of the velocity vector [1/s] per radian of direction error"""
    omega_max: float = 12.0
    """largest commanded rotation rate of the velocity vector [deg/s]"""
    k_bank: float = 0.3
    """rotation rate [1/s] per radian of direction error that the bank angle is chosen for (< k_dir)"""
    kp_roll: float = 4.0
    """roll-rate command [deg/s] per deg of roll error (lift vector to wanted lift)"""
    kd_p: float = 0.0
    """roll-rate damping: subtracted roll-rate command per deg/s of measured roll rate"""
    p_max: float = 180.0
    """largest commanded roll rate [deg/s]"""
    a_roll: float = 3.0
    """wanted normal acceleration [m/s^2] below which the roll-rate limit fades to 0 (no direction to roll to)"""
    q_push_min: float = -4.0
    """most negative (pushing) pitch-rate command [deg/s]"""
    q_bidir: float = 4.0
    """below this commanded rotation rate [deg/s] align the lift line, not the lift (push, don't roll over)"""
    r_min: float = 1050.0
    """radius [m] of a full vertical pull-up at moderate speed (the FCS holds it from 120 to 250 m/s)"""
    omega_pull: float = 13.0
    """rotation rate [deg/s] of a full pull at high speed, where the g limit and not r_min binds"""
    drag_cruise: float = 0.25
    """drag-to-weight ratio in 1 g flight at 200 m/s (scales with v^2)"""
    drag_pull: float = 0.8
    """drag-to-weight ratio during a full pull at 200 m/s (scales with v^2 below, v above 200 m/s)"""
    kp_v: float = 0.03
    """thrust-to-weight per m/s of arrival-speed error"""
    ki_v: float = 0.004
    """thrust-to-weight per m/s*s of integrated speed error (near the goal direction only)"""
    t_min: float = 3.0
    """shortest horizon [s] over which the throttle closes the arrival-speed error"""
    blend_angle: float = 30.0
    """direction error [deg] below which the throttle feed-forward blends from the pull to straight flight"""
    i_angle: float = 20.0
    """direction error [deg] below which the speed integrator runs"""
    zoom_margin: float = 0.0
    """arrival-speed deficit [m/s] at full throttle that starts a zoom (gain speed before climbing)"""
    zoom_exit: float = 0.0
    """arrival-speed surplus [m/s] at full throttle that ends a zoom"""
    mu_zoom: float = -30.0
    """flight-path angle [deg] dived at while zooming (gaining speed)"""
    bleed_margin: float = 5.0
    """arrival-speed surplus [m/s] at idle that starts a bleed (lose speed before diving)"""
    bleed_exit: float = 0.0
    """arrival-speed deficit [m/s] at idle that ends a bleed"""
    mu_bleed: float = 30.0
    """flight-path angle [deg] climbed at while bleeding (losing speed)"""
    end_angle: float = 5.0
    """direction error [deg] below which a zoom or bleed ends in any case"""
    rearm_margin: float = 20.0
    """extra speed error [m/s] it takes to start a zoom (bleed) again after one has ended"""
    v_safe: float = 70.0
    """below this speed [m/s] never climb, and end a bleed"""
    integrator_limit: float = 20.0
    """bound on the speed integrator [m/s*s]"""


class EnergyPID:
    """Lift-vector steering straight at the goal direction, with zoom / bleed energy management.

    See the module docstring for the control law and :class:`EnergyGains` for the gains and the
    aircraft model. ``mode`` says what it is doing: ``"steer"``, ``"zoom"`` or ``"bleed"``.
    ``trim_throttle`` is accepted for a uniform interface and unused: the throttle comes from
    the thrust model (:func:`throttle_for_thrust_ratio`).
    """

    def __init__(self, gains: EnergyGains = EnergyGains(), *, dt: float = 0.1, trim_throttle: float | None = None):
        if not dt > 0:
            raise ValueError(f"dt={dt!r} must be > 0")
        self.gains = gains
        self.dt = float(dt)
        self.trim_throttle = TRIM_THROTTLE if trim_throttle is None else float(trim_throttle)
        self._tw_lo = thrust_ratio(0.0)
        self._tw_hi = thrust_ratio(1.0)
        self.reset(None)

    def reset(self, goal: np.ndarray | None) -> None:
        self._goal = None if goal is None else np.asarray(goal, dtype=np.float64).reshape(3).copy()
        self._iv = _Integrator(self.gains.integrator_limit)
        self.mode = "steer"
        self._rearm = {"zoom": 0.0, "bleed": 0.0}
        self._roll_sign = 1.0

    # -- the aircraft model behind the energy management
    def drag_ratio(self, v: float) -> float:
        """Drag-to-weight ratio in 1 g flight at speed ``v`` [m/s]."""
        return self.gains.drag_cruise * (v / 200.0) ** 2

    def pull_drag_ratio(self, v: float) -> float:
        """Mean drag-to-weight ratio during a full pull that starts at speed ``v`` [m/s]."""
        x = v / 200.0
        return self.gains.drag_pull * (x * x if x < 1.0 else x)

    def arrival(self, v: float, mu: float, chi: float, mug: float, chig: float) -> tuple[float, float, float]:
        """Predict a full pull from direction ``(mu, chi)`` to ``(mug, chig)`` [deg] at speed ``v``.

        Returns ``(v_arr, theta, t_man)``: the speed on arrival from gravity alone (the height
        the arc gains or loses), the angle to turn [rad] and the time the pull takes [s].
        """
        k = self.gains
        u = _direction(mu, chi)
        w = _direction(mug, chig)
        th = _angle(u, w)
        ep = _reject(w, u)
        n = _norm(ep)
        e_up = -ep[2] / n if n > 1e-9 else 0.0
        # the full pull-up holds r_min against gravity (e_up = 1); gravity helps a pull that turns
        # the velocity down: net normal acceleration v^2 / r_min + g (1 - e_up)
        radius = max(v * v / (v * v / k.r_min + G * (1.0 - e_up)), v / (k.omega_pull * _R))
        dh = radius * (math.sin(mu * _R) * math.sin(th) + e_up * (1.0 - math.cos(th)))
        v_arr = math.sqrt(max(v * v - 2.0 * G * dh, 0.0))
        t_man = th * radius / max(0.5 * (v + v_arr), 30.0)
        return v_arr, th, t_man

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        k = self.gains
        phi, theta, psi, v, mu, chi, p, h = (float(x) for x in obs["observation"])
        vg, mug, chig = _goal_of(obs, self._goal)
        tw_lo, tw_hi = self._tw_lo, self._tw_hi

        # ---- energy management: the mode, the target direction and the throttle
        v_arr, th, t_man = self.arrival(v, mu, chi, mug, chig)
        dw_pull = self.pull_drag_ratio(v)
        v_hi = v_arr + G * (tw_hi - dw_pull) * t_man  # arrival at full afterburner
        v_lo = v_arr + G * (tw_lo - dw_pull) * t_man  # arrival at idle
        done = th < k.end_angle * _R
        if (self.mode == "zoom" and (v_hi > vg + k.zoom_exit or done)) or (
            self.mode == "bleed" and (v_lo < vg - k.bleed_exit or done or v < k.v_safe)
        ):
            self._rearm[self.mode] = k.rearm_margin  # committed: do not undo the manoeuvre lightly
            self.mode = "steer"
        if self.mode == "steer":
            if v_hi < vg - k.zoom_margin - self._rearm["zoom"]:
                self.mode = "zoom"
            elif v_lo > vg + k.bleed_margin + self._rearm["bleed"] and v > k.v_safe:
                self.mode = "bleed"

        mu_t = mug
        if self.mode == "zoom":
            mu_t = min(mug, k.mu_zoom)
            tw_u = tw_hi
        elif self.mode == "bleed":
            mu_t = max(mug, k.mu_bleed)
            tw_u = tw_lo
        else:
            # close the arrival-speed error over the manoeuvre's remaining time; the feed-forward
            # blends from the pull's drag to the straight flight's drag plus gravity along the path
            s = _clip(th / (k.blend_angle * _R), 0.0, 1.0)
            tw_ff = s * dw_pull + (1.0 - s) * (self.drag_ratio(v) + math.sin(mu * _R))
            ev = vg - (v_arr + G * (tw_ff - dw_pull) * t_man * s)
            tw_u = tw_ff + ev / (G * max(t_man, k.t_min)) + k.kp_v * ev + k.ki_v * self._iv.value
            if th < k.i_angle * _R:
                self._iv.update(ev, self.dt, tw_u <= tw_lo, tw_u >= tw_hi)
        if v < k.v_safe and mu_t > 0.0:
            mu_t = 0.0
        throttle = throttle_for_thrust_ratio(tw_u)

        # ---- lift-vector steering towards (mu_t, chi_g)
        u = _direction(mu, chi)
        w = _direction(mu_t, chig)
        ang = _angle(u, w)
        lp = _unit(_reject(_lift_direction(phi, theta, psi), u), (0.0, 0.0, -1.0))
        e = _unit(_reject(w, u), lp)  # aligned or exactly opposite: pull through the lift
        omega = min(k.k_dir * ang, k.omega_max * _R)
        omega_b = min(k.k_bank * ang, k.omega_max * _R)
        gp = _reject((0.0, 0.0, G), u)
        vv = max(v, 30.0)
        a_n = (vv * omega_b * e[0] - gp[0], vv * omega_b * e[1] - gp[1], vv * omega_b * e[2] - gp[2])
        roll_err = math.atan2(_dot(u, _cross(lp, a_n)), _dot(lp, a_n)) * _D
        if omega * _D < k.q_bidir:
            # a small correction: the lift line matters, not its sense (push instead of rolling over)
            roll_err = wrap180(2.0 * roll_err) / 2.0
        elif abs(roll_err) > 170.0:
            # nearly opposite to the wanted lift: keep rolling the way we started
            roll_err = math.copysign(abs(roll_err), self._roll_sign)
        if abs(roll_err) <= 170.0:
            self._roll_sign = 1.0 if roll_err >= 0.0 else -1.0
        # the wanted lift's direction is meaningless when it is tiny: fade the roll rate out
        p_lim = k.p_max * min(_norm(a_n) / k.a_roll, 1.0)
        p_cmd = _clip(k.kp_roll * roll_err - k.kd_p * p, -p_lim, p_lim)
        aileron = p_cmd / 180.0

        q_cmd = max(omega * _dot(e, lp) * _D, k.q_push_min)
        elevator = elevator_for_pitch_rate(q_cmd)
        return _action(aileron, elevator, 0.0, throttle)


# ---------------------------------------------------------------------------------------- factory
_CLASSES = {"classic": (ClassicPID, ClassicGains), "energy": (EnergyPID, EnergyGains)}


def make_demonstrator(name: str, *, dt: float = 0.1, trim_throttle: float | None = None, **gains) -> Demonstrator:
    """Build the demonstrator ``name`` (one of :data:`DEMONSTRATORS`).

    ``dt`` is the control period [s] (the env's 0.1 s), ``trim_throttle`` the env's trimmed
    throttle (``env.trim_action[3]``; default :data:`TRIM_THROTTLE`), and ``gains`` override
    fields of :class:`ClassicGains` / :class:`EnergyGains` by name.
    """
    if name not in _CLASSES:
        raise ValueError(f"unknown demonstrator {name!r}; allowed: {list(DEMONSTRATORS)}")
    cls, gcls = _CLASSES[name]
    allowed = {f.name for f in fields(gcls)}
    bad = sorted(set(gains) - allowed)
    if bad:
        raise ValueError(f"unknown gains {bad} for demonstrator {name!r}; allowed: {sorted(allowed)}")
    return cls(replace(gcls(), **gains), dt=dt, trim_throttle=trim_throttle)


__all__ = [
    "DEMONSTRATORS",
    "ELEVATOR_MAX",
    "ELEVATOR_MIN",
    "G",
    "TRIM_THROTTLE",
    "ClassicGains",
    "ClassicPID",
    "Demonstrator",
    "EnergyGains",
    "EnergyPID",
    "elevator_for_pitch_rate",
    "make_demonstrator",
    "throttle_for_thrust_ratio",
    "thrust_ratio",
    "wrap180",
]
