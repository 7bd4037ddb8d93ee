"""Every simulated vehicle of the process without its sockets: world, firmware, commanders.

:meth:`Fleet.advance_to` steps the physics at the physics rate (one numpy step for all
vehicles) and, every outer period, runs the land detector, each vehicle's commander and
navigator, and the position loop. Simulated time comes from the :class:`SimClock`; nothing here
waits or does I/O.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ftf_offboard.laws import AttitudeGains, ObserverGains
from ftf_offboard.model import QuadrotorParams
from ftf_offboard.sim.clock import MICROSECONDS_PER_SECOND, SimClock
from ftf_offboard.sim.commander import Commander
from ftf_offboard.sim.firmware import (
    KIND_ATTITUDE,
    KIND_POSITION,
    KIND_RATES,
    AttitudeLoop,
    AttitudeLoopGains,
    PositionGains,
    Setpoints,
    group_rows,
    position_control,
)
from ftf_offboard.sim.navigator import Navigator
from ftf_offboard.sim.params import DISTURBANCE_AMPLITUDE_PARAMS, ParameterTable
from ftf_offboard.sim.physics import FleetDynamics, thrust_force

OUTER_RATE_HZ = 100
"""Rate of the land detector, commander, navigator and position loop, Hz (PX4's position
controller runs at the estimator's 50–100 Hz)."""


def attitude_loop_gains(params: ParameterTable) -> AttitudeLoopGains:
    """The attitude-loop constants a parameter table asks for."""
    return AttitudeLoopGains(
        attitude=AttitudeGains(
            ap=params["FTF_ATT_AP"], ad=params["FTF_ATT_AD"], beta1=params["FTF_ATT_BETA1"],
            beta1_prime=params["FTF_ATT_BETA1P"],
        ),
        observer=ObserverGains(
            rho1=params["FTF_OBS_RHO1"], rho2=params["FTF_OBS_RHO2"], rho3=params["FTF_OBS_RHO3"],
            alpha=params["FTF_OBS_ALPHA"],
        ),
        differentiator_tc_s=params["FTF_DIFF_TC"],
        tau_max=params["SIM_TAU_MAX"],
        rate_max_radps=(
            math.radians(params["MC_ROLLRATE_MAX"]), math.radians(params["MC_PITCHRATE_MAX"]),
            math.radians(params["MC_YAWRATE_MAX"]),
        ),
    )


def position_gains(params: ParameterTable) -> PositionGains:
    """The position-loop gains and limits a parameter table asks for."""
    return PositionGains(
        xy_p=params["MPC_XY_P"], z_p=params["MPC_Z_P"], xy_vel_p=params["MPC_XY_VEL_P_ACC"],
        z_vel_p=params["MPC_Z_VEL_P_ACC"], xy_vel_max_mps=params["MPC_XY_VEL_MAX"],
        tilt_max_rad=math.radians(params["MPC_TILTMAX_AIR"]), hover_thrust=params["MPC_THR_HOVER"],
    )


class Fleet:
    """n simulated quadrotors sharing one clock.

    Attributes:
        clock: simulated time.
        dynamics: the rigid bodies and their world.
        attitude_loop: the paper's attitude controller of every vehicle.
        setpoints: what each vehicle's navigator asks the controllers for.
        params, commanders, navigators: per vehicle.
        origins_enu: ``(n, 3)`` each vehicle's local origin (its start point) in the world frame.
        landed: ``(n,)`` land detector output.
        last_setpoint_s: ``(n,)`` simulated time of each vehicle's last offboard setpoint (−inf: never).
        thrust_command: ``(n,)`` normalized thrust the controllers ask for (before the motors).
    """

    def __init__(
        self,
        initial_positions_enu: np.ndarray,
        system_ids: Sequence[int],
        param_overrides: Mapping[str, float],
        clock: SimClock,
        model: QuadrotorParams | None = None,
    ) -> None:
        n = len(initial_positions_enu)
        self.clock = clock
        self.model = model or QuadrotorParams()
        self.dynamics = FleetDynamics(initial_positions_enu, self.model)
        self.origins_enu = np.array(initial_positions_enu, dtype=float).reshape(n, 3)
        self.params = [ParameterTable(param_overrides, sid) for sid in system_ids]
        self.commanders = [Commander(p) for p in self.params]
        self.navigators = [Navigator(i, self.origins_enu[i], self.params[i]) for i in range(n)]
        self.setpoints = Setpoints(n)
        self.attitude_loop = AttitudeLoop(self.dynamics.state, self.model, [attitude_loop_gains(p) for p in self.params])
        self.landed = np.ones(n, dtype=bool)
        self._contact_since_s = np.full(n, -math.inf)
        self.last_setpoint_s = np.full(n, -math.inf)
        self.thrust_command = np.zeros(n)
        self.motors_on = np.zeros(n, dtype=bool)
        self._outer_us = MICROSECONDS_PER_SECOND // OUTER_RATE_HZ
        if self._outer_us % clock.step_us:
            raise ValueError(f"physics step {clock.step_us} µs must divide the outer period {self._outer_us} µs")
        for i in range(n):
            self.refresh_params(i)

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return self.dynamics.n

    def refresh_params(self, vehicle: int) -> None:
        """Re-read vehicle ``vehicle``'s parameters into the arrays the loops use."""
        params = self.params
        self._hover = np.array([p["MPC_THR_HOVER"] for p in params])
        self._land_trigger_s = np.array([p["LNDMC_TRIG_TIME"] for p in params])
        self._offboard_timeout_s = np.array([p["COM_OF_LOSS_T"] for p in params])
        self._position_groups = group_rows([position_gains(p) for p in params])
        self.attitude_loop.set_gains([attitude_loop_gains(p) for p in params])
        table = params[vehicle]
        self.dynamics.set_disturbance_amplitudes(vehicle, [table[name] for name in DISTURBANCE_AMPLITUDE_PARAMS])

    def streaming(self) -> np.ndarray:
        """``(n,)`` True where the offboard signal is fresh (last setpoint within COM_OF_LOSS_T)."""
        return (self.clock.now_s - self.last_setpoint_s) <= self._offboard_timeout_s

    def advance_to(self, until_us: int) -> None:
        """Step the world and the firmware up to simulated time ``until_us`` (whole physics steps)."""
        clock = self.clock
        step_us = clock.step_us
        dt_s = step_us / MICROSECONDS_PER_SECOND
        while clock.now_us + step_us <= until_us:
            if clock.now_us % self._outer_us == 0:
                self._outer_tick()
            next_outer = (clock.now_us // self._outer_us + 1) * self._outer_us
            steps = (min(next_outer, until_us) - clock.now_us) // step_us
            if self._all_at_rest():
                clock.now_us += steps * step_us
                continue
            for _ in range(steps):
                self._physics_step(dt_s)
                clock.now_us += step_us

    def _all_at_rest(self) -> bool:
        """Every vehicle disarmed and on its ground: a physics step would change nothing (gravity
        is met by the ground, rates are zeroed), so the steps are skipped."""
        return not self.motors_on.any() and bool(self.dynamics.in_contact.all())

    def _physics_step(self, dt_s: float) -> None:
        dynamics, loop = self.dynamics, self.attitude_loop
        tau = loop.step(dynamics.state, self.motors_on, dt_s)
        thrust_n = thrust_force(self.thrust_command, self.model.mass, self.model.g, self._hover)
        thrust_n[~self.motors_on] = 0.0
        dynamics.step(thrust_n, tau, self.clock.now_s, dt_s)
        resting = dynamics.in_contact | ~self.motors_on
        if resting.any():
            loop.reset(resting, dynamics.state)

    def _outer_tick(self) -> None:
        now_s = self.clock.now_s
        state = self.dynamics.state
        contact = self.dynamics.in_contact
        self._contact_since_s = np.where(contact, np.minimum(self._contact_since_s, now_s), math.inf)
        self.landed = contact & (now_s - self._contact_since_s >= self._land_trigger_s)
        streaming = self.streaming()
        positions, euler = state.positions, state.euler
        for i, (commander, navigator) in enumerate(zip(self.commanders, self.navigators)):
            landed = bool(self.landed[i])
            commander.update(now_s, bool(streaming[i]), landed)
            navigator.update(commander, self.setpoints, positions[i], euler[i], landed)
        self.motors_on = np.array([c.armed and not c.terminated for c in self.commanders])
        self._compute_attitude_setpoints()

    def _compute_attitude_setpoints(self) -> None:
        sp, state = self.setpoints, self.dynamics.state
        desired = np.zeros((self.n, 3))
        desired[:, 2] = state.euler[:, 2]
        thrust = np.zeros(self.n)
        attitude_rows = sp.kind == KIND_ATTITUDE
        desired[attitude_rows] = sp.attitude[attitude_rows]
        thrust[attitude_rows] = sp.thrust[attitude_rows]
        rate_rows = sp.kind == KIND_RATES
        if rate_rows.any():
            sp.attitude[rate_rows] += sp.body_rates_flu[rate_rows] / OUTER_RATE_HZ
            desired[rate_rows] = sp.attitude[rate_rows]
            thrust[rate_rows] = sp.thrust[rate_rows]
        position_rows = sp.kind == KIND_POSITION
        if position_rows.any():
            for gains, rows in self._position_groups:
                selected = rows[position_rows[rows]]
                if len(selected):
                    desired[selected], thrust[selected] = position_control(
                        state, selected, sp, gains, self.model  # type: ignore[arg-type]
                    )
        self.attitude_loop.set_desired(desired, state.euler[:, 2])
        self.thrust_command = thrust

    def is_streaming(self, vehicle: int) -> bool:
        """True while ``vehicle``'s offboard signal is fresh (see :meth:`streaming`)."""
        return self.clock.now_s - self.last_setpoint_s[vehicle] <= self._offboard_timeout_s[vehicle]

    def record_setpoint(self, vehicle: int) -> None:
        """An offboard setpoint for ``vehicle`` arrived now (proof of life, in any mode)."""
        self.last_setpoint_s[vehicle] = self.clock.now_s
