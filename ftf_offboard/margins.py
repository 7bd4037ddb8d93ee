"""Stability margins of the position loop against an autopilot's inner loop (``check``).

Each mode of the follower graph, an eigenvalue λ of L + B, is a double integrator closed by
(10) linearized at unit error (slopes kp(α1 + α1') and kd(α2 + α2') for the fixed-time scheme),
through the inner loop G(s) = e^(−s(τ + P/2)) / (1 + sT) (dead time τ, the hold of the control
period P, the lag T: the tilt's on the horizontal axes, the thrust's on the vertical one). With prediction over the horizon h = τ + T
(:mod:`ftf_offboard.laws.inner_loop`) the law acts on p + v h + a h²/2, v + a h, so the loop is

    L(s) = λ [k_p (1/s² + h/s + h²/2) + k_d (1/s + h)] G(s),

and without it L(s) = λ (k_p/s² + k_d/s) G(s). The phase margin (at |L| = 1) and the gain
margin (at ∠L = −180°) are read on a frequency grid. A gain margin below 1 means the loop
cycles at the tilt limit; the α1 < 1 terms raise the gain near zero error, so a margin close to
1 also means a small residual cycle. These are linear estimates, not the theorem's guarantees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ftf_offboard.laws.consensus import ConsensusGains
from ftf_offboard.laws.graph import Graph
from ftf_offboard.laws.inner_loop import InnerLoopModel

_FREQUENCIES_RAD_S = np.logspace(-3, 3, 6000)


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one graph mode: ``phase_margin_deg`` (None if |L| never crosses 1) and
    ``gain_margin`` (None if the phase never reaches −180°), with their frequencies in rad/s."""

    eigenvalue: float
    phase_margin_deg: float | None
    crossover_rad_s: float | None
    gain_margin: float | None
    phase_crossover_rad_s: float | None


def linearized_gains(gains: ConsensusGains, scheme: str) -> tuple[float, float]:
    """Slopes of (10)'s position and velocity terms at unit error for ``scheme`` (per unit of λ)."""
    kp, kd = float(np.max(gains.kp)), float(np.max(gains.kd))
    if scheme == "fixed_time":
        return kp * (gains.alpha1 + gains.alpha1_prime), kd * (gains.alpha2 + gains.alpha2_prime)
    if scheme == "finite_time":
        return kp * gains.alpha1, kd * gains.alpha2
    return 2.0 * kp, 2.0 * kd


HORIZONTAL_AXIS = 0
VERTICAL_AXIS = 2
"""Axis indices of :attr:`InnerLoopModel.delays_s` (x and y share their tilt response; z is the thrust's)."""


def loop_margins(eigenvalue: float, kp: float, kd: float, model: InnerLoopModel, period_s: float,
                 predict: bool, axis: int = HORIZONTAL_AXIS) -> LoopMargins:
    """Phase and gain margins of one mode λ = ``eigenvalue`` on one axis (see the module
    docstring): the horizontal axes' dead time and tilt lag, or with ``axis`` =
    :data:`VERTICAL_AXIS` the vertical one's (the thrust's dead time and lag)."""
    s = 1j * _FREQUENCIES_RAD_S
    delay, lag = float(model.delays_s[axis]), float(model.time_constants_s[axis])
    inner = np.exp(-s * (delay + 0.5 * period_s)) / (1.0 + s * lag)
    h = delay + lag if predict else 0.0
    law = kp * (1.0 / s ** 2 + h / s + h * h / 2.0) + kd * (1.0 / s + h)
    loop = eigenvalue * law * inner
    magnitude = np.abs(loop)
    phase = np.unwrap(np.angle(loop))
    phase_margin = crossover = gain_margin = phase_crossover = None
    above = np.flatnonzero(magnitude >= 1.0)
    if above.size and above[-1] + 1 < magnitude.size:
        k = above[-1]
        crossover = float(_FREQUENCIES_RAD_S[k])
        phase_margin = float(math.degrees(phase[k]) + 180.0)
    below = np.flatnonzero(phase <= -math.pi)
    if below.size:
        k = below[0]
        phase_crossover = float(_FREQUENCIES_RAD_S[k])
        gain_margin = float(1.0 / magnitude[k])
    return LoopMargins(eigenvalue, phase_margin, crossover, gain_margin, phase_crossover)


def graph_eigenvalues(graph: Graph) -> np.ndarray:
    """The eigenvalues of L + B (Laplacian of the a_ij plus diag(b_i)), ascending, ``(n,)``.

    Each is one mode of the formation error under (10); all are > 0 under Assumption 3."""
    matrix = np.diag(graph.pins.copy())
    np.add.at(matrix, (graph.edges_i, graph.edges_i), graph.weights)
    np.add.at(matrix, (graph.edges_j, graph.edges_j), graph.weights)
    np.add.at(matrix, (graph.edges_i, graph.edges_j), -graph.weights)
    np.add.at(matrix, (graph.edges_j, graph.edges_i), -graph.weights)
    return np.sort(np.linalg.eigvalsh(matrix))


def mode_time_constant(eigenvalue: float, kp: float, kd: float) -> float:
    """Time constant (s) of one graph mode λ under (10) linearized with slopes ``kp``, ``kd``
    (:func:`linearized_gains`): the slower root of s² + λ kd s + λ kp = 0.

    Underdamped (λ kd² < 4 kp) the roots decay as e^(−λ kd t/2): τ = 2/(λ kd), so a mode
    10× weaker is 10× slower; overdamped the slower root tends to −kp/kd."""
    damping, stiffness = eigenvalue * kd, eigenvalue * kp
    discriminant = damping * damping - 4.0 * stiffness
    slow_rate = (damping / 2.0 if discriminant < 0.0
                 else (damping - math.sqrt(discriminant)) / 2.0)
    return 1.0 / slow_rate
