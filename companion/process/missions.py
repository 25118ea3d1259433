"""Missions: the reference the controller follows, as a function of mission time (s).

Each mission is built at mission start from the measured pose, so `hold` keeps where the
robot is. References are NED positions (m) and ZYX angles (rad).

- ``hold``: level, keep position and heading.
- ``circle``: docs/paper.md §5, x_r = R sin ωt, y_r = −R cos ωt, ψ_d = atan2(ẏ_r, ẋ_r).
- ``attitude-steps``: roll/pitch steps every 5 s (within the limits), heading held; the
  steps pass through a critically damped filter so the laws get smooth ẏ_d, ÿ_d.
- ``attitude-sine``: the paper's single-axis references φ_d = 0.1745 sin 0.5t,
  θ_d = 0.1396 sin 0.5t − 0.0873 together, heading held.
- ``yaw-rate``: ψ_d = ψ0 + ω t (the paper's yaw scenario), level.
- ``waypoints``: straight legs between the configured NED points at the cruise speed,
  heading along the leg.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

from companion.control.channel import Reference
from companion.control.flight import AttitudeReference, VehicleState
from companion.control.position import PositionReference, ReferenceFilter, circle_reference
from companion.process.settings import MISSION_NAMES, MissionSettings

Target = PositionReference | AttitudeReference

MISSIONS = MISSION_NAMES
POSITION_MISSIONS = ("hold", "circle", "waypoints")

#: (roll, pitch) steps of the attitude-steps mission, rad.
ATTITUDE_STEPS: tuple[tuple[float, float], ...] = (
    (0.10, -0.05),
    (-0.10, -0.15),
    (0.0, 0.03),
    (0.15, -0.20),
    (0.0, 0.0),
)


@dataclass
class Mission:
    """A mission: ``target(t_s)`` for 0 ≤ t_s ≤ duration_s."""

    name: str
    duration_s: float
    target: Callable[[float], Target]

    @property
    def uses_position(self) -> bool:
        """True for the missions that follow NED positions (they need LOCAL_POSITION_NED)."""
        return self.name in POSITION_MISSIONS

    def done(self, t_s: float) -> bool:
        return t_s >= self.duration_s


@dataclass
class _Steps:
    yaw_rad: float
    period_s: float = 5.0
    roll: ReferenceFilter = field(default_factory=lambda: ReferenceFilter(4.0, 0.0))
    pitch: ReferenceFilter = field(default_factory=lambda: ReferenceFilter(4.0, 0.0))
    _t: float = 0.0

    def __call__(self, t_s: float) -> AttitudeReference:
        k = int(t_s // self.period_s) % len(ATTITUDE_STEPS)
        dt = max(t_s - self._t, 0.0)
        self._t = t_s
        r, p = ATTITUDE_STEPS[k]
        return AttitudeReference(
            Reference(*self.roll.step(r, dt)), Reference(*self.pitch.step(p, dt)), Reference(self.yaw_rad)
        )


def _waypoints(points: tuple[tuple[float, float], ...], speed: float) -> Callable[[float], PositionReference]:
    legs = []
    t0 = 0.0
    for (x0, y0), (x1, y1) in itertools.pairwise(points):
        length = math.hypot(x1 - x0, y1 - y0)
        if length > 0:
            legs.append((t0, length / speed, x0, y0, (x1 - x0) / length, (y1 - y0) / length))
            t0 += length / speed
    if not legs:
        raise ValueError("waypoints: need at least two distinct points")
    last = points[-1]
    last_yaw = math.atan2(legs[-1][5], legs[-1][4])

    def target(t_s: float) -> PositionReference:
        for start, dur, x0, y0, ux, uy in legs:
            if t_s < start + dur:
                s = (t_s - start) * speed
                return PositionReference(
                    x0 + ux * s, y0 + uy * s, ux * speed, uy * speed, yaw_rad=math.atan2(uy, ux)
                )
        return PositionReference(last[0], last[1], yaw_rad=last_yaw)

    return target


def spinup_target(mission: Mission, start: VehicleState) -> Target:
    """What the spin-up before ``mission`` holds: the measured start position for a position
    mission, level for an attitude mission; the heading held is the start's."""
    if mission.uses_position:
        return PositionReference(start.x_m, start.y_m, yaw_rad=start.yaw_rad)
    level = Reference(0.0)
    return AttitudeReference(level, level, Reference(start.yaw_rad))


def build_mission(spec: MissionSettings, start: VehicleState) -> Mission:
    """The mission named in ``spec``, anchored at the measured ``start`` pose."""
    n = spec.name
    if n == "hold":
        ref = PositionReference(start.x_m, start.y_m, yaw_rad=start.yaw_rad)
        return Mission(n, spec.duration_s, lambda t: ref)
    if n == "circle":
        return Mission(n, spec.duration_s, lambda t: circle_reference(t, spec.radius_m, spec.omega_rad_s))
    if n == "attitude-steps":
        return Mission(n, spec.duration_s, _Steps(start.yaw_rad))
    if n == "attitude-sine":
        yaw = Reference(start.yaw_rad)

        def sine(t: float) -> AttitudeReference:
            s, c = math.sin(0.5 * t), math.cos(0.5 * t)
            return AttitudeReference(
                Reference(0.1745 * s, 0.08725 * c, -0.043625 * s),
                Reference(0.1396 * s - 0.0873, 0.0698 * c, -0.0349 * s),
                yaw,
            )

        return Mission(n, spec.duration_s, sine)
    if n == "yaw-rate":
        w, psi0 = spec.yaw_rate_rad_s, start.yaw_rad
        level = Reference(0.0)
        return Mission(
            n, spec.duration_s, lambda t: AttitudeReference(level, level, Reference(psi0 + w * t, w))
        )
    if n == "waypoints":
        return Mission(n, spec.duration_s, _waypoints(spec.waypoints, spec.speed_m_s))
    raise ValueError(f"unknown mission {n!r}; known: {', '.join(MISSIONS)}")
