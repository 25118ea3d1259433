"""PX4's multicopter control allocation (the autopilot's mixer), ported from its source.

- Effectiveness: ``src/modules/control_allocator/ActuatorEffectiveness/ActuatorEffectivenessRotors.cpp``
  (rotor i at CA_ROTORi_PX/PY/PZ [m], thrust axis −z, CT [N], KM: moment = CT·(p × axis) −
  CT·KM·axis; KM > 0 for a CCW rotor).
- Mix and scale: ``ControlAllocation/ControlAllocationPseudoInverse.cpp`` (pseudo-inverse,
  roll and pitch scaled alike, yaw by its largest entry, thrust by the mean magnitude, entries
  below 1e-3 zeroed).
- Desaturation with MC_AIRMODE 0: ``ControlAllocation/ControlAllocationSequentialDesaturation.cpp``
  (``mixAirmodeDisabled``, ``mixYaw`` with the 15 % yaw margin, ``desaturateActuators`` twice,
  ``computeDesaturationGain``), then outputs clipped to [0, 1].
- Thrust model: ``src/lib/mixer_module/functions/FunctionMotors.hpp`` (THR_MDL_FAC).

Inputs are PX4's normalised torque (roll, pitch, yaw) in [-1, 1] and collective thrust in
[0, 1] (body FRD, thrust along −z); outputs are motor commands 1–4 in [0, 1], PX4 order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vehicle.model import RobotParams

from .params import ParamStore, ParamValue

MINIMUM_YAW_MARGIN = 0.15
FLT_EPSILON = 1.1920929e-07


@dataclass(frozen=True)
class RotorGeometry:
    """One rotor as PX4's CA_ROTORi_* describe it: position [m] (FRD), CT [N], KM [m]."""

    px: float
    py: float
    pz: float
    ct: float
    km: float


def geometry_from_params(params: ParamStore, count: int = 4) -> tuple[RotorGeometry, ...]:
    """CA_ROTOR0..3_* as rotors; IRIS_GEOMETRY while CA_ROTOR_COUNT is 0 (1.13's mixer file)."""
    if params.get_float("CA_ROTOR_COUNT", 0.0) == 0.0:
        return IRIS_GEOMETRY
    return tuple(
        RotorGeometry(
            params.get_float(f"CA_ROTOR{i}_PX", 0.0),
            params.get_float(f"CA_ROTOR{i}_PY", 0.0),
            params.get_float(f"CA_ROTOR{i}_PZ", 0.0),
            params.get_float(f"CA_ROTOR{i}_CT", 6.5),
            params.get_float(f"CA_ROTOR{i}_KM", 0.05),
        )
        for i in range(count)
    )


def airframe_params(robot: RobotParams) -> dict[str, ParamValue]:
    """CA_ROTOR* / THR_MDL_FAC that describe our robot to PX4's allocation (quad X, PX4 order).

    PX4 motor order: 1 front right, 2 rear left, 3 front left, 4 rear right, each at
    (±arm, ±arm) [m] FRD. Our robot spins front-left and rear-right counter-clockwise (the
    mirror of PX4's stock quad X), so KM > 0 on motors 3 and 4. CT = thrust at full command
    [N]; |KM| = torque/thrust coefficient ratio [m]. THR_MDL_FAC = 1: our rotor thrust is
    quadratic in the command (ω ∝ command).
    """
    a = robot.arm_m
    ct = robot.thrust_coeff_n_s2 * robot.rotor_speed_max_rad_s**2
    km = robot.torque_coeff_nm_s2 / robot.thrust_coeff_n_s2
    layout = ((a, a, -km), (-a, -a, -km), (a, -a, km), (-a, a, km))
    out: dict[str, ParamValue] = {"CA_ROTOR_COUNT": 4, "THR_MDL_FAC": 1.0}
    for i, (px, py, k) in enumerate(layout):
        out.update(
            {f"CA_ROTOR{i}_PX": px, f"CA_ROTOR{i}_PY": py, f"CA_ROTOR{i}_CT": ct, f"CA_ROTOR{i}_KM": k}
        )
    return out


#: 1.13's iris (``10016_none_iris`` geometry): 1.13 SITL mixes with a mixer file and leaves
#: CA_ROTOR* at their defaults, so this geometry is the allocation's, not a parameter.
IRIS_GEOMETRY = (
    RotorGeometry(0.1515, 0.245, 0.0, 6.5, 0.05),
    RotorGeometry(-0.1515, -0.1875, 0.0, 6.5, 0.05),
    RotorGeometry(0.1515, -0.245, 0.0, 6.5, -0.05),
    RotorGeometry(-0.1515, 0.1875, 0.0, 6.5, -0.05),
)


def sitl_airframe_params(version: tuple[int, int, int]) -> dict[str, ParamValue]:
    """Rotor geometry PX4 SITL's airframe sets (``10040_sihsim_quadx`` of each version: rotors at
    (±1, ±1) m on 1.15, (±0.15, ±0.15) m on 1.14, KM ±0.05); none on 1.13 (see IRIS_GEOMETRY)."""
    if version[:2] < (1, 14):
        return {}
    a = 1.0 if version[:2] >= (1, 15) else 0.15
    layout = ((a, a, 0.05), (-a, -a, 0.05), (a, -a, -0.05), (-a, a, -0.05))
    out: dict[str, ParamValue] = {"CA_ROTOR_COUNT": 4}
    for i, (px, py, k) in enumerate(layout):
        out.update({f"CA_ROTOR{i}_PX": px, f"CA_ROTOR{i}_PY": py, f"CA_ROTOR{i}_KM": k})
    return out


class ControlAllocation:
    """PX4's pseudo-inverse allocation with sequential desaturation (airmode disabled)."""

    def __init__(self, rotors: tuple[RotorGeometry, ...]) -> None:
        n = len(rotors)
        eff = np.zeros((6, n))
        for i, r in enumerate(rotors):
            axis = np.array([0.0, 0.0, -1.0])
            pos = np.array([r.px, r.py, r.pz])
            eff[0:3, i] = r.ct * np.cross(pos, axis) - r.ct * r.km * axis
            eff[3:6, i] = r.ct * axis
        mix = np.linalg.pinv(eff)  # n x 6
        scale = np.ones(6)
        nz_roll = int(np.sum(np.abs(mix[:, 0]) > 1e-3))
        nz_pitch = int(np.sum(np.abs(mix[:, 1]) > 1e-3))
        roll_s = math.sqrt(float(mix[:, 0] @ mix[:, 0]) / (nz_roll / 2.0)) if nz_roll else 1.0
        pitch_s = math.sqrt(float(mix[:, 1] @ mix[:, 1]) / (nz_pitch / 2.0)) if nz_pitch else 1.0
        scale[0] = scale[1] = max(roll_s, pitch_s)
        scale[2] = float(mix[:, 2].max())
        for axis_idx in (2, 1, 0):
            col = np.abs(mix[:, 3 + axis_idx])
            nz = int(np.sum(col > FLT_EPSILON))
            if nz:
                scale[3 + axis_idx] = float(col.sum()) / nz
                break
        if scale[0] > FLT_EPSILON:
            mix[:, 0] /= scale[0]
            mix[:, 1] /= scale[1]
        if scale[2] > FLT_EPSILON:
            mix[:, 2] /= scale[2]
        if scale[3] > FLT_EPSILON:
            mix[:, 3] /= scale[3]
            mix[:, 4] /= scale[4]
            mix[:, 5] /= scale[5]
        mix[np.abs(mix) < 1e-3] = 0.0
        self.n = n
        self.effectiveness = eff
        self.scale = scale
        self.mix: list[list[float]] = mix.tolist()
        self._eff: list[list[float]] = eff.tolist()
        self._scale: list[float] = scale.tolist()
        m = self.mix
        self._cols: tuple[list[float], ...] = tuple([m[i][j] for i in range(n)] for j in range(6))
        """Column j of the mix (constant: the allocation reads them every step)."""
        self._lo, self._hi = [0.0] * n, [1.0] * n
        self._yaw_hi = [
            h + (h - low) * MINIMUM_YAW_MARGIN for h, low in zip(self._hi, self._lo, strict=False)
        ]

    def allocate(self, torque: tuple[float, float, float], thrust: float) -> list[float]:
        """Normalised (roll, pitch, yaw) torque and thrust [0, 1] -> motor commands [0, 1]."""
        m, n = self.mix, self.n
        c = (torque[0], torque[1], torque[2], 0.0, 0.0, -thrust)
        sp = [m[i][0] * c[0] + m[i][1] * c[1] + m[i][5] * c[5] for i in range(n)]
        roll, pitch, yaw, thrust_z = self._cols[0], self._cols[1], self._cols[2], self._cols[5]
        lo, hi = self._lo, self._hi
        _desaturate(sp, thrust_z, lo, hi, increase_only=True)
        _desaturate(sp, roll, lo, hi)
        _desaturate(sp, pitch, lo, hi)
        for i in range(n):
            sp[i] += m[i][2] * c[2]
        _desaturate(sp, yaw, lo, self._yaw_hi)
        _desaturate(sp, thrust_z, lo, hi, increase_only=True)
        return [min(max(v, 0.0), 1.0) for v in sp]

    def unallocated_torque(
        self, torque: tuple[float, float, float], motors: list[float]
    ) -> tuple[float, float, float]:
        """Torque asked minus torque the clipped ``motors`` give (normalised), as PX4 reports it."""
        e, s = self._eff, self._scale
        got = [sum(e[k][i] * motors[i] for i in range(self.n)) * s[k] for k in range(3)]
        return (torque[0] - got[0], torque[1] - got[1], torque[2] - got[2])


def _gain(vec: list[float], sp: list[float], lo: list[float], hi: list[float]) -> float:
    # ``if k < k_min`` / ``if k > k_max`` are min() / max() with the same ties (first wins).
    k_min = 0.0
    k_max = 0.0
    for d, s, low, high in zip(vec, sp, lo, hi, strict=False):
        if abs(d) < FLT_EPSILON:
            continue
        if s < low:
            k = (low - s) / d
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
        if s > high:
            k = (high - s) / d
            if k < k_min:
                k_min = k
            if k > k_max:
                k_max = k
    return k_min + k_max


def _desaturate(
    sp: list[float], vec: list[float], lo: list[float], hi: list[float], increase_only: bool = False
) -> None:
    gain = _gain(vec, sp, lo, hi)
    if increase_only and gain < 0.0:
        return
    for i, d in enumerate(vec):
        sp[i] += gain * d
    gain = 0.5 * _gain(vec, sp, lo, hi)
    if increase_only and gain < 0.0:
        return
    for i, d in enumerate(vec):
        sp[i] += gain * d


def thrust_model(values: list[float], thrust_factor: float) -> list[float]:
    """FunctionMotors::updateValues: normalised thrust -> motor command for THR_MDL_FAC."""
    if not 0.0 < thrust_factor <= 1.0:
        return list(values)
    a = thrust_factor
    b = 1.0 - thrust_factor
    tmp1 = b / (2.0 * a)
    tmp2 = b * b / (4.0 * a * a)
    out = []
    for v in values:
        if v > 0.0:
            out.append(-tmp1 + math.sqrt(tmp2 + v / a))
        elif v < 0.0:
            out.append(tmp1 - math.sqrt(tmp2 - v / a))
        else:
            out.append(0.0)
    return out
