"""Where a flight's setpoints come from: the seam between the one-process supervisor and the
distributed agents.

:class:`~ftf_offboard.supervisor.flight.Flight` runs the same sequence, logs and failsafes in
both modes; a :class:`LawSource` decides the rest. :class:`CentralizedLaw` (``ftf-offboard
fly``) evaluates law (10) for every commanded vehicle at once from its own state cache;
:class:`~ftf_offboard.supervisor.agent_law.AgentLaw` (``ftf-offboard agent``) flies one vehicle
with row i of (10) from the neighbours it hears over MQTT.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ftf_offboard.laws import tracking_error
from ftf_offboard.supervisor.compensation import Compensation
from ftf_offboard.supervisor.controller import Limits, Setpoints, compute_setpoints
from ftf_offboard.supervisor.sequencer import (
    Phase,
    Sequencer,
    TickPlan,
    land_when_at_rest,
    start_at_once,
)

if TYPE_CHECKING:
    from ftf_offboard.supervisor.state import FleetState


@dataclass(frozen=True)
class OwnMotion:
    """What the flight's compensation knows of its vehicles' motion at a tick, rows = the fleet.

    Attributes:
        velocities_enu: ``(n, 3)`` velocities made consistent with the positions, m/s.
        accelerations_enu: ``(n, 3)`` the modelled achieved accelerations, m/s².
    """

    velocities_enu: np.ndarray
    accelerations_enu: np.ndarray


class LawSource(Protocol):
    """What a flight asks of its law, once per tick and once at the end."""

    def formation_gate(self, settled_s: float) -> float | None:
        """The formation's start time once the takeoff settled at ``settled_s``, or None to
        keep hovering (see :data:`~ftf_offboard.supervisor.sequencer.FormationGate`)."""
        ...

    def end_gate(self, now_s: float, at_rest: bool) -> str | None:
        """In the settle hold at the mission's end, why the formation lands now, or None to keep
        holding (see :data:`~ftf_offboard.supervisor.sequencer.EndGate`)."""
        ...

    async def before_tick(self, now_s: float, state: FleetState, sequencer: Sequencer, motion: OwnMotion) -> None:
        """Whatever the tick at ``now_s`` must wait for or tell others first (``motion``: the
        compensation's view of the vehicles, as of the last tick)."""
        ...

    def setpoints(self, now_s: float, phase: Phase, plan: TickPlan, positions: np.ndarray,
                  velocities: np.ndarray, yaw_enu: np.ndarray, limits: Limits,
                  compensation: Compensation) -> Setpoints:
        """The setpoints of the tick's commanded vehicles (``plan.formation`` is set), from
        states predicted ``compensation.lead_s`` ahead and a plan whose leader is sampled then,
        with ``compensation.disturbance`` subtracted from μ."""
        ...

    def tracking_errors(self, phase: Phase, plan: TickPlan, positions: np.ndarray,
                        velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """e_i and ė_i of (11) for the plan's vehicles at the measured (not predicted) states,
        against the plan's leader at this tick: what the logs, the monitor and the results judge."""
        ...

    def summary(self) -> dict[str, Any]:
        """What run.json records of this law beyond the flight's own summary."""
        ...


def formation_tracking_errors(plan: TickPlan, positions: np.ndarray,
                              velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(11) on the plan's formation: its offsets, its leader shifted by ``leader_shift``."""
    assert plan.formation is not None and plan.leader is not None
    return tracking_error(positions, velocities, plan.formation.offsets,
                          plan.leader[0] + plan.formation.leader_shift, plan.leader[1])


class CentralizedLaw:
    """Law (10) on the configured graph for every commanded vehicle at once (the supervisor)."""

    def formation_gate(self, settled_s: float) -> float | None:
        """The supervisor commands every vehicle: the formation starts as they settle."""
        return start_at_once(settled_s)

    def end_gate(self, now_s: float, at_rest: bool) -> str | None:
        """The supervisor sees every vehicle: the formation lands once they are at rest."""
        return land_when_at_rest(now_s, at_rest)

    async def before_tick(self, now_s: float, state: FleetState, sequencer: Sequencer, motion: OwnMotion) -> None:
        """Nothing to wait for: every state is in this process's cache."""

    def setpoints(self, now_s: float, phase: Phase, plan: TickPlan, positions: np.ndarray,
                  velocities: np.ndarray, yaw_enu: np.ndarray, limits: Limits,
                  compensation: Compensation) -> Setpoints:
        """(10) → −d̂ → limits → (23) on the plan's formation (:func:`compute_setpoints`)."""
        assert plan.formation is not None and plan.leader is not None
        return compute_setpoints(positions, velocities, plan.formation, plan.leader, yaw_enu, limits,
                                 disturbance=compensation.disturbance)

    def tracking_errors(self, phase: Phase, plan: TickPlan, positions: np.ndarray,
                        velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(11) on the plan's formation (:func:`formation_tracking_errors`)."""
        return formation_tracking_errors(plan, positions, velocities)

    def summary(self) -> dict[str, Any]:
        """Nothing beyond the flight's summary."""
        return {}
