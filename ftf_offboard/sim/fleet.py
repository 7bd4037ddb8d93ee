"""Every simulated vehicle of the process without its sockets: world, firmware, commanders.

:meth:`Fleet.advance_to` steps the physics at the physics rate (one numpy step for all
vehicles) and, every outer period, runs the land detector, each vehicle's commander and
navigator, and the position loop. Simulated time comes from the :class:`SimClock`; nothing here
waits or does I/O.

Two inner-loop personalities (:data:`INNER_LOOPS`): ``px4`` (the default) flies PX4's attitude
and rate controllers on SIH's airframe (:mod:`ftf_offboard.sim.px4_inner`,
:mod:`ftf_offboard.sim.sih`); ``paper`` flies the paper's observer (24) and law (27) on the
paper's model (2), (3) (:class:`~ftf_offboard.sim.firmware.AttitudeLoop`); ``ardupilot`` flies
ArduCopter SITL's measured attitude response (:mod:`ftf_offboard.sim.ardupilot_inner`). The
autopilot personality (:mod:`ftf_offboard.sim.personality`) chooses the commanders, navigators
and the parameter tables clients see.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ftf_offboard.laws import AttitudeGains, ObserverGains
from ftf_offboard.model import QuadrotorParams
from ftf_offboard.sim.clock import MICROSECONDS_PER_SECOND, SimClock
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
from ftf_offboard.sim.ardupilot_inner import DRAG_PER_S, ArduCopterInnerLoop, collective_thrust_n
from ftf_offboard.sim.params import DISTURBANCE_AMPLITUDE_PARAMS, ParameterTable
from ftf_offboard.sim.personality import AUTOPILOT_PX4, build_vehicles
from ftf_offboard.sim.physics import FleetDynamics, thrust_force
from ftf_offboard.sim import px4_kernel
from ftf_offboard.sim.px4_inner import Px4InnerGains, Px4InnerLoop
from ftf_offboard.sim.sih import AirframeArrays, SihAirframe, motor_forces

OUTER_RATE_HZ = 100
"""Rate of the land detector, commander, navigator and position loop, Hz (PX4's position
controller runs at the estimator's 50–100 Hz)."""
INNER_LOOP_PX4 = "px4"
"""PX4 v1.16's attitude P → rate PID → allocation on SIH's airframe, drag included."""
INNER_LOOP_PAPER = "paper"
"""The paper's observer (24) and attitude law (27) on its model (2), (3)."""
INNER_LOOP_ARDUPILOT = "ardupilot"
"""ArduCopter 4.7 SITL's measured attitude response (dead time + lag) on a quad with drag."""
INNER_LOOPS = (INNER_LOOP_PX4, INNER_LOOP_PAPER, INNER_LOOP_ARDUPILOT)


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


def px4_inner_gains(params: ParameterTable) -> Px4InnerGains:
    """The PX4 attitude/rate-controller parameters a parameter table asks for."""
    axes = ("ROLL", "PITCH", "YAW")
    return Px4InnerGains(
        attitude_p=(params["MC_ROLL_P"], params["MC_PITCH_P"], params["MC_YAW_P"]),
        yaw_weight=params["MC_YAW_WEIGHT"],
        rate_p=tuple(params[f"MC_{a}RATE_P"] for a in axes),  # type: ignore[arg-type]
        rate_i=tuple(params[f"MC_{a}RATE_I"] for a in axes),  # type: ignore[arg-type]
        rate_d=tuple(params[f"MC_{a}RATE_D"] for a in axes),  # type: ignore[arg-type]
        rate_k=tuple(params[f"MC_{a}RATE_K"] for a in axes),  # type: ignore[arg-type]
        integral_limit=(params["MC_RR_INT_LIM"], params["MC_PR_INT_LIM"], params["MC_YR_INT_LIM"]),
        rate_max_radps=tuple(math.radians(params[f"MC_{a}RATE_MAX"]) for a in axes),  # type: ignore[arg-type]
        gyro_cutoff_hz=params["IMU_GYRO_CUTOFF"], gyro_derivative_cutoff_hz=params["IMU_DGYRO_CUTOFF"],
        yaw_torque_cutoff_hz=params["MC_YAW_TQ_CUTOFF"], control_rate_hz=params["IMU_INTEG_RATE"],
    )


def sih_airframe(params: ParameterTable) -> SihAirframe:
    """The SIH airframe a parameter table asks for."""
    return SihAirframe(
        mass_kg=params["SIH_MASS"], inertia_kgm2=(params["SIH_IXX"], params["SIH_IYY"], params["SIH_IZZ"]),
        thrust_max_n=params["SIH_T_MAX"], torque_max_nm=params["SIH_Q_MAX"], arm_roll_m=params["SIH_L_ROLL"],
        arm_pitch_m=params["SIH_L_PITCH"], drag_nspm=params["SIH_KDV"],
        angular_damping_nmsprad=params["SIH_KDW"], motor_tau_s=params["SIH_T_TAU"],
    )


def position_gains(params: ParameterTable, hover_thrust: float | None = None) -> PositionGains:
    """The position-loop gains and limits a parameter table asks for; ``hover_thrust`` replaces
    MPC_THR_HOVER when given (the ``px4`` personality's learned hover thrust)."""
    return PositionGains(
        xy_p=params["MPC_XY_P"], z_p=params["MPC_Z_P"], xy_vel_p=params["MPC_XY_VEL_P_ACC"],
        z_vel_p=params["MPC_Z_VEL_P_ACC"], xy_vel_max_mps=params["MPC_XY_VEL_MAX"],
        tilt_max_rad=math.radians(params["MPC_TILTMAX_AIR"]),
        hover_thrust=params["MPC_THR_HOVER"] if hover_thrust is None else hover_thrust,
    )


class Fleet:
    """n simulated quadrotors sharing one clock.

    Attributes:
        clock: simulated time.
        dynamics: the rigid bodies and their world.
        inner_loop: the personality, ``"px4"`` or ``"paper"``.
        attitude_loop: the paper's attitude controller of every vehicle (``paper``).
        px4_loop: PX4's attitude/rate controllers and SIH's motors of every vehicle (``px4``).
        setpoints: what each vehicle's navigator asks the controllers for.
        params, commanders, navigators: per vehicle (``params``: the internal, PX4-named table).
        wire_params: per vehicle, the parameter table clients read and set (PX4's: ``params``).
        origins_enu: ``(n, 3)`` each vehicle's local origin (its start point) in the world frame.
        landed: ``(n,)`` land detector output.
        last_setpoint_s: ``(n,)`` simulated time of each vehicle's last offboard setpoint (−inf: never).
        thrust_command: ``(n,)`` normalized thrust the controllers ask for (before the motors).
        compiled: the ``px4`` physics steps run in :mod:`~ftf_offboard.sim.px4_kernel`'s compiled
            kernel (default: when numba is installed) rather than step by step in numpy.
    """

    def __init__(
        self,
        initial_positions_enu: np.ndarray,
        system_ids: Sequence[int],
        param_overrides: Mapping[str, float],
        clock: SimClock,
        model: QuadrotorParams | None = None,
        inner_loop: str = INNER_LOOP_PX4,
        autopilot: str = AUTOPILOT_PX4,
        compiled: bool | None = None,
    ) -> None:
        if inner_loop not in INNER_LOOPS:
            raise ValueError(f"inner loop must be one of {INNER_LOOPS}, got {inner_loop!r}")
        n = len(initial_positions_enu)
        self.inner_loop = inner_loop
        self.compiled = px4_kernel.AVAILABLE if compiled is None else compiled and px4_kernel.AVAILABLE
        self.clock = clock
        self.model = model or QuadrotorParams()
        self.dynamics = FleetDynamics(initial_positions_enu, self.model)
        self.origins_enu = np.array(initial_positions_enu, dtype=float).reshape(n, 3)
        self.autopilot = autopilot
        self.params, self.wire_params, self.commanders, self.navigators = build_vehicles(
            autopilot, param_overrides, system_ids, self.origins_enu, lambda i: self.dynamics.state.velocities[i],
            1.0 / OUTER_RATE_HZ)
        self.setpoints = Setpoints(n)
        self.attitude_loop = AttitudeLoop(self.dynamics.state, self.model, [attitude_loop_gains(p) for p in self.params])
        self.px4_loop = Px4InnerLoop(n, self.dynamics.state.euler, [px4_inner_gains(p) for p in self.params])
        self.ardupilot_loop = ArduCopterInnerLoop(n, self.dynamics.state.euler, MICROSECONDS_PER_SECOND // clock.step_us)
        self.landed = np.ones(n, dtype=bool)
        self._contact_since_s = np.full(n, -math.inf)
        self.last_setpoint_s = np.full(n, -math.inf)
        self.thrust_command = np.zeros(n)
        self.motors_on = np.zeros(n, dtype=bool)
        self._outer_us = MICROSECONDS_PER_SECOND // OUTER_RATE_HZ
        if self._outer_us % clock.step_us:
            raise ValueError(f"physics step {clock.step_us} µs must divide the outer period {self._outer_us} µs")
        self._refresh_fleet_params()
        for i in range(n):
            self._refresh_disturbance(i)
        if self.compiled and inner_loop == INNER_LOOP_PX4:
            px4_kernel.advance_px4(self, 0)  # compiled (or loaded from numba's cache) now, before any socket opens
        if self.compiled:
            self._load_position_loop()

    def _load_position_loop(self) -> None:
        """Compile (or load from numba's cache) the position loop's kernels now, before any
        socket opens: loaded at a vehicle's first position-controlled step instead (an
        ArduPilot personality's first LAND, mid-flight), they stalled the simulator ≈ 0.5 s,
        long enough for a supervisor to declare its vehicles lost. The result is discarded."""
        probe = Setpoints(1)
        probe.set_position(0, self.dynamics.state.positions[0].tolist())
        position_control(self.dynamics.state, np.arange(1), probe, self._position_groups[0][0], self.model,
                         compiled=True)

    @property
    def n(self) -> int:
        """Number of vehicles."""
        return self.dynamics.n

    def refresh_params(self, vehicle: int) -> None:
        """Re-read vehicle ``vehicle``'s parameters into the arrays the loops use."""
        self._refresh_fleet_params()
        self._refresh_disturbance(vehicle)

    def _refresh_fleet_params(self) -> None:
        """Every vehicle's per-vehicle parameter arrays, rebuilt from the tables (O(n): once at
        start, then once per PARAM_SET)."""
        params = self.params
        self._hover = np.array([p["MPC_THR_HOVER"] for p in params])
        self._land_trigger_s = np.array([p["LNDMC_TRIG_TIME"] for p in params])
        self._offboard_timeout_s = np.array([p["COM_OF_LOSS_T"] for p in params])
        airframes = [sih_airframe(p) for p in params]
        self._airframe = AirframeArrays(airframes)
        px4 = self.inner_loop == INNER_LOOP_PX4
        self._position_groups = group_rows(
            [position_gains(p, a.hover_thrust(self.model.g) if px4 else None) for p, a in zip(params, airframes)]
        )
        self.attitude_loop.set_gains([attitude_loop_gains(p) for p in params])
        self.px4_loop.set_gains([px4_inner_gains(p) for p in params])

    def _refresh_disturbance(self, vehicle: int) -> None:
        table = self.params[vehicle]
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
            if self.compiled and self.inner_loop == INNER_LOOP_PX4:
                px4_kernel.advance_px4(self, steps)
                clock.now_us += steps * step_us
                continue
            for _ in range(steps):
                self._physics_step(dt_s)
                clock.now_us += step_us

    def _all_at_rest(self) -> bool:
        """Every vehicle disarmed and on its ground: a physics step would change nothing (gravity
        is met by the ground, rates are zeroed), so the steps are skipped."""
        return not self.motors_on.any() and bool(self.dynamics.in_contact.all())

    @property
    def attitude_target(self) -> np.ndarray:
        """``(n, 3)`` the attitude setpoint the inner loop flies (ENU/FLU Euler)."""
        if self.inner_loop == INNER_LOOP_PX4:
            return self.px4_loop.angles_desired
        if self.inner_loop == INNER_LOOP_ARDUPILOT:
            return self.ardupilot_loop.angles_desired
        return self.attitude_loop.angles_desired

    def _physics_step(self, dt_s: float) -> None:
        if self.inner_loop == INNER_LOOP_PX4:
            self._physics_step_px4(dt_s)
        elif self.inner_loop == INNER_LOOP_ARDUPILOT:
            self._physics_step_ardupilot(dt_s)
        else:
            self._physics_step_paper(dt_s)

    def _physics_step_px4(self, dt_s: float) -> None:
        dynamics, loop = self.dynamics, self.px4_loop
        state = dynamics.state
        motors = loop.step(state.euler, state.rates, self.thrust_command, self.motors_on, self._airframe.motor_tau_s,
                           dt_s)
        thrust_n, moment = motor_forces(motors, self._airframe)
        dynamics.step_sih(thrust_n, moment, self._airframe, self.clock.now_s, dt_s)
        resting = dynamics.in_contact | ~self.motors_on
        if resting.any():
            loop.reset(resting)

    def _physics_step_ardupilot(self, dt_s: float) -> None:
        dynamics, loop = self.dynamics, self.ardupilot_loop
        loop.step(dynamics.state, self.motors_on, dt_s)
        thrust_n = collective_thrust_n(self.thrust_command, self.model.mass, self.model.g, self._hover)
        thrust_n[~self.motors_on] = 0.0
        dynamics.step_translation(thrust_n, DRAG_PER_S, dt_s)
        resting = dynamics.in_contact | ~self.motors_on
        if resting.any():
            loop.reset(resting, dynamics.state)

    def _physics_step_paper(self, dt_s: float) -> None:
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
        body_rates = np.full((self.n, 3), np.nan)
        if rate_rows.any():
            sp.attitude[rate_rows] += sp.body_rates_flu[rate_rows] / OUTER_RATE_HZ
            desired[rate_rows] = sp.attitude[rate_rows]
            body_rates[rate_rows] = sp.body_rates_flu[rate_rows]
            thrust[rate_rows] = sp.thrust[rate_rows]
        position_rows = sp.kind == KIND_POSITION
        if position_rows.any():
            for gains, rows in self._position_groups:
                selected = rows[position_rows[rows]]
                if len(selected):
                    desired[selected], thrust[selected] = position_control(
                        state, selected, sp, gains, self.model, compiled=self.compiled  # type: ignore[arg-type]
                    )
        if self.inner_loop == INNER_LOOP_PX4:
            self.px4_loop.set_desired(desired, body_rates)
        elif self.inner_loop == INNER_LOOP_ARDUPILOT:
            self.ardupilot_loop.set_desired(desired, state.euler[:, 2])
        else:
            self.attitude_loop.set_desired(desired, state.euler[:, 2])
        self.thrust_command = thrust

    def is_streaming(self, vehicle: int) -> bool:
        """True while ``vehicle``'s offboard signal is fresh (see :meth:`streaming`)."""
        return self.clock.now_s - self.last_setpoint_s[vehicle] <= self._offboard_timeout_s[vehicle]

    def record_setpoint(self, vehicle: int) -> None:
        """An offboard setpoint for ``vehicle`` arrived now (proof of life, in any mode)."""
        self.last_setpoint_s[vehicle] = self.clock.now_s
