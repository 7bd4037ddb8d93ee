"""The distributed agent computes exactly the centralized law (10), row by row."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftf_offboard.bus.agent import AgentSpec, agent_acceleration
from ftf_offboard.laws import ConsensusGains, Graph, consensus_acceleration

NAMES = ("a", "b", "c", "d")
ADJACENCY = np.array([[0, 1, 0, 2], [1, 0, 1, 0], [0, 1, 0, 0], [2, 0, 0, 0]], dtype=float)
PINS = np.array([1.0, 0.0, 0.5, 0.0])
OFFSETS = np.array([[0, 1, 0], [-0.8, -0.5, 0], [0.8, -0.5, 0], [0, 0, 1.0]])


def _spec(i: int, scheme: str) -> AgentSpec:
    return AgentSpec(
        name=NAMES[i],
        neighbour_weights={NAMES[j]: ADJACENCY[i, j] for j in range(4) if ADJACENCY[i, j] > 0},
        pin=PINS[i],
        offsets={n: OFFSETS[k] for k, n in enumerate(NAMES)},
        gains=ConsensusGains(),
        scheme=scheme,
    )


@settings(max_examples=50, deadline=None)
@given(
    arrays(np.float64, (4, 3), elements=st.floats(-20, 20)),
    arrays(np.float64, (4, 3), elements=st.floats(-3, 3)),
    st.sampled_from(["fixed_time", "finite_time", "linear"]),
)
def test_each_agent_matches_its_row_of_the_centralized_law(positions: np.ndarray, velocities: np.ndarray, scheme: str) -> None:
    leader = (np.array([1.0, 2.0, 5.0]), np.array([0.5, 0.0, 0.0]), np.array([0.0, -0.1, 0.0]))
    central = consensus_acceleration(positions, velocities, Graph.from_adjacency(ADJACENCY, PINS), OFFSETS, *leader, ConsensusGains(), scheme)
    for i in range(4):
        spec = _spec(i, scheme)
        heard = {n: (positions[NAMES.index(n)], velocities[NAMES.index(n)]) for n in spec.neighbour_weights}
        np.testing.assert_allclose(agent_acceleration(spec, positions[i], velocities[i], heard, leader), central[i], rtol=1e-9, atol=1e-9)


def test_an_unheard_neighbour_is_left_out_of_the_sum() -> None:
    positions = np.array([[0.0, 0, 0], [3.0, 0, 0], [0, 0, 0], [0, 0, 5.0]])
    velocities = np.zeros((4, 3))
    leader = (np.zeros(3), np.zeros(3), np.zeros(3))
    spec = _spec(0, "linear")
    both = agent_acceleration(spec, positions[0], velocities[0], {"b": (positions[1], velocities[1]), "d": (positions[3], velocities[3])}, leader)
    only_b = agent_acceleration(spec, positions[0], velocities[0], {"b": (positions[1], velocities[1])}, leader)
    assert not np.allclose(both, only_b)
    isolated = Graph.from_adjacency(np.array([[0, 1.0], [1.0, 0]]), np.array([1.0, 0]))
    expected = consensus_acceleration(positions[:2], velocities[:2], isolated, OFFSETS[:2], *leader, ConsensusGains(), "linear")[0]
    # The linear scheme pins with −b·kp·(e + e); the agent's e_i uses the whole formation's Δ̄
    # where the two-vehicle law used the pair's mean offset, which shifts μ by 2·kp·b·(mean − Δ̄).
    shift = 2 * ConsensusGains().kp * PINS[0] * (OFFSETS[:2].mean(axis=0) - OFFSETS.mean(axis=0))
    np.testing.assert_allclose(only_b, expected + shift, atol=1e-12)
