"""Who stays in the formation: Graph.without, re-pinning, landing the cut-off, slots kept."""

from __future__ import annotations

import numpy as np
import pytest

from ftf_offboard.laws import ConsensusGains, Graph, tracking_error
from ftf_offboard.supervisor.failsafe import formation_without

OFFSETS = np.array([[0.0, 1.0, 0.0], [-np.sqrt(3) / 2, -0.5, 0.0], [np.sqrt(3) / 2, -0.5, 0.0]])


@pytest.mark.parametrize("lost, members, pins, repinned", [
    (0, [1, 2], [1.0, 0.0], [1]),   # the pinned one: its neighbour inherits the pin
    (1, [0, 2], [1.0, 1.0], [2]),   # the middle one: the far end is cut off, pinned again
    (2, [0, 1], [1.0, 0.0], []),    # the end: nothing to do
])
def test_repin_keeps_every_remaining_vehicle_connected_to_the_leader(lost, members, pins, repinned) -> None:
    remaining = np.ones(3, dtype=bool)
    remaining[lost] = False
    membership = formation_without(Graph.path(3), OFFSETS, ConsensusGains(), remaining, "repin")
    assert membership.members.tolist() == members
    assert membership.formation.graph.pins.tolist() == pins
    assert membership.repinned.tolist() == repinned
    assert membership.formation.graph.reaches_leader()
    assert membership.to_land.size == 0


def test_land_policy_lands_the_followers_cut_off_from_the_leader() -> None:
    membership = formation_without(Graph.path(3), OFFSETS, ConsensusGains(), np.array([True, False, True]), "land")
    assert membership.members.tolist() == [0]
    assert membership.to_land.tolist() == [2]


def test_remaining_vehicles_keep_their_original_slots() -> None:
    """A vehicle on its slot p_d + Δ_i − Δ̄ (Δ̄ of the full formation) has zero error after a loss."""
    leader = np.array([1.0, 2.0, 5.0])
    slots = leader + OFFSETS - OFFSETS.mean(axis=0)
    membership = formation_without(Graph.path(3), OFFSETS, ConsensusGains(), np.array([False, True, True]))
    formation = membership.formation
    errors, _ = tracking_error(slots[1:], np.zeros((2, 3)), formation.offsets, leader + formation.leader_shift, np.zeros(3))
    np.testing.assert_allclose(errors, 0.0, atol=1e-12)
