"""The robot on the water surface: 6-DOF rigid body with hydrodynamics (READING.md §2).

Frames: NED world, FRD body, ZYX Euler angles. State vector (floats, SI units):

    0–2   x, y, z          NED position of the centre of gravity, m (z = 0 floating at rest)
    3–5   u, v, w          body velocity, m/s
    6–8   φ, θ, ψ          roll, pitch, yaw, rad
    9–11  p, q, r          body rates, rad/s
    12–15 ω1..ω4           rotor speeds, rad/s (paper order, see companion.allocation)
    16–17 ω_l, ω_r         paddle-wheel speeds, rad/s

Model:
- M v̇ = −ω × (M v) + F and J ω̇ = −ω × (J ω) + τ, with M, J diagonal including added mass
  and inertia (so m11 ṗ = (m22 − m33) q r + τx, the coupling of Eq. 1);
- gravity and buoyancy: a floating body does not slide, so only their net vertical force
  −k_z·z (heave stiffness about the free-floating waterline) acts, in the world vertical;
- water drag acts where water acts: surge/sway damping on the horizontal velocity in the
  heading frame, heave damping on the world vertical velocity (a body-frame heave damper
  would brake forward motion whenever the hull pitches);
- thrust u1 along −z_body; rotor torques and paddle yaw torque/forward force from
  ``companion.allocation.wrench_from_speeds`` and the wheel force coefficient;
- linear + quadratic damping on the three rates;
- hydrostatic restoring moments −F_b·GM·sin(angle) in roll and pitch, F_b = m g + k_z z;
- first-order lags on rotor and wheel speeds toward their (clipped) commands;
- disturbance accelerations (``Disturbance``) added to the six body accelerations.

Integration: fixed-step RK4 with the commands and the disturbance held over the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.model import RobotParams

N_STATES = 18


def initial_state(
    x_m: float = 0.0,
    y_m: float = 0.0,
    yaw_rad: float = 0.0,
    roll_rad: float = 0.0,
    pitch_rad: float = 0.0,
    params: RobotParams | None = None,
) -> list[float]:
    """A resting state at the given pose; rotors at the water-thrust hover speed."""
    p = params or RobotParams()
    s = [0.0] * N_STATES
    s[0], s[1] = x_m, y_m
    s[6], s[7], s[8] = roll_rad, pitch_rad, yaw_rad
    w_hover = math.sqrt(p.water_thrust_n(roll_rad, pitch_rad) / (4.0 * p.thrust_coeff_n_s2))
    s[12:16] = [w_hover] * 4
    return s


def derivative(
    s: list[float], cmd: list[float], dist: list[float], P: RobotParams
) -> list[float]:
    """ds/dt for state ``s``, actuator commands ``cmd`` (4 rotor + 2 wheel speeds, rad/s,
    already clipped) and disturbance accelerations ``dist`` (surge, sway, heave m/s²;
    roll, pitch, yaw rad/s²)."""
    _, _, z, u, v, w, phi, theta, psi, p, q, r, w1, w2, w3, w4, wl, wr = s
    sphi, cphi = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    spsi, cpsi = math.sin(psi), math.cos(psi)
    ct = P.thrust_coeff_n_s2
    t1, t2, t3, t4 = ct * w1 * w1, ct * w2 * w2, ct * w3 * w3, ct * w4 * w4
    thrust = t1 + t2 + t3 + t4
    tau_x = P.arm_m * (t1 - t2 - t3 + t4)
    tau_y = P.arm_m * (t1 + t2 - t3 - t4)
    tau_z = P.torque_coeff_nm_s2 * (w1 * w1 - w2 * w2 + w3 * w3 - w4 * w4) + (
        P.paddle_coeff / P.wheel_track_m
    ) * (wl - wr)
    f_wheel = P.wheel_force_coeff_n_s * (wl + wr)
    # Rotation body → NED, R = Rz(ψ) Ry(θ) Rx(φ).
    r11, r12, r13 = cpsi * cth, cpsi * sth * sphi - spsi * cphi, cpsi * sth * cphi + spsi * sphi
    r21, r22, r23 = spsi * cth, spsi * sth * sphi + cpsi * cphi, spsi * sth * cphi - cpsi * sphi
    r31, r32, r33 = -sth, cth * sphi, cth * cphi
    dx = r11 * u + r12 * v + r13 * w
    dy = r21 * u + r22 * v + r23 * w
    dz = r31 * u + r32 * v + r33 * w
    # Water forces act in the horizontal plane (heading frame) and on the vertical (world):
    # surge/sway drag on the horizontal velocity, heave spring (gravity + buoyancy) and damping.
    uh, vh = dx * cpsi + dy * spsi, -dx * spsi + dy * cpsi
    fu = -(P.surge_lin_n_s_m + P.surge_quad_n_s2_m2 * abs(uh)) * uh
    fv = -(P.sway_lin_n_s_m + P.sway_quad_n_s2_m2 * abs(vh)) * vh
    fxw, fyw = fu * cpsi - fv * spsi, fu * spsi + fv * cpsi
    fzw = -P.heave_stiffness_n_m * z - P.heave_lin_n_s_m * dz
    mu, mv, mw = P.surge_mass_kg, P.sway_mass_kg, P.heave_mass_kg
    fx = r11 * fxw + r21 * fyw + r31 * fzw + f_wheel
    fy = r12 * fxw + r22 * fyw + r32 * fzw
    fz = r13 * fxw + r23 * fyw + r33 * fzw - thrust
    du = (r * mv * v - q * mw * w + fx) / mu + dist[0]
    dv = (p * mw * w - r * mu * u + fy) / mv + dist[1]
    dw = (q * mu * u - p * mv * v + fz) / mw + dist[2]
    m11, m22, m33 = P.m11, P.m22, P.m33
    buoy = P.mass_kg * P.gravity_m_s2 + P.heave_stiffness_n_m * z
    mx = (
        tau_x
        - (P.roll_lin_nm_s + P.roll_quad_nm_s2 * abs(p)) * p
        - buoy * P.gm_roll_m * sphi * cth
    )
    my = tau_y - (P.pitch_lin_nm_s + P.pitch_quad_nm_s2 * abs(q)) * q - buoy * P.gm_pitch_m * sth
    mz = tau_z - (P.yaw_lin_nm_s + P.yaw_quad_nm_s2 * abs(r)) * r
    dp = ((m22 - m33) * q * r + mx) / m11 + dist[3]
    dq = ((m33 - m11) * p * r + my) / m22 + dist[4]
    dr = ((m11 - m22) * p * q + mz) / m33 + dist[5]
    tth = sth / cth
    dphi = p + (q * sphi + r * cphi) * tth
    dtheta = q * cphi - r * sphi
    dpsi = (q * sphi + r * cphi) / cth
    kr, kw = 1.0 / P.rotor_time_constant_s, 1.0 / P.wheel_time_constant_s
    return [
        dx, dy, dz, du, dv, dw, dphi, dtheta, dpsi, dp, dq, dr,
        kr * (cmd[0] - w1), kr * (cmd[1] - w2), kr * (cmd[2] - w3), kr * (cmd[3] - w4),
        kw * (cmd[4] - wl), kw * (cmd[5] - wr),
    ]  # fmt: skip


def rk4_step(
    s: list[float], cmd: list[float], dist: list[float], P: RobotParams, h: float
) -> list[float]:
    """One RK4 step of ``h`` seconds with ``cmd`` and ``dist`` held."""
    k1 = derivative(s, cmd, dist, P)
    h2 = 0.5 * h
    k2 = derivative([a + h2 * b for a, b in zip(s, k1)], cmd, dist, P)
    k3 = derivative([a + h2 * b for a, b in zip(s, k2)], cmd, dist, P)
    k4 = derivative([a + h * b for a, b in zip(s, k3)], cmd, dist, P)
    h6 = h / 6.0
    return [a + h6 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4)]


def clip_commands(rotor_rad_s, wheel_rad_s, P: RobotParams) -> list[float]:
    """Actuator commands clipped to the actuators' ranges; non-finite → safe value (0)."""
    out = []
    for x in rotor_rad_s:
        x = x if math.isfinite(x) else 0.0
        out.append(min(max(x, P.rotor_speed_min_rad_s), P.rotor_speed_max_rad_s))
    lim = P.wheel_speed_max_rad_s
    for x in wheel_rad_s:
        x = x if math.isfinite(x) else 0.0
        out.append(min(max(x, -lim), lim))
    return out


@dataclass(slots=True)
class WaterSurfacePlant:
    """The 6-DOF plant with its state; ``step`` advances one physics step."""

    params: RobotParams = field(default_factory=RobotParams)
    state: list[float] = field(default_factory=initial_state)
    t_s: float = 0.0
    _cmd: list[float] = field(default_factory=lambda: [0.0] * 6)

    def set_commands(self, rotor_rad_s, wheel_rad_s) -> None:
        """Hold these actuator speed commands (rad/s) until the next call (zero-order hold)."""
        self._cmd = clip_commands(rotor_rad_s, wheel_rad_s, self.params)

    @property
    def commands(self) -> list[float]:
        """The held actuator commands: 4 rotor, 2 wheel speeds, rad/s."""
        return list(self._cmd)

    def step(self, dt_s: float, dist: list[float]) -> None:
        self.state = rk4_step(self.state, self._cmd, dist, self.params, dt_s)
        self.t_s += dt_s
