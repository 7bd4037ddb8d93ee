"""A shard of vehicles in one process computes exactly the centralized law (10), its rows at once:
the shard's own vehicles from its telemetry, their neighbours in other shards as heard."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftf_offboard.bus.agent import AgentSpec, agent_acceleration
from ftf_offboard.bus.shard import (
    ShardSpec,
    hops_to_leader,
    repinned,
    shard_acceleration,
)
from ftf_offboard.laws import ConsensusGains, Graph, consensus_acceleration
from ftf_offboard.supervisor import failsafe

NAMES = ("a", "b", "c", "d", "e", "f")
ADJACENCY = np.array([
    [0, 1, 0, 2, 0, 0],
    [1, 0, 1, 0, 0, 1.5],
    [0, 1, 0, 0, 1, 0],
    [2, 0, 0, 0, 1, 0],
    [0, 0, 1, 1, 0, 0],
    [0, 1.5, 0, 0, 0, 0],
], dtype=float)
PINS = np.array([1.0, 0.0, 0.5, 0.0, 0.0, 0.0])
GRAPH = Graph.from_adjacency(ADJACENCY, PINS)
OFFSETS = np.array([[0, 1, 0], [-0.8, -0.5, 0], [0.8, -0.5, 0], [0, 0, 1.0], [2, 0, 0], [0, -2, 0.5]])
LEADER = (np.array([1.0, 2.0, 5.0]), np.array([0.5, 0.0, 0.0]), np.array([0.0, -0.1, 0.0]))
SHARDINGS = [((0, 1, 2, 3, 4, 5),), ((0, 1), (2, 3), (4, 5)), ((0, 3, 5), (1, 2, 4)), ((0,), (1,), (2, 3, 4, 5))]
"""Ways to split the six vehicles over processes: all in one, pairs, two triples, singles."""


def _spec(local: tuple[int, ...], scheme: str = "fixed_time") -> ShardSpec:
    return ShardSpec(NAMES, local, GRAPH, OFFSETS, ConsensusGains(), scheme)


def _heard(spec: ShardSpec, positions: np.ndarray, velocities: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    return {name: (positions[NAMES.index(name)], velocities[NAMES.index(name)]) for name in spec.heard}


def _shard_rows(local: tuple[int, ...], positions: np.ndarray, velocities: np.ndarray, scheme: str) -> np.ndarray:
    spec = _spec(local, scheme)
    members = np.arange(len(local))
    return shard_acceleration(spec, members, positions[list(local)], velocities[list(local)],
                              _heard(spec, positions, velocities), LEADER)


@settings(max_examples=50, deadline=None)
@given(
    arrays(np.float64, (6, 3), elements=st.floats(-20, 20)),
    arrays(np.float64, (6, 3), elements=st.floats(-3, 3)),
    st.sampled_from(["fixed_time", "finite_time", "linear"]),
    st.sampled_from(SHARDINGS),
)
def test_every_shard_matches_its_rows_of_the_centralized_law(positions: np.ndarray, velocities: np.ndarray,
                                                             scheme: str, sharding: tuple[tuple[int, ...], ...]) -> None:
    central = consensus_acceleration(positions, velocities, GRAPH, OFFSETS, *LEADER, ConsensusGains(), scheme)
    for local in sharding:
        np.testing.assert_allclose(_shard_rows(local, positions, velocities, scheme), central[list(local)],
                                   rtol=0, atol=1e-12)


def test_a_shard_of_every_vehicle_is_the_centralized_law() -> None:
    rng = np.random.default_rng(7)
    positions, velocities = rng.normal(0, 5, (6, 3)), rng.normal(0, 1, (6, 3))
    spec = _spec(tuple(range(6)))
    assert spec.heard == ()
    mu = shard_acceleration(spec, np.arange(6), positions, velocities, {}, LEADER)
    central = consensus_acceleration(positions, velocities, GRAPH, OFFSETS, *LEADER, ConsensusGains())
    np.testing.assert_allclose(mu, central, rtol=0, atol=1e-12)


def test_a_one_vehicle_shard_is_the_agents_row() -> None:
    rng = np.random.default_rng(3)
    positions, velocities = rng.normal(0, 5, (6, 3)), rng.normal(0, 1, (6, 3))
    for i, name in enumerate(NAMES):
        spec = _spec((i,))
        agent = AgentSpec(name, {NAMES[j]: ADJACENCY[i, j] for j in range(6) if ADJACENCY[i, j] > 0}, PINS[i],
                          dict(zip(NAMES, OFFSETS)))
        heard = _heard(spec, positions, velocities)
        assert set(spec.heard) == set(agent.neighbour_weights)
        np.testing.assert_allclose(shard_acceleration(spec, [0], positions[[i]], velocities[[i]], heard, LEADER),
                                   agent_acceleration(agent, positions[i], velocities[i], heard, LEADER)[None, :],
                                   rtol=0, atol=1e-12)


def test_the_shard_hears_only_its_neighbours_in_other_shards() -> None:
    assert _spec((0, 1)).heard == ("c", "d", "f")
    assert _spec((2, 3)).heard == ("a", "b", "e")
    assert _spec((4, 5)).heard == ("b", "c", "d")
    assert _spec((0, 1)).names == ("a", "b") and _spec((0, 1)).name == "a"
    assert _spec((1,)).neighbours_of("b") == ["a", "c", "f"] and _spec((1,)).pin("c") == 0.5


@pytest.mark.parametrize(("local", "members", "absent"), [
    ((0, 1), [0, 1], "d"),   # a remote neighbour not heard (stale, landed, not in formation)
    ((0, 1, 3), [0, 1], "d"),  # a vehicle of the shard that no longer flies the formation
])
def test_a_vehicle_neither_flown_nor_heard_is_left_out_as_by_the_supervisor(local: tuple[int, ...], members: list[int],
                                                                            absent: str) -> None:
    """The supervisor's graph without that vehicle (:func:`failsafe.formation_without`, each
    vehicle on its slot of the whole formation), row for row."""
    rng = np.random.default_rng(11)
    positions, velocities = rng.normal(0, 5, (6, 3)), rng.normal(0, 1, (6, 3))
    spec = _spec(local)
    flown = [local[k] for k in members]
    heard = {name: state for name, state in _heard(spec, positions, velocities).items() if name != absent}
    mu = shard_acceleration(spec, members, positions[flown], velocities[flown], heard, LEADER)

    remaining = np.array([name != absent for name in NAMES])
    without = failsafe.formation_without(GRAPH, OFFSETS, ConsensusGains(), remaining)
    assert without.repinned.size == 0 and without.to_land.size == 0
    kept = without.members
    central = consensus_acceleration(positions[kept], velocities[kept], without.formation.graph, without.formation.offsets,
                                     LEADER[0] + without.formation.leader_shift, LEADER[1], LEADER[2], ConsensusGains())
    rows = [int(np.flatnonzero(kept == vehicle)[0]) for vehicle in flown]
    np.testing.assert_allclose(mu, central[rows], rtol=0, atol=1e-12)


def test_a_shard_refuses_repeated_or_unordered_vehicles() -> None:
    with pytest.raises(ValueError, match="distinct and ascending"):
        _spec((1, 1))
    with pytest.raises(ValueError, match="distinct and ascending"):
        _spec((2, 1))


@pytest.mark.parametrize(("local", "members", "heard", "hops"), [
    ((1, 3, 5), [0, 1, 2], {"a": 0, "c": 0, "e": 1}, [1, 1, 2]),
    ((1, 3, 5), [0, 1, 2], {}, [6, 6, 6]),              # b–f and d alone: cut off
    ((1, 3, 5), [0, 1, 2], {"e": 1}, [6, 2, 6]),        # d reaches a pin through e; b and f do not
    ((1, 3, 5), [0, 1, 2], {"e": None}, [6, 1, 6]),     # a sender that does not say counts as pinned
    ((1, 3, 5), [0, 1, 2], {"c": 5}, [6, 6, 6]),        # c's count rises past ours: the chain counts to n
    ((0, 1), [0, 1], {}, [0, 1]),                       # b through a, which is pinned
    ((0, 1), [1], {}, [6]),                             # a landed: b is alone
    ((0, 1, 2, 3, 4, 5), [1, 2, 3, 4, 5], {}, [1, 0, 2, 1, 2]),  # a landed: b and e next to c, d and f one further
    ((5,), [0], {}, [6]),
    ((5,), [0], {"b": 2}, [3]),
])
def test_a_shard_counts_each_vehicles_hops_to_a_configured_pin(local: tuple[int, ...], members: list[int],
                                                              heard: dict[str, int | None], hops: list[int]) -> None:
    assert hops_to_leader(_spec(local), members, heard).tolist() == hops


def test_repinning_pins_every_cut_off_vehicle_with_the_largest_configured_pin() -> None:
    spec = _spec((1, 3, 5))
    pins = repinned(spec, [0, 1, 2], np.array([True, False, True]))
    assert pins.tolist() == [1.0, 1.0, 0.5, 0.0, 0.0, 1.0]
    np.testing.assert_array_equal(repinned(spec, [0, 1, 2], np.zeros(3, dtype=bool)), PINS)


@settings(max_examples=100, deadline=None)
@given(arrays(bool, 6))
def test_one_shard_of_the_whole_formation_is_cut_off_as_by_the_supervisor(remaining: np.ndarray) -> None:
    """With every vehicle in one shard, the members whose hop count reaches the formation's size
    are the ones the supervisor's ``land`` policy lands."""
    members = np.flatnonzero(remaining)
    cut_off = hops_to_leader(_spec(tuple(range(6))), members, {}) >= 6
    landed = failsafe.formation_without(GRAPH, OFFSETS, ConsensusGains(), remaining, failsafe.LAND)
    assert members[cut_off].tolist() == landed.to_land.tolist()


@settings(max_examples=50, deadline=None)
@given(st.sampled_from(SHARDINGS), arrays(bool, 6))
def test_the_hop_counts_of_shards_exchanged_tick_by_tick_settle_on_the_whole_formations(
        sharding: tuple[tuple[int, ...], ...], remaining: np.ndarray) -> None:
    """Shards that hear each other's counts once per tick (a distance vector) settle within n
    rounds on the counts the whole formation in one process computes, cut-off chains included."""
    whole = np.full(6, 6)
    whole[remaining] = hops_to_leader(_spec(tuple(range(6))), np.flatnonzero(remaining), {})
    published = np.zeros(6, dtype=np.int64)
    for _ in range(3 * 6):
        counted = np.full(6, 6)
        for local in sharding:
            spec = _spec(local)
            members = [k for k, vehicle in enumerate(local) if remaining[vehicle]]
            heard = {name: int(published[NAMES.index(name)]) for name in spec.heard if remaining[NAMES.index(name)]}
            if members:
                counted[[local[k] for k in members]] = hops_to_leader(spec, members, heard)
        published = counted
    np.testing.assert_array_equal(published, whole)
