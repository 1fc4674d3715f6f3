"""The rules of one control tick, written once for B cases in lock-step ((B, n) arrays; B = 1 for ``simulate``).

Before the first tick, :func:`prime_controller` resets each case's controller from the case's own start.
A tick of the cases still running (:class:`harness.sim.lockstep.Lockstep` applies them in this order):

1. reference: each case's (q_ref, qd_ref, qdd_ref) at t (:class:`References`);
2. sensor: the true q plus each case's own seeded Gaussian noise, quantised (:class:`Sensor`); the harness draws
   the noise, so every engine sees the same sequence for the same seed;
3. controller: ``compute(BatchMeasurement)`` returns the commanded torque; a row with a NaN or infinite torque
   diverges there (:func:`nonfinite_rows`);
4. actuator: clip to each case's torque limits (:class:`TorqueLimits`; the engines' own clamps are off);
5. engine: hold that torque for ``control_dt / dt`` physics steps (the engine adds the plant's joint damping); a
   ``PhysicsError`` is a divergence at the next tick's time.

Every rule is elementwise per row, so a case's values do not depend on its batch. Each class keeps the rows of the
cases still running: ``keep(positions)`` drops the others when cases stop.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from harness.sim.inputs import CaseInputs

if TYPE_CHECKING:
    from plants import Plant

#: Noise is drawn for this many ticks at a time per case (the same values as one draw per tick:
#: ``rng.normal(0, 1, (K, n))`` yields the values of K draws of n).
NOISE_CHUNK_TICKS = 1024

_NO_ROWS = np.zeros(0, dtype=int)


class References:
    """The cases' references; constant targets are stacked once into a (B, n) array."""

    def __init__(self, inputs: Sequence[CaseInputs], n: int) -> None:
        constant = all(p.constant_target is not None for p in inputs)
        self.target = np.array([p.constant_target for p in inputs]) if constant else None
        self.functions = [p.reference for p in inputs]
        self._zeros = np.zeros((len(inputs), n))

    def keep(self, positions: np.ndarray) -> None:
        if self.target is not None:
            self.target = self.target[positions]
        self.functions = [self.functions[i] for i in positions]

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_ref, qd_ref, qdd_ref) of the running cases at ``t`` (s), each (running, n)."""
        if self.target is not None:
            running = len(self.target)
            zeros = self._zeros if running == len(self._zeros) else self._zeros[:running]
            return self.target, zeros, zeros
        values = [reference(t) for reference in self.functions]
        q, qd, qdd = (np.array([v[i] for v in values]) for i in range(3))
        return q, qd, qdd


class Sensor:
    """q measured = q + noise_std * N(0, 1) (each case's own ``numpy.random.default_rng(seed)``), then rounded to
    the case's quantisation step (0 = none); rad."""

    def __init__(self, inputs: Sequence[CaseInputs], n: int) -> None:
        self.noise = np.array([p.noise for p in inputs])
        self.noisy = np.array([p.use_noise for p in inputs])
        self.step = np.array([[p.quantization] for p in inputs])
        self.quantized = self.step[:, 0] > 0
        self._rngs = [np.random.default_rng(p.seed) if p.use_noise else None for p in inputs]
        self._draws = np.zeros((len(inputs), NOISE_CHUNK_TICKS, n)) if self.noisy.any() else None
        self._n = n
        self._summarise()

    def _summarise(self) -> None:
        """Whether all or some running cases are noisy or quantised (read every tick)."""
        self._all_noisy, self._some_noisy = bool(self.noisy.all()), bool(self.noisy.any())
        self._all_quantized, self._some_quantized = bool(self.quantized.all()), bool(self.quantized.any())

    def keep(self, positions: np.ndarray) -> None:
        self.noise, self.noisy = self.noise[positions], self.noisy[positions]
        self.step, self.quantized = self.step[positions], self.quantized[positions]
        self._rngs = [self._rngs[i] for i in positions]
        if self._draws is not None:
            self._draws = self._draws[positions]
        self._summarise()

    def measure(self, q: np.ndarray, k: int) -> np.ndarray:
        """The measured positions (running, n) at tick ``k`` of the true ``q`` (never written)."""
        measured = q if self._draws is None else self._noisy(q, k)
        if self._some_quantized:
            measured = self._quantize(measured)
        return measured

    def _noisy(self, q: np.ndarray, k: int) -> np.ndarray:
        column = k % NOISE_CHUNK_TICKS
        if column == 0:  # the next chunk of each noisy case's own stream
            for position in np.flatnonzero(self.noisy):
                self._draws[position] = self._rngs[position].normal(0.0, 1.0, (NOISE_CHUNK_TICKS, self._n))
        if self._all_noisy:
            return q + self._draws[:, column] * self.noise
        if not self._some_noisy:
            return q
        some = self.noisy
        measured = q.copy()
        measured[some] = q[some] + self._draws[some, column] * self.noise[some]
        return measured

    def _quantize(self, measured: np.ndarray) -> np.ndarray:
        some, step = self.quantized, self.step
        if self._all_quantized:
            return np.round(measured / step) * step
        measured = measured.copy()
        measured[some] = np.round(measured[some] / step[some]) * step[some]
        return measured


class TorqueLimits:
    """The harness's actuator: a symmetric clip of each case's commanded torque (N m; unlimited cases: inf)."""

    def __init__(self, inputs: Sequence[CaseInputs], n: int) -> None:
        self.limited = any(p.limits is not None for p in inputs)
        self.upper = np.array([np.full(n, np.inf) if p.limits is None else p.limits for p in inputs])
        self.lower = -self.upper

    def keep(self, positions: np.ndarray) -> None:
        self.upper, self.lower = self.upper[positions], self.lower[positions]

    def apply(self, tau_cmd: np.ndarray) -> np.ndarray:
        """The applied torque (running, n): ``tau_cmd`` clipped (itself when no case is limited)."""
        if not self.limited:
            return tau_cmd
        return np.minimum(np.maximum(tau_cmd, self.lower), self.upper)


def nonfinite_rows(tau_cmd: np.ndarray) -> np.ndarray:
    """The rows (positions) of a (running, n) torque holding a NaN or an infinity: the cases that diverge."""
    if math.isfinite(tau_cmd.sum()):  # any NaN or inf makes the sum non-finite (so may an overflow)
        return _NO_ROWS
    return np.flatnonzero(~np.all(np.isfinite(tau_cmd), axis=1))


def prime_controller(controller: Any, plant: "Plant", q_start: np.ndarray, control_dt: float) -> None:
    """Reset ``controller`` for a run from ``q_start`` (n,) rad at ``control_dt`` s. A controller's reset hands
    plant.q0 to its estimator as the history before the first sample, so it is given the run's own start (a
    finite-difference estimator primed elsewhere reads the gap as a huge velocity)."""
    start = tuple(q_start.tolist())
    controller.reset(plant if start == tuple(plant.q0) else plant.with_(q0=start), control_dt)
