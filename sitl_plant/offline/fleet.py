"""The full plant and the full flight controller batched over runs with numpy (circle campaigns).

One array element per run: the 6-DOF water plant (``sitl_plant.physics.dynamics``' own RK4
kernel, run on numpy arrays of the per-run true parameters) and the proposed
``FlightController`` (position loop, reference filters, NTSMBC + RBF on roll and pitch,
AISMBC + RBF on yaw, allocation), its gains read from a scalar ``FlightController`` so both
paths share one configuration. The scalar path (``sim.run_flight``) stays the reference;
``tests/sitl_plant/offline/test_fleet.py`` checks the two agree on a few runs fed the same
disturbance.

Physics at ``rates.physics_hz``, the controller at ``rates.controller_hz`` with its
commands held (zero-order hold), as in ``run_flight``; optional ``sim.SensorNoise`` on the
attitude and rates the controller measures, drawn as ``run_flight`` draws it (the plant, the
metrics and the traces keep the true state). The metrics are the ones of
``scenarios.circle_metrics``, accumulated while the runs go (no trace is kept), plus each
limit's own margin. Every branch of the scalar laws is an elementwise ``numpy.where``; the
batched controller refuses a configuration it does not implement (ValueError), so a caller
can fall back to the scalar path.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from companion.control.barrier import (
    DEFAULT_CONTINUATION,
    MIN_BOUND,
    RECOVERY_DAMPING_RATIO,
    BarrierReading,
    ErrorBounds,
)
from companion.control.flight import FlightConfig, FlightController
from companion.control.laws.attitude import NTSMBC
from companion.control.laws.yaw import AISMBC
from companion.control.position import PITCH_LIMITS_RAD, ROLL_LIMITS_RAD, PositionReference
from companion.control.rbf import RBFParams
from sitl_plant.offline.sim import SensorNoise
from sitl_plant.physics.disturbance import CHANNELS, Disturbance, DisturbanceSpec
from sitl_plant.physics.dynamics import N_STATES, _kernel, initial_state, lag_gains
from vehicle.limits import YAW_RATE_LIMIT_RAD_S as YAW_RATE_LIMIT
from vehicle.model import RobotParams

if TYPE_CHECKING:
    from sitl_plant.offline.campaign import CampaignConfig, CampaignResult

Array = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]

_STATE_INDEX = {"x": 0, "y": 1, "z": 2, "roll": 6, "pitch": 7, "yaw": 8, "p": 9, "q": 10, "r": 11}

#: Controller ids the batched controller implements (``CIRCLE_IDS``).
BATCHED_CONTROLLERS: tuple[str, ...] = ("proposed",)


def stack_params(params: Sequence[RobotParams]) -> RobotParams:
    """A ``RobotParams`` whose every field is the array of that field over ``params``."""
    cols = {f.name: np.array([getattr(p, f.name) for p in params]) for f in fields(RobotParams)}
    return RobotParams(**cols)  # type: ignore[arg-type]


def _odd_pow(x: Array, r: float) -> Array:
    return np.copysign(np.abs(x) ** r, x)


def _wrap_pi(a: Array) -> Array:
    w = np.fmod(a + math.pi, 2.0 * math.pi)
    w = np.where(w <= 0.0, w + 2.0 * math.pi, w)
    return w - math.pi


def _saturate(accel: Array, inertia: float, limit: float) -> tuple[Array, Array]:
    """``mathutil.saturate_torque`` elementwise: torque N·m and direction −1/0/+1."""
    u = inertia * accel
    bad = ~np.isfinite(u)
    sat = np.where(u > limit, 1.0, np.where(u < -limit, -1.0, 0.0))
    u = np.clip(u, -limit, limit)
    return np.where(bad, 0.0, u), np.where(bad, 0.0, sat)


class _RBF:
    """``rbf.RBFNetwork`` for N runs: weights (N, n_neurons)."""

    def __init__(self, p: RBFParams, n: int) -> None:
        self.p = p
        self.c = np.asarray(p.centres)
        self.inv = 1.0 / (2.0 * p.width * p.width)
        self.w = np.zeros((n, len(p.centres)))
        self.h = np.zeros_like(self.w)

    def output(self, x0: Array, x1: Array | None = None) -> Array:
        d0 = x0[:, None] - self.c
        q = d0 * d0 if x1 is None else d0 * d0 + (x1[:, None] - self.c) ** 2
        self.h = np.exp(-q * self.inv)
        y = np.zeros(x0.shape)
        for j in range(self.c.size):  # the scalar sum's order
            y = y + self.w[:, j] * self.h[:, j]
        return y

    def adapt(self, sigma: Array, dt_s: float, mask: Mask) -> None:
        p = self.p
        g = p.gamma * dt_s
        new = self.w - g * (sigma[:, None] * self.h + p.leakage * self.w)
        n2 = np.zeros(sigma.shape)
        for j in range(self.c.size):
            n2 = n2 + new[:, j] * new[:, j]
        bound = p.weight_bound
        over = n2 > bound * bound
        scale = np.where(over, bound / np.sqrt(np.where(over, n2, 1.0)), 1.0)
        new = np.where(over[:, None], new * scale[:, None], new)
        ok = mask & np.isfinite(sigma)
        self.w = np.where(ok[:, None], new, self.w)


def _bounds_at(b: ErrorBounds, y: Array, reading: BarrierReading) -> tuple[Array, Array]:
    """``ErrorBounds.at`` elementwise: (bound on z ≤ 0, bound on z > 0) for references ``y``."""
    neg, pos = reading.sides(b.k_a, b.k_b)
    k_neg = np.full(y.shape, neg)
    k_pos = np.full(y.shape, pos)
    if b.state_max is not None:
        k_neg = np.minimum(k_neg, b.state_max - y)
    if b.state_min is not None:
        k_pos = np.minimum(k_pos, y - b.state_min)
    return np.maximum(k_neg, MIN_BOUND), np.maximum(k_pos, MIN_BOUND)


def _barrier(z: Array, k_neg: Array, k_pos: Array, scaled: bool) -> tuple[Array, Array, Array, Array]:
    """``barrier_term`` and ``recovery_damping`` elementwise: value, breached, margin, damping."""
    k = np.where(z > 0.0, k_pos, k_neg)
    az = np.abs(z)
    margin = k - az
    inf = np.isinf(k)
    kf = np.where(inf, 1.0, k)
    k2 = kf * kf
    s = k2 if scaled else np.ones_like(k2)
    zl = DEFAULT_CONTINUATION * kf
    inside = az < zl
    d = k2 - zl * zl
    slope = s * (k2 + zl * zl) / (d * d)
    mag = s * zl / d + slope * (az - zl)
    value = np.where(inside, s * z / np.where(inside, k2 - z * z, 1.0), np.where(z > 0.0, mag, -mag))
    value = np.where(inf, z, value)
    breached = np.where(inf | inside, False, az >= kf)
    w = np.minimum(1.0, (az - zl) / (kf - zl))
    damp = np.where(inf | (az <= zl), 0.0, w * 2.0 * RECOVERY_DAMPING_RATIO * np.sqrt(slope))
    return value, breached, margin, damp


class _AttitudeLaw:
    """``NTSMBC`` with the barrier and an RBF network, N runs."""

    def __init__(self, law: NTSMBC, n: int) -> None:
        if not law.barrier or law.rbf is None:
            raise ValueError("the batched attitude law is NTSMBC with barrier and RBF (ntsmbc_rbf)")
        self.law = law
        self.rbf = _RBF(law.rbf.params, n)

    def step(self, x1: Array, x2: Array, f0: Array, y: Array, yd: Array, ydd: Array, dt: float) -> Array:
        """Torque, N·m."""
        law, p = self.law, self.law.params
        z1 = y - x1
        z1_dot = yd - x2
        alpha = p.k1 * z1 + yd
        alpha_dot = p.k1 * z1_dot + ydd
        z2 = alpha - x2
        s = z2 + _odd_pow(z1, p.index) / p.beta
        k_neg, k_pos = _bounds_at(law.bounds, y, law.reading)
        value, _, _, damp = _barrier(z1, k_neg, k_pos, law.reading.scaled)
        spring = value + damp * z1_dot
        eta = self.rbf.output(z1, z1_dot)
        v = (
            -f0
            - eta
            + alpha_dot
            + (p.index / p.beta) * np.abs(z1) ** (p.index - 1.0) * z1_dot
            + spring
            + p.k2 * s
            + p.k3 * np.sqrt(np.abs(s)) * np.sign(s)
        )
        u, sat = _saturate(v, law.inertia_kgm2, law.torque_limit_nm)
        self.rbf.adapt(s, dt, sat * s <= 0.0)
        return u


class _YawLaw:
    """``AISMBC`` (adaptive, shaped rate reference, RBF), N runs."""

    def __init__(self, law: AISMBC, n: int) -> None:
        if not (law.adaptive and law.shaped and law.rbf is not None):
            raise ValueError("the batched yaw law is AISMBC, adaptive, shaped, with RBF (aismbc_rbf)")
        self.law = law
        self.rbf = _RBF(law.rbf.params, n)
        p = law.params
        self.limit = p.r_max - p.rate_margin
        self.int_z1 = np.zeros(n)
        self.int_z2p = np.zeros(n)
        self.x2d: Array | None = None

    def step(self, x1: Array, x2: Array, f0: Array, y: float, yd: float, dt: float) -> Array:
        """Torque, N·m."""
        law, p = self.law, self.law.params
        lam = 1.0 / p.beta
        z1 = _wrap_pi(y - x1)
        raw = p.k1 * z1 + p.i1 * (self.int_z1 + z1 * dt) + yd
        x2d_raw = np.clip(raw, -self.limit, self.limit)
        keep = (x2d_raw == raw) | (np.sign(raw) != np.sign(z1))
        self.int_z1 = np.where(keep, self.int_z1 + z1 * dt, self.int_z1)
        prev = np.clip(x2, -self.limit, self.limit) if self.x2d is None else self.x2d
        step = p.rate_ref_slew * dt
        x2d = prev + np.clip(x2d_raw - prev, -step, step)
        self.x2d = x2d
        x2d_dot = (x2d - prev) / dt
        z2 = x2d - x2
        z2p = _odd_pow(z2, p.index)
        s = z2 + lam * (self.int_z2p + z2p * dt)
        xi = s / p.k_sh
        a = np.abs(xi)
        k7 = np.where(a >= 1.0, p.k7_max, np.minimum(p.k3 * a / np.where(a >= 1.0, 0.5, 1.0 - a), p.k7_max))
        eta = self.rbf.output(z2)
        v = -f0 + x2d_dot + p.k2 * s + lam * z2p - eta + k7 * np.sign(s)
        u, sat = _saturate(v, law.inertia_kgm2, law.torque_limit_nm)
        self.int_z2p = np.where(sat * z2p <= 0.0, self.int_z2p + z2p * dt, self.int_z2p)
        aa = np.minimum(xi * xi, 0.98 * 0.98)
        self.rbf.adapt(xi / (p.k_sh * (1.0 - aa)), dt, sat * s <= 0.0)
        return u


class FleetController:
    """``FlightController`` (proposed laws) for N runs sharing one nominal model and reference."""

    def __init__(self, config: FlightConfig, model: RobotParams, n: int) -> None:
        ref = FlightController(config, model)  # the scalar controller: the gains, limits and laws
        if not isinstance(ref.roll_law, NTSMBC) or not isinstance(ref.pitch_law, NTSMBC):
            raise ValueError("the batched controller implements NTSMBC roll/pitch laws only")
        if not isinstance(ref.yaw_law, AISMBC):
            raise ValueError("the batched controller implements the AISMBC yaw law only")
        self.m = model
        self.config = config
        self.pos = ref.position
        self.roll = _AttitudeLaw(ref.roll_law, n)
        self.pitch = _AttitudeLaw(ref.pitch_law, n)
        self.yaw = _YawLaw(ref.yaw_law, n)
        self.omega = ref._roll_filter.omega_rad_s
        self.n = n
        self.ix = np.zeros(n)
        self.iy = np.zeros(n)
        self.filt: list[Array] | None = None  # roll y, ẏ, pitch y, ẏ

    def step(self, s: Array, vx: Array, vy: Array, ref: PositionReference, dt: float) -> dict[str, Array]:
        """One cycle from the plant states (18, N) and NED velocity; returns the
        actuator speeds (``rotors`` (4, N), ``wheels`` (2, N)), the wrench and law outputs."""
        m, pp = self.m, self.pos.params
        roll, pitch, yaw, p, q, r = s[6], s[7], s[8], s[9], s[10], s[11]
        x, y = s[0], s[1]
        cr, cp = np.cos(roll), np.cos(pitch)
        sr, sp_ = np.sin(roll), np.sin(pitch)
        thrust = m.lift_fraction * m.mass_kg * m.gravity_m_s2 / np.maximum(cr * cp, 0.5)
        # position loop (PositionLoop.step)
        ex, ey = ref.x_m - x, ref.y_m - y
        evx, evy = ref.vx_m_s - vx, ref.vy_m_s - vy
        ax = ref.ax_m_s2 + pp.kp * ex + pp.kd * evx + pp.ki * self.ix
        ay = ref.ay_m_s2 + pp.kp * ey + pp.kd * evy + pp.ki * self.iy
        a_norm = np.hypot(ax, ay)
        over = a_norm > pp.accel_limit_m_s2
        k = np.where(over, pp.accel_limit_m_s2 / np.where(over, a_norm, 1.0), 1.0)
        ax, ay = np.where(over, ax * k, ax), np.where(over, ay * k, ay)
        li = pp.integral_limit_m_s
        self.ix = np.where(over, self.ix, np.clip(self.ix + ex * dt, -li, li))
        self.iy = np.where(over, self.iy, np.clip(self.iy + ey * dt, -li, li))
        c, sn = np.cos(yaw), np.sin(yaw)
        a_fwd, a_right = ax * c + ay * sn, -ax * sn + ay * c
        f_fwd, f_right = m.surge_mass_kg * a_fwd, m.sway_mass_kg * a_right
        if pp.drag_feedforward:
            u, v = vx * c + vy * sn, -vx * sn + vy * c
            f_fwd = f_fwd + (m.surge_lin_n_s_m * u + m.surge_quad_n_s2_m2 * np.abs(u) * u)
            f_right = f_right + (m.sway_lin_n_s_m * v + m.sway_quad_n_s2_m2 * np.abs(v) * v)
        mg = self.pos.ref_margin_rad
        rl, pl = self.pos.roll_limits, self.pos.pitch_limits
        u1 = np.maximum(thrust, 1e-6)
        roll_sp = np.arcsin(np.clip(f_right / u1, -1.0, 1.0))
        roll_sp = np.clip(roll_sp, rl[0] + mg, rl[1] - mg)
        pitch_sp = -np.arcsin(np.clip(f_fwd / (u1 * np.cos(roll_sp)), -1.0, 1.0))
        pitch_sp = np.clip(pitch_sp, pl[0] + mg, pl[1] - mg)
        # reference filters (ReferenceFilter.step), started at the measured attitude
        if self.filt is None:
            self.filt = [roll.copy(), np.zeros(self.n), pitch.copy(), np.zeros(self.n)]
        w = self.omega
        ry, ryd, py, pyd = self.filt
        rydd = w * w * (roll_sp - ry) - 2.0 * w * ryd
        ryd = ryd + rydd * dt
        ry = ry + ryd * dt
        pydd = w * w * (pitch_sp - py) - 2.0 * w * pyd
        pyd = pyd + pydd * dt
        py = py + pyd * dt
        self.filt = [ry, ryd, py, pyd]
        # nominal drift (vehicle.model.nominal_drift) and exact Euler rates (flight.euler_rates)
        m11, m22, m33 = m.m11, m.m22, m.m33
        wb = (1.0 - m.lift_fraction) * m.mass_kg * m.gravity_m_s2
        f_roll = (
            (m22 - m33) * q * r
            - m.roll_lin_nm_s * p
            - m.roll_quad_nm_s2 * np.abs(p) * p
            - wb * m.gm_roll_m * sr * cp
        ) / m11
        f_pitch = (
            (m33 - m11) * p * r
            - m.pitch_lin_nm_s * q
            - m.pitch_quad_nm_s2 * np.abs(q) * q
            - wb * m.gm_pitch_m * sp_
        ) / m22
        f_yaw = ((m11 - m22) * p * q - m.yaw_lin_nm_s * r - m.yaw_quad_nm_s2 * np.abs(r) * r) / m33
        qr = q * sr + r * cr
        d_roll = p + qr * sp_ / cp
        d_pitch = q * cr - r * sr
        d_yaw = qr / cp
        tau_r = self.roll.step(roll, d_roll, f_roll, ry, ryd, rydd, dt)
        tau_p = self.pitch.step(pitch, d_pitch, f_pitch, py, pyd, pydd, dt)
        tau_y = self.yaw.step(yaw, d_yaw, f_yaw, ref.yaw_rad, ref.yaw_rate_rad_s, dt)
        rotors, wheels = self.allocate(thrust, tau_r, tau_p, tau_y)
        return {
            "rotors": rotors,
            "wheels": wheels,
            "u1_n": thrust,
            "tau_roll_nm": tau_r,
            "tau_pitch_nm": tau_p,
            "tau_yaw_nm": tau_y,
            "roll_ref": ry,
            "pitch_ref": py,
        }

    def allocate(self, thrust: Array, roll_nm: Array, pitch_nm: Array, yaw_nm: Array) -> tuple[Array, Array]:
        """``allocation.allocate`` elementwise: rotor speeds (4, N) and wheel speeds (2, N), rad/s."""
        P = self.m
        ct, arm = P.thrust_coeff_n_s2, P.arm_m
        t_min, t_max = ct * P.rotor_speed_min_rad_s**2, ct * P.rotor_speed_max_rad_s**2
        r, p = roll_nm / arm, pitch_nm / arm
        d = np.stack(((r + p) * 0.25, (-r + p) * 0.25, (-r - p) * 0.25, (r - p) * 0.25))
        c = thrust * 0.25
        spread = d.max(axis=0) - d.min(axis=0)
        band = t_max - t_min
        over = spread > band
        k = np.where(over, band / np.where(over, spread, 1.0), 1.0)
        d = np.where(over, d * k, d)
        c_over = 0.5 * (t_min + t_max) - 0.5 * (d.max(axis=0) + d.min(axis=0))
        lo, hi = t_min - d.min(axis=0), t_max - d.max(axis=0)
        c = np.where(over, c_over, np.where((c < lo) | (c > hi), np.minimum(np.maximum(c, lo), hi), c))
        rotors = np.sqrt(np.clip(c + d, t_min, t_max) / ct)
        lim = P.wheel_speed_max_rad_s
        common = self.config.wheel_common_rad_s
        half = 0.5 * yaw_nm * P.wheel_track_m / P.paddle_coeff
        left, right = common + half, common - half
        wsat = (np.abs(left) > lim) | (np.abs(right) > lim)
        hs = np.clip(half, -lim, lim)
        cs = np.clip(common, -lim + np.abs(hs), lim - np.abs(hs))
        left = np.where(wsat, cs + hs, left)
        right = np.where(wsat, cs - hs, right)
        return rotors, np.stack((left, right))


class RunNoise:
    """Standard normal draws per run from its own numpy generator (chunking-independent)."""

    def __init__(self, seeds: Sequence[int | np.random.SeedSequence]) -> None:
        self.gens = [np.random.default_rng(s) for s in seeds]

    def draw(self, n_steps: int, n_streams: int) -> Array:
        """(n_steps, n_streams, N)."""
        return np.stack([g.standard_normal((n_steps, n_streams)) for g in self.gens], axis=-1)


class DisturbanceDraws:
    """The standard normal draws of ``physics.disturbance.Disturbance(specs, seed)`` per run
    (``Disturbance.normal_draws``), so that the fleet sees the disturbance
    ``run_flight(..., seed=seed)`` applies. Runs with the same seed share one stream (they see
    the same sequence, as scalar runs of one seed)."""

    def __init__(self, specs: Sequence[DisturbanceSpec], seeds: Sequence[int]) -> None:
        self.seeds = list(seeds)
        self.streams = {s: Disturbance(tuple(specs), s) for s in dict.fromkeys(self.seeds)}

    def __call__(self, n_steps: int, n_streams: int) -> Array:
        """(n_steps, n_streams, N)."""
        z = {
            s: np.array(d.normal_draws(n_steps)).reshape(n_steps, n_streams) for s, d in self.streams.items()
        }
        return np.stack([z[s] for s in self.seeds], axis=-1)


class SensorNoiseDraws:
    """``run_flight``'s sensor noise for N runs: offsets (steps, 6, N) on the measured roll,
    pitch, yaw, p, q, r. Each run's ``SensorNoise`` is a stream ``numpy.random.default_rng(seed)``
    drawing per controller step ``normal(0, attitude_rad, 3)`` (if attitude_rad > 0) then
    ``normal(0, rate_rad_s, 3)`` (if rate_rad_s > 0); runs with the same ``SensorNoise`` share
    one stream (they see the same sequence, as scalar runs with the same noise)."""

    def __init__(self, noise: SensorNoise | Sequence[SensorNoise], n: int) -> None:
        per_run = [noise] * n if isinstance(noise, SensorNoise) else list(noise)
        if len(per_run) != n:
            raise ValueError(f"{len(per_run)} sensor noises for {n} runs")
        self.n = n
        self.groups = [
            (sn, np.random.default_rng(sn.seed), np.array([i for i, x in enumerate(per_run) if x == sn]))
            for sn in dict.fromkeys(per_run)
        ]

    def draw(self, n_steps: int) -> Array:
        """The offsets of the next ``n_steps`` controller steps, (n_steps, 6, N)."""
        out = np.zeros((n_steps, 6, self.n))
        for sn, rng, idx in self.groups:
            att, rate = sn.attitude_rad > 0, sn.rate_rad_s > 0
            if not (att or rate):
                continue
            # a step's normal(0, σ, 3) calls, back to back, are σ times consecutive standard
            # normals of the one stream (numpy's normal is loc + scale · z)
            z = rng.standard_normal((n_steps, 3 * (att + rate)))
            if att:
                out[:, 0:3, idx] = (0.0 + sn.attitude_rad * z[:, 0:3])[:, :, None]
            if rate:
                out[:, 3:6, idx] = (0.0 + sn.rate_rad_s * z[:, 3 * att : 3 * att + 3])[:, :, None]
        return out


def disturbance_block(specs: Sequence[DisturbanceSpec], t: Array, z: Array | None, n: int) -> Array:
    """Accelerations (steps, 6, N) on (surge … yaw) for physics times ``t`` (steps,), with
    ``z`` (steps, noisy specs, N) the standard normal draws of the specs with a variance."""
    out = np.zeros((t.size, 6, n))
    j = 0
    for s in specs:
        i = CHANNELS.index(s.channel)
        v = s.mean + np.where(t >= (math.inf if s.step_time_s is None else s.step_time_s), s.step_value, 0.0)
        out[:, i, :] += v[:, None]
        if s.variance > 0.0:
            assert z is not None
            out[:, i, :] += math.sqrt(s.variance) * z[:, j, :]
            j += 1
    return out


@dataclass
class _Stats:
    """Streaming versions of ``circle_metrics`` (per run)."""

    n: int
    settle_tol: float
    t_end: float

    def __post_init__(self) -> None:
        n = self.n
        z = np.zeros(n)
        self.max_err = z.copy()
        self.max_err5 = np.full(n, -np.inf)
        self.max_err10 = np.full(n, -np.inf)
        self.max_err20 = np.full(n, -np.inf)
        self.sq = z.copy()
        self.count = 0
        self.late_sum = z.copy()
        self.late_count = 0
        self.last_out = np.full(n, -1)
        self.roll_margin = np.full(n, np.inf)
        self.pitch_margin = np.full(n, np.inf)
        self.rate_margin = np.full(n, np.inf)
        self.sums = {k: z.copy() for k in ("u1_n", "tau_roll_nm", "tau_pitch_nm", "tau_yaw_nm")}
        self.sum_count = 0

    def add(self, k: int, t: float, s: Array, ref: PositionReference, out: dict[str, Array]) -> None:
        err = np.hypot(s[0] - ref.x_m, s[1] - ref.y_m)
        self.max_err = np.maximum(self.max_err, err)
        if t >= 5.0:
            self.max_err5 = np.maximum(self.max_err5, err)
        if t >= 10.0:
            self.max_err10 = np.maximum(self.max_err10, err)
            for key, acc in self.sums.items():
                acc += out[key]
            self.sum_count += 1
        if t >= 20.0:
            self.max_err20 = np.maximum(self.max_err20, err)
        self.sq += err * err
        self.count += 1
        if t >= self.t_end - 10.0:
            self.late_sum += err
            self.late_count += 1
        self.last_out = np.where(err > self.settle_tol, k, self.last_out)
        roll, pitch, r = s[6], s[7], s[11]
        self.roll_margin = np.minimum(
            self.roll_margin, np.minimum(roll - ROLL_LIMITS_RAD[0], ROLL_LIMITS_RAD[1] - roll)
        )
        self.pitch_margin = np.minimum(
            self.pitch_margin, np.minimum(pitch - PITCH_LIMITS_RAD[0], PITCH_LIMITS_RAD[1] - pitch)
        )
        self.rate_margin = np.minimum(self.rate_margin, YAW_RATE_LIMIT - np.abs(r))

    def metrics(self, steps: int, dt: float) -> dict[str, Array]:
        nan = np.nan
        settle = np.where(self.last_out < 0, 0.0, (self.last_out + 1) * dt)
        settle = np.where(self.last_out + 1 >= steps, nan, settle)
        sc = max(self.sum_count, 1)
        return {
            "max_abs_error": self.max_err,
            "max_abs_error_after_5s": np.where(np.isfinite(self.max_err5), self.max_err5, nan),
            "rms_error": np.sqrt(self.sq / self.count),
            "settle_time_s": settle,
            "steady_state_error": self.late_sum / max(self.late_count, 1),
            "bound_violated": (self.roll_margin < 0) | (self.pitch_margin < 0) | (self.rate_margin < 0),
            "roll_limit_kept": self.roll_margin >= 0,
            "pitch_limit_kept": self.pitch_margin >= 0,
            "yaw_rate_limit_kept": self.rate_margin >= 0,
            "min_margin_to_bound": np.minimum(
                np.minimum(self.roll_margin, self.pitch_margin), self.rate_margin
            ),
            "roll_margin_rad": self.roll_margin,
            "pitch_margin_rad": self.pitch_margin,
            "yaw_rate_margin_rad_s": self.rate_margin,
            "max_position_error_m": np.where(np.isfinite(self.max_err10), self.max_err10, nan),
            "max_position_error_after_20s_m": np.where(np.isfinite(self.max_err20), self.max_err20, nan),
            "u1_N": self.sums["u1_n"] / sc,
            "tau_roll_Nm": self.sums["tau_roll_nm"] / sc,
            "tau_pitch_Nm": self.sums["tau_pitch_nm"] / sc,
            "tau_yaw_Nm": self.sums["tau_yaw_nm"] / sc,
        }


def ned_velocity(s: Array) -> tuple[Array, Array]:
    """North and east velocity, m/s (``dynamics.ned_velocity``)."""
    u, v, w = s[3], s[4], s[5]
    sphi, cphi = np.sin(s[6]), np.cos(s[6])
    sth, cth = np.sin(s[7]), np.cos(s[7])
    spsi, cpsi = np.sin(s[8]), np.cos(s[8])
    return (
        cpsi * cth * u + (cpsi * sth * sphi - spsi * cphi) * v + (cpsi * sth * cphi + spsi * sphi) * w,
        spsi * cth * u + (spsi * sth * sphi + cpsi * cphi) * v + (spsi * sth * cphi - cpsi * sphi) * w,
    )


def _stacked_rk4(P: RobotParams, h: float) -> Callable[[Array, Array, Array], Array]:
    """One RK4 step of ``h`` s for states (18, N): ``dynamics``' own ``rigid`` derivative for
    states 0..11 and its closed-form lag stages for the actuators, with the stage sums done on
    the stacked arrays (the fused scalar step's arithmetic, element by element)."""
    _, _, rigid = _kernel(P, np.sin, np.cos)
    kr, kw = 1.0 / P.rotor_time_constant_s, 1.0 / P.wheel_time_constant_s
    n = np.atleast_1d(kr).size
    k = np.stack([np.broadcast_to(x, (n,)) for x in (kr, kr, kr, kr, kw, kw)])
    gr, gw = lag_gains(kr, h), lag_gains(kw, h)
    g = [
        np.stack([np.broadcast_to(x, (n,)) for x in (a, a, a, a, b, b)]) for a, b in zip(gr, gw, strict=True)
    ]
    h2, h6 = 0.5 * h, h / 6.0

    def step(S: Array, cmd: Array, dist: Array) -> Array:
        X, W = S[2:12], S[12:]
        E = k * (cmd - W)
        A = np.array(rigid(*X, *W, dist))
        B = np.array(rigid(*(X + h2 * A[2:]), *(W + g[0] * E), dist))
        C = np.array(rigid(*(X + h2 * B[2:]), *(W + g[1] * E), dist))
        D = np.array(rigid(*(X + h * C[2:]), *(W + g[2] * E), dist))
        out = np.empty_like(S)
        out[:12] = S[:12] + h6 * (A + 2.0 * B + 2.0 * C + D)
        out[12:] = W + g[3] * E
        return out

    return step


def simulate_fleet(
    controller: str,
    plants: Sequence[RobotParams],
    nominal: RobotParams,
    reference: Callable[[float], PositionReference],
    duration_s: float,
    disturbance: Sequence[DisturbanceSpec],
    noise: RunNoise | Callable[[int, int], Array] | None,
    x0: tuple[float, float] = (-2.0, -8.0),
    physics_hz: float = 1000.0,
    controller_hz: float = 250.0,
    settle_tol: float = 0.1,
    record: Sequence[str] = (),
    block_steps: int = 250,
    sensor_noise: SensorNoise | Sequence[SensorNoise] | None = None,
) -> dict[str, Array]:
    """Run len(plants) closed loops of ``controller`` (a ``BATCHED_CONTROLLERS`` id) at once.

    Returns the circle metrics per run (arrays of N) and, for each name in ``record``
    (``x``, ``y``, ``roll``, ``pitch``, ``yaw``, ``r``, ``u1_n``, ``tau_*``), its (steps, N) trace
    at the controller rate. ``noise``: ``draw(n_steps, n_streams)`` giving (steps, streams, N).
    ``sensor_noise`` (default None: exact measurements): one ``SensorNoise`` for every run or
    one per run, added to the roll, pitch, yaw, p, q, r the controller reads, as ``run_flight``
    adds it to ``vehicle_state``'s (``SensorNoiseDraws``); position and velocity stay exact."""
    if controller not in BATCHED_CONTROLLERS:
        raise ValueError(f"controller {controller!r} is not batched; batched: {BATCHED_CONTROLLERS}")
    n = len(plants)
    sub = physics_hz / controller_hz
    if abs(sub - round(sub)) > 1e-9 or sub < 1:
        raise ValueError("physics rate must be a whole multiple of the controller rate")
    nsub = round(sub)
    h = 1.0 / physics_hz
    dt = nsub * h
    steps = round(duration_s * controller_hz)
    P = stack_params(plants)
    rk4 = _stacked_rk4(P, h)
    s = np.array([initial_state(x0[0], x0[1], params=p) for p in plants]).T.copy()
    assert s.shape == (N_STATES, n)
    fc = FleetController(FlightConfig.for_circle(controller), nominal, n)
    stats = _Stats(n, settle_tol, (steps - 1) * dt)
    n_noisy = sum(1 for d in disturbance if d.variance > 0.0)
    draw = noise.draw if isinstance(noise, RunNoise) else noise
    if n_noisy and draw is None:
        raise ValueError("a disturbance with a variance needs a noise source")
    rec = {k: np.empty((steps, n)) for k in record}
    r_min, r_max = P.rotor_speed_min_rad_s, P.rotor_speed_max_rad_s
    w_lim = P.wheel_speed_max_rad_s
    dist = np.zeros((0, 6, n))
    sensed = SensorNoiseDraws(sensor_noise, n) if sensor_noise is not None else None
    meas_noise = np.zeros((0, 6, n))
    for k in range(steps):
        j = (k * nsub) % (block_steps * nsub)
        if j == 0:  # a block of disturbance for the next physics steps
            m = min(block_steps * nsub, (steps - k) * nsub)
            t_phys = (k * nsub + np.arange(m, dtype=np.float64)) * h
            z = draw(m, n_noisy) if n_noisy and draw is not None else None
            dist = disturbance_block(disturbance, t_phys, z, n)
            if sensed is not None:
                meas_noise = sensed.draw(m // nsub)
        t = k * dt
        vx, vy = ned_velocity(s)  # the true velocity, as vehicle_state's (noise is on attitude/rates)
        ref = reference(t)
        if sensed is None:
            out = fc.step(s, vx, vy, ref, dt)
        else:  # the controller reads s[6:12] raw (no wrap), as vehicle_state's fields
            seen = s.copy()
            seen[6:12] += meas_noise[k % block_steps]
            out = fc.step(seen, vx, vy, ref, dt)
        stats.add(k, t, s, ref, out)
        for key, arr in rec.items():
            arr[k] = s[_STATE_INDEX[key]] if key in _STATE_INDEX else out[key]
        rot = np.where(np.isfinite(out["rotors"]), out["rotors"], 0.0)
        whl = np.where(np.isfinite(out["wheels"]), out["wheels"], 0.0)
        rot = np.minimum(np.maximum(rot, r_min), r_max)
        whl = np.clip(whl, -w_lim, w_lim)
        cmd = np.concatenate((rot, whl))
        for i in range(nsub):
            s = rk4(s, cmd, dist[j + i])
    res = stats.metrics(steps, dt)
    res.update({f"trace_{k}": v for k, v in rec.items()})
    return res


# --------------------------------------------------------------------------- campaign glue

#: Limit margins of the circle (min over the run of the distance to each limit; < 0: crossed).
MARGIN_METRICS: tuple[str, ...] = (
    "min_margin_to_bound",
    "roll_margin_rad",
    "pitch_margin_rad",
    "yaw_rate_margin_rad_s",
)


def circle_chunk_metrics(
    config: CampaignConfig, controller: str, seeds: Sequence[int], factors: Array
) -> dict[str, Array]:
    """Per-run circle metrics of a campaign chunk (``campaign.CampaignConfig``), batched: the
    true plants are ``campaign.full_plant`` of each factor row and each run's disturbance noise
    is drawn from ``campaign.noise_seed`` of its seed (a numpy stream, as the batched
    single-axis campaigns draw theirs)."""
    from companion.control.position import circle_reference
    from sitl_plant.offline.campaign import full_plant, noise_seed
    from sitl_plant.offline.scenarios import SCENARIOS

    sc = SCENARIOS[config.scenario]
    return simulate_fleet(
        controller,
        [full_plant(config.nominal, f) for f in factors],
        config.nominal,
        circle_reference,
        config.duration,
        sc.disturbance,
        RunNoise([noise_seed(s) for s in seeds]),
        physics_hz=config.rates.physics_hz,
        controller_hz=config.rates.controller_hz,
        settle_tol=sc.settle_tol,
    )


def plot_margins(result: CampaignResult, path: Path) -> None:
    """Histograms per controller (``campaign.CampaignResult``): the position error after 10 s
    and the margin to each limit (roll, pitch, yaw rate), with the limit at 0."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = (
        ("max_position_error_m", "max position error after 10 s (m)", None),
        ("roll_margin_rad", "roll margin to ±12° (rad)", 0.0),
        ("pitch_margin_rad", "pitch margin to [−15°, 5°] (rad)", 0.0),
        ("yaw_rate_margin_rad_s", "yaw-rate margin to 0.3 rad/s (rad/s)", 0.0),
    )
    ctrls = [c for c, r in result.controllers.items() if "roll_margin_rad" in r.metrics]
    if not ctrls:
        return
    fig, axes = plt.subplots(len(panels), len(ctrls), figsize=(3.4 * len(ctrls), 9.0), squeeze=False)
    for j, c in enumerate(ctrls):
        m = result.controllers[c].metrics
        for i, (key, label, limit) in enumerate(panels):
            ax = axes[i, j]
            v = np.asarray(m[key], dtype=float)
            ax.hist(v[np.isfinite(v)], bins=30, color=f"C{i}")
            if limit is not None:
                ax.axvline(limit, color="C3", ls="--", lw=1)
            ax.set_xlabel(label, fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0, j].set_title(c, fontsize=9)
    for i in range(len(panels)):
        axes[i, 0].set_ylabel("runs")
    fig.suptitle(
        f"{result.config.scenario}: {result.config.runs} runs, tracking error and limit margins", fontsize=10
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
