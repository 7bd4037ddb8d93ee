"""Hypothesis properties of sig, the graph and the consensus law."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ftf_offboard.laws import SCHEMES, ConsensusGains, Graph, consensus_acceleration, sig

magnitudes = st.one_of(st.just(0.0), st.floats(1e-6, 1e3))
values = st.builds(lambda magnitude, negative: -magnitude if negative else magnitude,
                   magnitudes, st.booleans())
"""Zero or 1e-6 ≤ |x| ≤ 1e3: no underflow of |x|^a to 0, which would rightly lose the sign."""
exponents = st.floats(0.05, 3.0)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.integers(1, 12), elements=values), exponents)
def test_sig_is_odd_and_has_the_right_magnitude(x: np.ndarray, a: float) -> None:
    result = sig(x, a)
    assert np.allclose(sig(-x, a), -result)
    assert np.allclose(np.abs(result), np.abs(x) ** a)
    assert np.all(np.sign(result) == np.sign(x))


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 8), st.data())
def test_edge_terms_cancel_over_the_formation(n: int, data: st.DataObject) -> None:
    states = data.draw(arrays(np.float64, (4, n, 3), elements=st.floats(-50, 50)))
    positions, velocities, offsets, _ = states
    scheme = data.draw(st.sampled_from(SCHEMES))
    leader_acceleration = np.array([0.3, -0.1, 0.2])
    unpinned = Graph.ring(n, pinned=())
    mu = consensus_acceleration(positions, velocities, unpinned, offsets, np.zeros(3),
                                np.zeros(3), leader_acceleration, ConsensusGains(), scheme)
    assert np.allclose(mu.sum(axis=0), n * leader_acceleration, atol=1e-6 * (1 + np.abs(mu).max()))


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 7), st.data())
def test_consensus_is_equivariant_under_relabelling(n: int, data: st.DataObject) -> None:
    positions, velocities, offsets = data.draw(
        arrays(np.float64, (3, n, 3), elements=st.floats(-20, 20)))
    order = np.array(data.draw(st.permutations(range(n))))
    graph = Graph.ring(n, pinned=(0,))
    inverse = np.argsort(order)
    relabelled = Graph(inverse[graph.edges_i], inverse[graph.edges_j], graph.weights,
                       graph.pins[order])
    leader = (np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.0, -0.1]), np.zeros(3))
    mu = consensus_acceleration(positions, velocities, graph, offsets, *leader, ConsensusGains())
    mu_relabelled = consensus_acceleration(positions[order], velocities[order], relabelled,
                                           offsets[order], *leader, ConsensusGains())
    assert np.allclose(mu_relabelled, mu[order])


def test_repeated_graph_holds_independent_copies() -> None:
    copies = Graph.path(3).repeated(3)
    assert copies.n == 9 and not copies.is_connected() and copies.reaches_leader()
    assert np.array_equal(copies.pins, [1, 0, 0] * 3)
    assert np.array_equal(copies.neighbours(4), [3, 5])
