"""Loop timing of a node: jitter, step duration, overruns and the achieved rate, cheaply kept per loop.

Per loop only two numbers go into fixed rings (no allocation); percentiles are computed when the heartbeat
asks, at most a few times a second.
"""

from __future__ import annotations

import collections

import numpy as np

WINDOW = 2048          # loops the percentiles are taken over
RATE_WINDOW_S = 1.0    # the achieved rate is measured over about this much wall time


class LoopStats:
    def __init__(self, target_rate_hz: float = 0.0) -> None:
        self.target_rate_hz = target_rate_hz
        self.loops = 0
        self.overruns = 0
        self._jitter_ns = np.zeros(WINDOW, dtype=np.int64)
        self._step_ns = np.zeros(WINDOW, dtype=np.int64)
        self._stamps: collections.deque[int] = collections.deque()  # wall ns of recent loops

    def record(self, jitter_ns: int, step_ns: int, wall_ns: int, overrun: bool = False) -> None:
        i = self.loops % WINDOW
        self._jitter_ns[i] = abs(jitter_ns)
        self._step_ns[i] = step_ns
        self.loops += 1
        self.overruns += int(overrun)
        self._stamps.append(wall_ns)
        horizon = wall_ns - int(RATE_WINDOW_S * 1e9)
        while len(self._stamps) > 2 and self._stamps[0] < horizon:
            self._stamps.popleft()

    def rate_hz(self, now_ns: int) -> float:
        if len(self._stamps) < 2:
            return 0.0
        span = max(now_ns, self._stamps[-1]) - self._stamps[0]
        return (len(self._stamps) - 1) / (span * 1e-9) if span > 0 else 0.0

    def percentiles_us(self) -> tuple[float, float, float]:
        """(jitter p50, jitter p99, step p99) in microseconds over the last WINDOW loops."""
        n = min(self.loops, WINDOW)
        if n == 0:
            return 0.0, 0.0, 0.0
        jitter = self._jitter_ns[:n]
        p50, p99 = np.percentile(jitter, [50, 99])
        return float(p50) * 1e-3, float(p99) * 1e-3, float(np.percentile(self._step_ns[:n], 99)) * 1e-3

    def jitter_samples_us(self) -> np.ndarray:
        """The raw jitter ring (benchmarks), in microseconds."""
        return self._jitter_ns[:min(self.loops, WINDOW)] * 1e-3
