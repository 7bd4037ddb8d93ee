"""Who stays in the formation when vehicles leave it, and who must land instead.

Pure functions. A vehicle leaves the formation when its telemetry goes stale, when someone
else changes its mode, or when it is landed by the supervisor. The remaining vehicles keep
flying (10) on the graph without the ones that left (:meth:`Graph.without`), each on its
original slot p_d + Δ_i − Δ̄ (Δ̄ over the full formation). Assumption A3 must still hold:
every remaining vehicle needs a path to a pinned one. A connected component that lost every
path to the leader (its pinned vehicle left, or the vehicle linking it to the pinned one did)
is, by policy, either

- ``repin``: pinned again, at the member that was a neighbour of a vehicle that left (the
  lowest such index), with the largest pin weight of the original graph, so the supervisor
  keeps it connected to the leader; or
- ``land``: commanded to land.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ftf_offboard.laws import ConsensusGains, Graph
from ftf_offboard.supervisor.controller import Formation

REPIN = "repin"
LAND = "land"
DISCONNECT_POLICIES = (REPIN, LAND)


@dataclass(frozen=True)
class Membership:
    """The formation after some vehicles left.

    Attributes:
        members: vehicle indices (into the full formation) that keep flying the formation.
        formation: the law's graph and offsets on exactly those members.
        to_land: indices cut off from the leader that the ``land`` policy lands.
        repinned: indices that were given a pin to stay connected to the leader.
    """

    members: np.ndarray
    formation: Formation
    to_land: np.ndarray
    repinned: np.ndarray


def formation_without(graph: Graph, offsets: np.ndarray, gains: ConsensusGains,
                      remaining: np.ndarray, policy: str = REPIN,
                      scheme: str = "fixed_time") -> Membership:
    """The formation flown by the vehicles whose ``remaining`` flag (``(n,)`` bool) is set.

    Args:
        graph: the configured follower graph on all ``n`` vehicles.
        offsets: ``(n, 3)`` configured Δ_i, ENU metres.
        gains: consensus gains.
        remaining: which vehicles are still flying the formation.
        policy: ``repin`` or ``land`` for components cut off from the leader.
    """
    if policy not in DISCONNECT_POLICIES:
        raise ValueError(f"unknown disconnect policy {policy!r}; valid: {', '.join(DISCONNECT_POLICIES)}")
    remaining = np.asarray(remaining, dtype=bool)
    offsets = np.asarray(offsets, dtype=float)
    left = np.flatnonzero(~remaining)
    members = np.flatnonzero(remaining)
    sub_graph = graph.without(left)
    pins = sub_graph.pins.copy()
    keep = np.ones(members.size, dtype=bool)
    repinned: list[int] = []
    if members.size and not sub_graph.reaches_leader():
        labels = sub_graph.components()
        heard_leader = set(labels[pins > 0].tolist())
        orphaned_neighbours = _neighbours_of(graph, left)
        for label in sorted(set(labels.tolist()) - heard_leader):
            component = np.flatnonzero(labels == label)
            if policy == LAND:
                keep[component] = False
                continue
            next_to_loss = [k for k in component if members[k] in orphaned_neighbours]
            chosen = next_to_loss[0] if next_to_loss else int(component[0])
            pins[chosen] = float(graph.pins.max())
            repinned.append(int(members[chosen]))
    kept_graph = Graph(sub_graph.edges_i, sub_graph.edges_j, sub_graph.weights, pins)
    to_land = members[~keep]
    if to_land.size:
        kept_graph = kept_graph.without(np.flatnonzero(~keep))
        members = members[keep]
    full_centroid = offsets.mean(axis=0) if offsets.size else np.zeros(3)
    member_offsets = offsets[members]
    shift = (member_offsets.mean(axis=0) - full_centroid) if members.size else np.zeros(3)
    formation = Formation(kept_graph, member_offsets, shift, gains, scheme)
    return Membership(members, formation, to_land, np.asarray(sorted(repinned), dtype=np.intp))


def _neighbours_of(graph: Graph, vehicles: np.ndarray) -> set[int]:
    """Every vehicle adjacent in ``graph`` to one of ``vehicles``."""
    neighbours: set[int] = set()
    for vehicle in vehicles:
        neighbours.update(int(j) for j in graph.neighbours(int(vehicle)))
    return neighbours
