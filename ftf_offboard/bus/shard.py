"""Distributed mode, sharded: one process computes the rows of law (10) of a group of vehicles.

A shard is a subset of the formation flown by one ``ftf-offboard agent`` process. Its vehicles'
rows of (10) need their own states, their neighbours' and, where b_i > 0, the leader: the
shard's own vehicles are in its telemetry, its neighbours in other shards are heard over MQTT.
:func:`shard_acceleration` evaluates exactly those rows of
:func:`ftf_offboard.laws.consensus_acceleration`, all at once, on the configured graph with the
vehicles that are not present (neither flown here nor heard fresh) left out. A one-vehicle shard
is the classic agent, row i on {i} ∪ N_i.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ftf_offboard.bus.agent import LeaderSample
from ftf_offboard.laws import ConsensusGains, Graph, consensus_acceleration

RemoteStates = Mapping[str, tuple[np.ndarray, np.ndarray]]
"""A heard neighbour's (position, velocity), (3,) each, ENU m and m/s, by name."""


@dataclass(frozen=True, eq=False)
class ShardSpec:
    """What one shard's process knows of the formation.

    Attributes:
        fleet: every vehicle name of the formation, in the config's order.
        local: the formation indices of the shard's vehicles, ascending.
        graph: the configured follower graph of (10) on the whole formation (a_ij, b_i).
        offsets: ``(n, 3)`` Δ_k of every vehicle, ENU metres (the mean Δ̄ of (11) is the
            whole formation's).
        gains: the law's gains and exponents.
        scheme: ``fixed_time`` (10), ``finite_time`` or ``linear``.
    """

    fleet: tuple[str, ...]
    local: tuple[int, ...]
    graph: Graph
    offsets: np.ndarray
    gains: ConsensusGains = field(default_factory=ConsensusGains)
    scheme: str = "fixed_time"

    def __post_init__(self) -> None:
        if not self.local or list(self.local) != sorted(set(self.local)):
            raise ValueError(f"shard: vehicle indices must be distinct and ascending, got {self.local}")
        if self.graph.n != len(self.fleet) or np.shape(self.offsets) != (len(self.fleet), 3):
            raise ValueError(f"shard: graph of {self.graph.n} and offsets {np.shape(self.offsets)} "
                             f"for {len(self.fleet)} vehicles")

    @property
    def name(self) -> str:
        """The shard's name on the bus (MQTT client id, hold/resume proposals): its first vehicle's."""
        return self.fleet[self.local[0]]

    @property
    def names(self) -> tuple[str, ...]:
        """The shard's vehicles, in the config's order."""
        return tuple(self.fleet[i] for i in self.local)

    @cached_property
    def _local_indices(self) -> np.ndarray:
        return np.array(self.local, dtype=np.intp)

    @cached_property
    def _touches_shard(self) -> np.ndarray:
        """``(E,)`` True for the configured edges with at least one end in the shard: the only
        ones the shard's rows of (10) sum over."""
        is_local = np.zeros(self.graph.n, dtype=bool)
        is_local[self._local_indices] = True
        return is_local[self.graph.edges_i] | is_local[self.graph.edges_j]

    @cached_property
    def heard(self) -> tuple[str, ...]:
        """The neighbours outside the shard of the shard's vehicles, in the config's order: the
        vehicles whose states the shard must hear over MQTT."""
        graph, local = self.graph, set(self.local)
        ends = np.concatenate([graph.edges_i[self._touches_shard], graph.edges_j[self._touches_shard]])
        return tuple(self.fleet[k] for k in sorted(set(ends.tolist()) - local))

    @cached_property
    def _index(self) -> dict[str, int]:
        return {name: k for k, name in enumerate(self.fleet)}

    def neighbours_of(self, name: str) -> list[str]:
        """Vehicle ``name``'s neighbours in the configured graph, in the config's order."""
        return [self.fleet[j] for j in self.graph.neighbours(self._index[name]).tolist()]

    def pin(self, name: str) -> float:
        """b_i of vehicle ``name``."""
        return float(self.graph.pins[self._index[name]])

    @cached_property
    def slot_offsets(self) -> np.ndarray:
        """``(k, 3)`` Δ_i − Δ̄ of the shard's vehicles: p_d + Δ_i − Δ̄ is vehicle i's slot (11)."""
        offsets = np.asarray(self.offsets, dtype=float)
        return offsets[self._local_indices] - offsets.mean(axis=0)


def hops_to_leader(spec: ShardSpec, members: Sequence[int] | np.ndarray, heard: Mapping[str, int | None]) -> np.ndarray:
    """``(m,)`` how many edges each of the shard's flying vehicles (``members``, indices into
    :attr:`ShardSpec.local`) is from a configured pin (b_k > 0), through the members and the
    ``heard`` remote neighbours (fresh, in formation; each at the hop count its agent reported,
    one that does not say counted as pinned), capped at the formation's size n: n means cut off.

    A distance vector, as routers keep one: each agent publishes its vehicles' counts with their
    states, and a vehicle's count is one more than its least neighbour's. A cut-off chain
    counts up to n within a few ticks (each of its vehicles hears the other's rising count), so
    the configured pins alone say who still hears the leader, never the failsafe's re-pins.
    """
    graph, n = spec.graph, spec.graph.n
    member_indices = spec._local_indices[np.asarray(members, dtype=np.intp)]
    heard_names = [name for name in spec.heard if name in heard]
    heard_indices = np.array([spec._index[name] for name in heard_names], dtype=np.intp)
    is_member = np.zeros(n, dtype=bool)
    is_member[member_indices] = True
    present = is_member.copy()
    present[heard_indices] = True
    hops = np.full(n, n, dtype=np.int64)
    hops[heard_indices] = [min(heard[name] or 0, n) for name in heard_names]
    hops[member_indices] = np.where(graph.pins[member_indices] > 0, 0, n)
    edges = present[graph.edges_i] & present[graph.edges_j]
    ends_i, ends_j = graph.edges_i[edges], graph.edges_j[edges]
    for _ in range(member_indices.size):
        relaxed = hops.copy()
        np.minimum.at(relaxed, ends_i, hops[ends_j] + 1)
        np.minimum.at(relaxed, ends_j, hops[ends_i] + 1)
        relaxed = np.where(is_member, np.minimum(relaxed, n), hops)
        if np.array_equal(relaxed, hops):
            break
        hops = relaxed
    return hops[member_indices]


def repinned(spec: ShardSpec, members: Sequence[int] | np.ndarray, cut_off: np.ndarray) -> np.ndarray:
    """``(n,)`` pins b_k for law (10) with every ``cut_off`` member (a mask over ``members``)
    pinned to the leader with the configured graph's largest pin: the failsafe's ``repin``
    policy for an agent, which sees its neighbours only. (The supervisor, which sees the whole
    graph, pins one vehicle per cut-off component: :func:`ftf_offboard.supervisor.failsafe.
    formation_without`; pinning each tracks the slots at least as tightly.)"""
    pins = spec.graph.pins.astype(float, copy=True)
    member_indices = spec._local_indices[np.asarray(members, dtype=np.intp)]
    pins[member_indices[np.asarray(cut_off, dtype=bool)]] = float(spec.graph.pins.max())
    return pins


def shard_acceleration(spec: ShardSpec, members: Sequence[int] | np.ndarray, positions: np.ndarray,
                       velocities: np.ndarray, remote: RemoteStates, leader: LeaderSample,
                       pins: np.ndarray | None = None) -> np.ndarray:
    """μ_i of law (10) for the shard's flying vehicles, ``(m, 3)`` m/s².

    ``members`` indexes the shard's vehicles (0 … k−1 into :attr:`ShardSpec.local`) that fly
    the formation, ``positions`` and ``velocities`` their ``(m, 3)`` states; ``remote`` the
    neighbours heard from other shards (names outside :attr:`ShardSpec.heard` are ignored).
    The law runs on the whole formation's index space, so (11)'s Δ̄ is the formation's, on the
    configured edges that touch a member and whose other end is a member or heard: a vehicle
    neither flown here nor heard is left out of its neighbours' sums, as the supervisor's graph
    without it; the rows of vehicles that are not members are never computed into the result.
    ``pins`` (``(n,)``) replaces the configured b_k (a cut-off member re-pinned: :func:`repinned`).
    """
    n = spec.graph.n
    member_indices = spec._local_indices[np.asarray(members, dtype=np.intp)]
    heard = [name for name in spec.heard if name in remote]
    heard_indices = np.array([spec._index[name] for name in heard], dtype=np.intp)
    all_positions = np.zeros((n, 3))
    all_velocities = np.zeros((n, 3))
    all_positions[member_indices] = positions
    all_velocities[member_indices] = velocities
    if heard:
        all_positions[heard_indices] = [remote[name][0] for name in heard]
        all_velocities[heard_indices] = [remote[name][1] for name in heard]
    present = np.zeros(n, dtype=bool)
    present[member_indices] = True
    present[heard_indices] = True
    graph = spec.graph
    edges = spec._touches_shard & present[graph.edges_i] & present[graph.edges_j]
    flown = np.zeros(n, dtype=bool)
    flown[member_indices] = True
    law_graph = Graph(graph.edges_i[edges], graph.edges_j[edges], graph.weights[edges],
                      np.where(flown, graph.pins if pins is None else pins, 0.0))
    leader_position, leader_velocity, leader_acceleration = leader
    mu = consensus_acceleration(all_positions, all_velocities, law_graph, spec.offsets, leader_position,
                                leader_velocity, leader_acceleration, spec.gains, spec.scheme)
    return mu[member_indices]
