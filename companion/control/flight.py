"""The whole control chain of one cycle, pure (no I/O): the companion and the offline
simulator both call it.

position loop → roll/pitch references (filtered) → three channel laws → wrench → allocation.
Single-axis missions skip the position loop and give the attitude references directly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from companion.control.allocation import Allocation, Wrench, allocate
from companion.control.barrier import READINGS, BarrierReading, ErrorBounds
from companion.control.channel import ChannelCommand, ChannelLaw, ChannelState, Reference
from companion.control.position import (
    PITCH_LIMITS_RAD,
    ROLL_LIMITS_RAD,
    PositionLoop,
    PositionLoopParams,
    PositionReference,
    ReferenceFilter,
)
from companion.control.prediction import RatePredictorParams, YawRatePredictor
from companion.control.registry import CIRCLE_IDS, make_attitude_law, make_yaw_law
from vehicle.model import RobotParams, nominal_drift


class VehicleState(NamedTuple):
    """Measured state: ZYX Euler (rad), FRD body rates (rad/s), NED position (m), velocity (m/s)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float
    x_m: float = 0.0
    y_m: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0


def euler_rates(s: VehicleState) -> tuple[float, float, float]:
    """ZYX Euler-angle rates (φ̇, θ̇, ψ̇), rad/s, from the FRD body rates.

    The paper's laws assume Φ̇ = Ω (small angles). On the circle the robot turns at
    0.2 rad/s while pitched ~−12°, where φ̇ − p = r·cos φ·tan θ ≈ −0.04 rad/s: enough to hold
    the roll error at its barrier. The controllers therefore get the exact Euler rates.
    """
    sp, cp = math.sin(s.roll_rad), math.cos(s.roll_rad)
    ct = math.cos(s.pitch_rad)
    qr = s.q_rad_s * sp + s.r_rad_s * cp
    return (
        s.p_rad_s + qr * math.sin(s.pitch_rad) / ct,
        s.q_rad_s * cp - s.r_rad_s * sp,
        qr / ct,
    )


class AttitudeReference(NamedTuple):
    """Direct attitude references (single-axis missions): rad, rad/s, rad/s²."""

    roll: Reference
    pitch: Reference
    yaw: Reference


class FlightOutput(NamedTuple):
    """One cycle's result: the three channel commands, the wrench and its allocation."""

    roll: ChannelCommand
    pitch: ChannelCommand
    yaw: ChannelCommand
    roll_ref: Reference
    pitch_ref: Reference
    yaw_ref: Reference
    wrench: Wrench
    allocation: Allocation


#: Gains changed from Tables 1–3 for the full plant. Table 3's yaw-angle loop (k1 = 10,
#: i1 = 2) is tuned on the lag-free SISO model; with the paddle wheels' 50 ms lag it makes
#: the yaw rate ring (circle: r std 0.028 rad/s and the yaw torque at its limit) where
#: k1 = 3, i1 = 0.5 gives 0.001 rad/s with the same tracking (bench/README: circle).
FULL_PLANT_GAINS: dict[str, dict[str, float]] = {"yaw": {"k1": 3.0, "i1": 0.5}}


#: Barrier reading of the full-plant laws. With the state-limit bounds the side is immaterial;
#: the scaled Q (gain 1 near zero) keeps the limits at every ±30 % mismatch corner with sensor
#: noise, where the unscaled one (gain 1/k(t)² near zero) does not (tests/sitl_plant/offline/
#: test_mismatch.py). The single-axis reproduction runs ``barrier.DEFAULT_READING``.
FULL_PLANT_READING = READINGS["standard-scaled"]

#: Error bounds derived from the roll and pitch state limits.
ROLL_STATE_BOUNDS = ErrorBounds(state_min=ROLL_LIMITS_RAD[0], state_max=ROLL_LIMITS_RAD[1])
PITCH_STATE_BOUNDS = ErrorBounds(state_min=PITCH_LIMITS_RAD[0], state_max=PITCH_LIMITS_RAD[1])


@dataclass(frozen=True, slots=True)
class FlightConfig:
    """Which laws run and with what limits.

    roll_law/pitch_law: ids of ``ATTITUDE_IDS``; yaw_law: id of ``YAW_IDS``.
    bounds: roll/pitch error bounds. Default: derived from the state limits (the robot's
    real constraint) rather than the paper's constant error bounds, for missions whose
    references move (see README).
    torque_limit_nm: per-channel torque limits (roll, pitch, yaw), N·m.
    ref_filter_rad_s: bandwidth of the roll/pitch reference filter, rad/s.
    reading: barrier reading of the roll/pitch laws. baseline_aids: see ``registry``.
    position_params: gains of the position loop.
    yaw_rate_horizon_s: age of the measured yaw rate at the instant the cycle's command acts, s:
    the yaw rate the laws see is predicted over it from the commanded yaw torque through the
    nominal wheel lag (``prediction.YawRatePredictor``). 0 (the default here: the offline
    simulator has no delay) gives the laws the measured rate, as the paper states them.
    """

    roll_law: str = "ntsmbc_rbf"
    pitch_law: str = "ntsmbc_rbf"
    yaw_law: str = "aismbc_rbf"
    roll_bounds: ErrorBounds = ROLL_STATE_BOUNDS
    pitch_bounds: ErrorBounds = PITCH_STATE_BOUNDS
    torque_limit_nm: tuple[float, float, float] = (1.5, 1.5, 0.8)
    ref_filter_rad_s: float = 8.0
    wheel_common_rad_s: float = 0.0
    gains: Mapping[str, Mapping[str, float]] = field(default_factory=lambda: dict(FULL_PLANT_GAINS))
    """Per-axis gain overrides: {"roll": {"k1": 1.0}, "pitch": {...}, "yaw": {...}}."""
    reading: BarrierReading = FULL_PLANT_READING
    baseline_aids: bool = True
    position_params: PositionLoopParams = field(default_factory=PositionLoopParams)
    yaw_rate_horizon_s: float = 0.0

    @classmethod
    def for_circle(cls, controller_id: str, **kw: Any) -> FlightConfig:
        """The circle scenario's configuration for a ``CIRCLE_IDS`` id."""
        att, yaw = CIRCLE_IDS[controller_id]
        return cls(roll_law=att, pitch_law=att, yaw_law=yaw, **kw)


@dataclass(slots=True)
class FlightController:
    """Position loop + attitude laws + allocation, with a nominal model for f0 and g."""

    config: FlightConfig = field(default_factory=FlightConfig)
    model: RobotParams = field(default_factory=RobotParams)
    position: PositionLoop = field(init=False)
    roll_law: ChannelLaw = field(init=False)
    pitch_law: ChannelLaw = field(init=False)
    yaw_law: ChannelLaw = field(init=False)
    _roll_filter: ReferenceFilter = field(init=False)
    _pitch_filter: ReferenceFilter = field(init=False)
    rate_predictor: YawRatePredictor = field(init=False)

    def __post_init__(self) -> None:
        c, m = self.config, self.model
        self.position = PositionLoop(model=m, params=c.position_params)
        tl, g, rd, aids = c.torque_limit_nm, c.gains, c.reading, c.baseline_aids
        self.roll_law = make_attitude_law(
            c.roll_law, m.m11, c.roll_bounds, tl[0], gains=g.get("roll"), reading=rd, baseline_aids=aids
        )
        self.pitch_law = make_attitude_law(
            c.pitch_law, m.m22, c.pitch_bounds, tl[1], gains=g.get("pitch"), reading=rd, baseline_aids=aids
        )
        self.yaw_law = make_yaw_law(c.yaw_law, m.m33, tl[2], gains=g.get("yaw"), baseline_aids=aids)
        self._roll_filter = ReferenceFilter(c.ref_filter_rad_s)
        self._pitch_filter = ReferenceFilter(c.ref_filter_rad_s)
        self.rate_predictor = YawRatePredictor(
            RatePredictorParams(c.yaw_rate_horizon_s, m.wheel_time_constant_s, m.m33)
        )

    def reset(self) -> None:
        self.__post_init__()

    def step(
        self, s: VehicleState, target: PositionReference | AttitudeReference, dt_s: float
    ) -> FlightOutput:
        """One control cycle of ``dt_s`` seconds (the time since the previous measurement)."""
        m = self.model
        if self.config.yaw_rate_horizon_s > 0.0:
            s = s._replace(r_rad_s=self.rate_predictor.predict(s.r_rad_s, dt_s))
        thrust = m.water_thrust_n(s.roll_rad, s.pitch_rad)
        if isinstance(target, PositionReference):
            sp = self.position.step(target, s.x_m, s.y_m, s.vx_m_s, s.vy_m_s, s.yaw_rad, thrust, dt_s)
            if self._roll_filter.y is None:  # start the filters from the measured attitude
                self._roll_filter.reset(s.roll_rad)
                self._pitch_filter.reset(s.pitch_rad)
            roll_ref = Reference(*self._roll_filter.step(sp.roll_rad, dt_s))
            pitch_ref = Reference(*self._pitch_filter.step(sp.pitch_rad, dt_s))
            yaw_ref = Reference(target.yaw_rad, target.yaw_rate_rad_s)
        else:
            roll_ref, pitch_ref, yaw_ref = target.roll, target.pitch, target.yaw
        f_roll, f_pitch, f_yaw = nominal_drift(m, s.p_rad_s, s.q_rad_s, s.r_rad_s, s.roll_rad, s.pitch_rad)
        d_roll, d_pitch, d_yaw = euler_rates(s)
        roll = self.roll_law.step(ChannelState(s.roll_rad, d_roll, f_roll), roll_ref, dt_s)
        pitch = self.pitch_law.step(ChannelState(s.pitch_rad, d_pitch, f_pitch), pitch_ref, dt_s)
        yaw = self.yaw_law.step(ChannelState(s.yaw_rad, d_yaw, f_yaw), yaw_ref, dt_s)
        wrench = Wrench(thrust, roll.torque_nm, pitch.torque_nm, yaw.torque_nm)
        alloc = allocate(wrench, m, self.config.wheel_common_rad_s)
        if self.config.yaw_rate_horizon_s > 0.0:
            wl, wr = alloc.speeds.wheels_rad_s
            self.rate_predictor.commanded(m.paddle_coeff / m.wheel_track_m * (wl - wr))
        return FlightOutput(roll, pitch, yaw, roll_ref, pitch_ref, yaw_ref, wrench, alloc)
