"""Prediction of the yaw rate over the loop's known delay (a Smith-type predictor), pure.

The yaw-rate loop (AISMBC on the paddle wheels) is designed on the delay-free model; its inner
loop crosses over near 30 rad/s, above the wheels' 50 ms lag (20 rad/s), with little phase
margin: a few milliseconds of pure delay between the rate the law sees and the torque it
commands make it ring (docs/paper.md §8). A real robot has that delay: the autopilot's gyro
low-pass (PX4's IMU_GYRO_CUTOFF, a second-order Butterworth, group delay √2/(2π f_c), 5.6 ms at
40 Hz), the age of the ATTITUDE sample at the control instant, and the CAN path to the drives.

The predictor gives the law the rate at the instant its command acts,

    r̂(t) = r_m + (1/m33) ∫_{t−H}^{t} T̂(σ) dσ + d̂·H,

where r_m is the measured rate, taken as the true rate H seconds ago, T̂ the yaw torque of the
wheels as the nominal model has it (the commanded torques, each held for its cycle, through the
wheels' first-order lag), and d̂ the rest of the yaw acceleration (drift, damping, disturbance,
model error), estimated from how the measured rate moved against the model. The model only has
to be right over H (a few ms), so its errors enter as H times an acceleration error; d̂ removes
the bias a constant disturbance would otherwise leave (a plain Smith predictor on an integrating
plant keeps one). H = 0 gives r̂ = r_m, the law as the paper states it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field


def butterworth2_group_delay_s(cutoff_hz: float) -> float:
    """Low-frequency group delay of a second-order Butterworth low-pass, s: √2 / (2π f_c).

    0 for ``cutoff_hz`` ≤ 0 (PX4's convention for a disabled filter)."""
    if cutoff_hz <= 0.0:
        return 0.0
    return math.sqrt(2.0) / (2.0 * math.pi * cutoff_hz)


@dataclass(frozen=True, slots=True)
class RatePredictorParams:
    """horizon_s: H, the age of the measured rate at the instant the command acts, s (0 = off).
    wheel_time_constant_s: the wheels' first-order lag, s. inertia_kgm2: nominal m33, kg·m².
    disturbance_time_constant_s: low-pass of the acceleration-residual estimate d̂, s."""

    horizon_s: float = 0.0
    wheel_time_constant_s: float = 0.05
    inertia_kgm2: float = 0.133
    disturbance_time_constant_s: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizon_s) and 0.0 <= self.horizon_s <= 0.1):
            raise ValueError(f"horizon_s must be in [0, 0.1] s, got {self.horizon_s!r}")
        for name in ("wheel_time_constant_s", "inertia_kgm2", "disturbance_time_constant_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v!r}")


class _Hold:
    """One cycle of the torque model: commanded torque ``u`` (N·m) held from ``t0`` for ``dt``
    seconds, the lagged torque starting at ``y0`` (N·m)."""

    __slots__ = ("dt", "t0", "u", "y0")

    def __init__(self, t0: float, dt: float, u: float, y0: float) -> None:
        self.t0, self.dt, self.u, self.y0 = t0, dt, u, y0


@dataclass(slots=True)
class YawRatePredictor:
    """r̂ from the measured yaw rate and the history of commanded yaw torques (module docstring).

    Per cycle: :meth:`predict` with the new measurement and the time since the previous one,
    then :meth:`commanded` with the torque the cycle commanded (held until the next cycle).
    """

    params: RatePredictorParams = field(default_factory=RatePredictorParams)
    _t: float = 0.0
    _u: float = 0.0
    _y: float = 0.0
    _r_prev: float | None = None
    _d_hat: float = 0.0
    _holds: deque[_Hold] = field(default_factory=deque)

    def reset(self) -> None:
        self._t = self._u = self._y = self._d_hat = 0.0
        self._r_prev = None
        self._holds.clear()

    @property
    def disturbance_rad_s2(self) -> float:
        """d̂, the yaw acceleration the torque model does not explain, rad/s²."""
        return self._d_hat

    def _torque_integral(self, a: float, b: float) -> float:
        """∫_a^b T̂(σ) dσ on the model's clock, N·m·s (0 before the first hold: wheels at rest)."""
        tau = self.params.wheel_time_constant_s
        total = 0.0
        for h in self._holds:
            x, y = max(a, h.t0), min(b, h.t0 + h.dt)
            if y <= x:
                continue
            total += h.u * (y - x) + (h.y0 - h.u) * tau * (
                math.exp(-(x - h.t0) / tau) - math.exp(-(y - h.t0) / tau)
            )
        return total

    def predict(self, r_meas_rad_s: float, dt_s: float) -> float:
        """r̂ at this control instant, rad/s, from the measured rate and the time since the last
        measurement (the previous command's hold), s."""
        p = self.params
        if p.horizon_s <= 0.0:
            return r_meas_rad_s
        if self._r_prev is not None and dt_s > 0.0:
            # the previous cycle's command has been held for dt_s
            self._holds.append(_Hold(self._t, dt_s, self._u, self._y))
            self._y = self._u + (self._y - self._u) * math.exp(-dt_s / p.wheel_time_constant_s)
            self._t += dt_s
            t0 = self._t - p.horizon_s
            explained = self._torque_integral(t0 - dt_s, t0) / p.inertia_kgm2
            residual = (r_meas_rad_s - self._r_prev - explained) / dt_s
            self._d_hat += dt_s / (p.disturbance_time_constant_s + dt_s) * (residual - self._d_hat)
            keep = self._t - p.horizon_s - 2.0 * dt_s
            while self._holds and self._holds[0].t0 + self._holds[0].dt < keep:
                self._holds.popleft()
        self._r_prev = r_meas_rad_s
        ahead = self._torque_integral(self._t - p.horizon_s, self._t) / p.inertia_kgm2
        return r_meas_rad_s + ahead + self._d_hat * p.horizon_s

    def commanded(self, torque_nm: float) -> None:
        """The yaw torque this cycle commanded, N·m (held until the next :meth:`predict`)."""
        self._u = torque_nm if math.isfinite(torque_nm) else 0.0
