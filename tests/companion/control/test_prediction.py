"""The yaw-rate predictor against an independent simulation of the model it assumes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.control.prediction import RatePredictorParams, YawRatePredictor, butterworth2_group_delay_s
from sitl_plant.px4.rate_control import LowPassFilter2p

M33 = 0.133
TAU_W = 0.05
DT = 0.004


def _true_rates(torques: list[float], eta: float, sub: int = 100) -> np.ndarray:
    """r at every 0.01 ms of a plant m33 ṙ = T + m33 η, T the wheels' lag of the held torques
    (each held DT), integrated with small explicit steps (independent of the predictor's
    closed forms)."""
    h = DT / sub
    r, y = 0.0, 0.0
    out = [0.0]
    for u in torques:
        for _ in range(sub):
            r += h * (y / M33 + eta)
            y += h * (u - y) / TAU_W
            out.append(r)
    return np.asarray(out)


def _run(horizon_s: float, eta: float, n: int = 400) -> tuple[list[float], list[float], YawRatePredictor]:
    """Predictions r̂ and the true rates at each control instant, the measurement H old."""
    rng = np.random.default_rng(1)
    torques = list(np.clip(np.cumsum(rng.normal(0.0, 0.05, n)), -0.8, 0.8))
    sub = 100
    r = _true_rates(torques, eta, sub)
    lag = round(horizon_s / DT * sub)
    pred = YawRatePredictor(RatePredictorParams(horizon_s, TAU_W, M33))
    predicted, true = [], []
    for k in range(n):
        i = k * sub
        measured = float(r[i - lag]) if i >= lag else 0.0
        predicted.append(pred.predict(measured, DT))
        true.append(float(r[i]))
        pred.commanded(torques[k])
    return predicted, true, pred


@pytest.mark.parametrize("horizon_s", [0.004, 0.006, 0.0136])
def test_prediction_recovers_the_current_rate_from_a_delayed_one(horizon_s: float) -> None:
    predicted, true, _ = _run(horizon_s, eta=0.0)
    err = np.abs(np.subtract(predicted, true))[50:]
    delayed_err = np.abs(
        np.subtract(true[50:], true[50 - round(horizon_s / DT) : len(true) - round(horizon_s / DT)])
    )
    assert err.max() < 2e-4  # discretisation of the reference plant only
    assert delayed_err.max() > 20 * err.max()  # the delay it removes is much larger


def test_a_constant_disturbance_is_estimated_and_leaves_no_bias() -> None:
    eta = 1.5  # rad/s², the paper's yaw disturbance mean
    predicted, true, pred = _run(0.0136, eta=eta)
    assert pred.disturbance_rad_s2 == pytest.approx(eta, abs=0.01)
    bias = float(np.mean(np.subtract(predicted, true)[200:]))
    assert abs(bias) < 1e-3 < eta * 0.0136  # a plain Smith predictor would be off by η·H ≈ 0.02


def test_zero_horizon_is_the_measured_rate() -> None:
    pred = YawRatePredictor(RatePredictorParams(0.0, TAU_W, M33))
    for k in range(10):
        assert pred.predict(0.1 * k, DT) == 0.1 * k
        pred.commanded(0.5)


def test_a_variable_period_is_integrated_over_its_real_length() -> None:
    """An ATTITUDE that arrives 8 ms after the previous one: the torque was held 8 ms."""
    p = RatePredictorParams(0.008, TAU_W, M33, disturbance_time_constant_s=1e9)
    a, b = YawRatePredictor(p), YawRatePredictor(p)
    for pr in (a, b):
        pr.predict(0.0, DT)
        pr.commanded(0.4)
    ra = a.predict(0.0, 0.008)
    b.predict(0.0, DT)
    b.commanded(0.4)
    rb = b.predict(0.0, DT)
    assert ra == pytest.approx(rb, rel=1e-9)
    # 8 ms of a torque rising through the lag from 0: ∫ T = 0.4 (t − τ(1 − e^(−t/τ)))
    expected = 0.4 * (0.008 - TAU_W * (1.0 - math.exp(-0.008 / TAU_W))) / M33
    assert ra == pytest.approx(expected, rel=1e-9)


def test_group_delay_matches_px4s_gyro_filter() -> None:
    """√2/(2π f_c) is the low-frequency group delay of PX4's LowPassFilter2p (here at 1 kHz)."""
    fs, fc, f = 1000.0, 40.0, 5.0
    lp = LowPassFilter2p(fs, fc)
    t = np.arange(0, 4.0, 1.0 / fs)
    y = np.array([lp.apply(math.sin(2 * math.pi * f * ti)) for ti in t])
    keep = t > 1.0
    # phase of the output against the input at f, by projection
    ref = np.exp(-2j * math.pi * f * t[keep])
    phase = -np.angle(np.sum(y[keep] * ref) / np.sum(np.sin(2 * math.pi * f * t[keep]) * ref))
    assert phase / (2 * math.pi * f) == pytest.approx(butterworth2_group_delay_s(fc), rel=0.05)
    assert butterworth2_group_delay_s(40.0) == pytest.approx(0.005627, abs=1e-6)
    assert butterworth2_group_delay_s(0.0) == 0.0


@pytest.mark.parametrize(
    "kw", [{"horizon_s": -0.001}, {"horizon_s": math.nan}, {"horizon_s": 0.2}, {"inertia_kgm2": 0.0}]
)
def test_params_are_checked(kw: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        RatePredictorParams(**kw)
