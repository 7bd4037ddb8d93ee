"""Distributed mode: one agent per vehicle computes its own law (10) from its neighbours' states.

Law (10) is distributed: follower i needs its own state, its neighbours' states and, where
b_i > 0, the leader's trajectory. :func:`agent_acceleration` evaluates exactly row i of
:func:`ftf_offboard.laws.consensus_acceleration` on the local star graph {i} ∪ N_i, so the
distributed and centralized laws are the same function. :class:`NeighbourStates` keeps the
latest state heard from each neighbour over MQTT and forgets stale ones, which the agent then
leaves out of its sum (the graph without that edge).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ftf_offboard.bus.payloads import VehicleStatePayload
from ftf_offboard.laws import ConsensusGains, Graph, consensus_acceleration

LeaderSample = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class AgentSpec:
    """What one vehicle's agent knows of the formation.

    Attributes:
        name: this vehicle's name.
        neighbour_weights: a_ij of each neighbour j, by name.
        pin: b_i, this vehicle's leader pinning weight (0 when it does not see the leader).
        offsets: Δ_k of every vehicle of the formation, by name, (3,) metres ENU; every agent
            needs the mean Δ̄ of (11), and its neighbours' Δ_j.
        gains: the law's gains and exponents.
        scheme: ``fixed_time`` (10), ``finite_time`` or ``linear``.
    """

    name: str
    neighbour_weights: Mapping[str, float]
    pin: float
    offsets: Mapping[str, np.ndarray]
    gains: ConsensusGains = field(default_factory=ConsensusGains)
    scheme: str = "fixed_time"

    def __post_init__(self) -> None:
        missing = [n for n in (self.name, *self.neighbour_weights) if n not in self.offsets]
        if missing:
            raise ValueError(f"agent {self.name!r}: no offset for {', '.join(missing)}")

    @property
    def heard(self) -> Collection[str]:
        """The vehicles whose states this agent hears over MQTT: its neighbours."""
        return self.neighbour_weights.keys()

    @property
    def fleet(self) -> Collection[str]:
        """Every vehicle name of the formation."""
        return self.offsets.keys()

    @property
    def mean_offset(self) -> np.ndarray:
        """Δ̄ = (1/n) Σ_k Δ_k over the whole formation, (3,) metres."""
        return np.mean([np.asarray(v, dtype=float) for v in self.offsets.values()], axis=0)


def agent_acceleration(
    spec: AgentSpec,
    own_position: np.ndarray,
    own_velocity: np.ndarray,
    neighbours: Mapping[str, tuple[np.ndarray, np.ndarray]],
    leader: LeaderSample,
) -> np.ndarray:
    """μ_i of law (10) for this agent's vehicle, (3,) m/s², from the neighbours it has heard.

    ``neighbours`` maps a neighbour's name to its (position, velocity), (3,) each; neighbours
    absent from it are left out of the sum. The law runs on the star graph {i} ∪ heard
    neighbours; its tracking error (11) uses the local mean of the offsets, so the leader is
    shifted by (local mean − Δ̄) to give exactly the e_i of the whole formation.
    """
    names = [spec.name, *[n for n in spec.neighbour_weights if n in neighbours]]
    positions = np.array([own_position, *[neighbours[n][0] for n in names[1:]]], dtype=float)
    velocities = np.array([own_velocity, *[neighbours[n][1] for n in names[1:]]], dtype=float)
    offsets = np.array([spec.offsets[n] for n in names], dtype=float)
    k = len(names) - 1
    graph = Graph(
        edges_i=np.zeros(k, dtype=int),
        edges_j=np.arange(1, k + 1),
        weights=np.array([spec.neighbour_weights[n] for n in names[1:]], dtype=float),
        pins=np.array([spec.pin] + [0.0] * k),
    )
    leader_position, leader_velocity, leader_acceleration = leader
    shifted_leader = np.asarray(leader_position, dtype=float) + offsets.mean(axis=0) - spec.mean_offset
    mu = consensus_acceleration(
        positions, velocities, graph, offsets, shifted_leader, leader_velocity, leader_acceleration, spec.gains, spec.scheme
    )
    return mu[0]


class HeardVehicles(Protocol):
    """Who a process on the bus is and whom it hears: an :class:`AgentSpec` (one vehicle) or a
    :class:`~ftf_offboard.bus.shard.ShardSpec` (a group of vehicles flown by one process)."""

    @property
    def name(self) -> str:
        """The process's name on the bus (its MQTT client id, its hold/resume proposals)."""
        ...

    @property
    def heard(self) -> Collection[str]:
        """The vehicles whose state topics it subscribes to."""
        ...

    @property
    def fleet(self) -> Collection[str]:
        """Every vehicle name of the formation (commands may name any of them)."""
        ...


MAX_TIME_SKEW_S = 30.0
"""A state or ready time further than this from the receiver's own shared time is refused, s:
agents share one clock (the simulator's, or NTP-synchronised Unix time), so such a time is
forged or broken (a state stamped 1e300 once silenced a neighbour for the rest of the flight)."""


class NeighbourStates:
    """The latest state heard from each of ``spec``'s heard vehicles (its neighbours), dropped
    once older than ``stale_after_s``.

    Ages are measured on ``clock`` (monotonic wall time by default), at reception. Once
    :attr:`shared_now` is set (the agent knows the time the agents share), states stamped more
    than ``max_skew_s`` away from it are refused; before that, a state more than ``max_skew_s``
    ahead of the one held is.
    """

    def __init__(self, spec: HeardVehicles, stale_after_s: float = 0.5, clock: Callable[[], float] = time.monotonic,
                 max_skew_s: float = MAX_TIME_SKEW_S) -> None:
        self.spec = spec
        self.stale_after_s = stale_after_s
        self._clock = clock
        self.max_skew_s = max_skew_s
        self.shared_now: Callable[[], float] | None = None
        """The receiver's current shared time, once known."""
        self._latest: dict[str, tuple[VehicleStatePayload, float]] = {}
        self.last_refusal = ""

    def plausible_time(self, time_s: float) -> bool:
        """True unless ``time_s`` is further than ``max_skew_s`` from the shared time now (True
        while that is not known yet)."""
        return self.shared_now is None or abs(time_s - self.shared_now()) <= self.max_skew_s

    def update(self, state: VehicleStatePayload) -> bool:
        """Record a received state; False (ignored) for vehicles that are not neighbours, for
        states older than the one already held, and for times outside the window (the reason is
        then in :attr:`last_refusal`)."""
        self.last_refusal = ""
        if state.name not in self.spec.heard:
            return False
        if not self.plausible_time(state.time_s):
            self.last_refusal = f"time {state.time_s:g} s is more than {self.max_skew_s:g} s from now"
            return False
        held = self._latest.get(state.name)
        if held is not None:
            held_time = held[0].time_s
            if self.shared_now is None and state.time_s > held_time + self.max_skew_s:
                self.last_refusal = f"time {state.time_s:g} s jumps more than {self.max_skew_s:g} s ahead"
                return False
            if held_time > state.time_s and self.plausible_time(held_time):
                return False
        self._latest[state.name] = (state, self._clock())
        return True

    def fresh(self) -> dict[str, VehicleStatePayload]:
        """Neighbours heard within ``stale_after_s`` that are still flying in formation."""
        now = self._clock()
        return {
            name: state
            for name, (state, received) in self._latest.items()
            if now - received <= self.stale_after_s and state.in_formation
        }

    def all_at_least(self, time_s: float, *, fresh_only: bool = False) -> bool:
        """True when every neighbour (with ``fresh_only``: every one in :meth:`fresh`) has
        reported a state stamped at ``time_s`` or later."""
        names = self.fresh() if fresh_only else self.spec.heard
        return all(name in self._latest and self._latest[name][0].time_s >= time_s - 1e-9 for name in names)


CLOCK_CHANGE_LEAD_S = 0.5
"""An agent that hears an operator's ``hold`` or ``resume`` proposes that it take effect this
long later (shared time), s: the earliest proposal reaches every other agent before its own
would (broker latency ≪ this), so all adopt the earliest."""


@dataclass
class _ClockChange:
    command: str
    time_s: float
    applied: bool = False


class ClockChangeAgreement:
    """When an operator's ``hold`` and ``resume`` take effect, the same for every agent.

    Each agent hears the operator's command at its own moment; were each to change its leader
    clock then, their τ would differ for the rest of the flight by the spread of those moments
    (a tick on a lockstep simulator: 2 cm at 1 m/s), which law (10) sees as formation error.
    So an agent that hears the command proposes ``now + lead_s`` to the others, and every agent
    takes the earliest proposal it heard for that command. Proposals and commands of the same
    kind within ``2·lead_s`` of one are the same operator command (its copies and the others'
    proposals); a hold and a resume are told apart by kind.
    """

    def __init__(self, lead_s: float = CLOCK_CHANGE_LEAD_S) -> None:
        self.lead_s = lead_s
        self._changes: list[_ClockChange] = []

    def _same(self, command: str, time_s: float) -> _ClockChange | None:
        return next((change for change in self._changes
                     if change.command == command and abs(change.time_s - time_s) <= 2.0 * self.lead_s), None)

    def propose(self, command: str, time_s: float) -> bool:
        """Take a proposal that ``command`` start at ``time_s`` (shared time); True when it is
        a new operator command (to be announced), False when it is one already known."""
        known = self._same(command, time_s)
        if known is None:
            self._changes.append(_ClockChange(command, time_s))
            return True
        if not known.applied and time_s < known.time_s:
            known.time_s = time_s
        return False

    def operator_command(self, command: str, now_s: float) -> float | None:
        """The operator's ``command`` heard at ``now_s`` (shared time): the time to propose to
        the others, or None when this command is already known (from another agent)."""
        time_s = now_s + self.lead_s
        return time_s if self.propose(command, time_s) else None

    def due(self, now_s: float) -> list[tuple[str, float]]:
        """The changes whose time has come by ``now_s`` and that were not returned before,
        earliest first: (command, time_s)."""
        ready = sorted((change for change in self._changes if not change.applied and change.time_s <= now_s),
                       key=lambda change: change.time_s)
        for change in ready:
            change.applied = True
        return [(change.command, change.time_s) for change in ready]
