"""Tests of swarm.tracking.robot_filter: the per-robot world-frame Kalman filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.config import ConfigError
from swarm.tracking.robot_filter import RobotFilter, RobotFilterBank, RobotFilterConfig

DT = 1 / 30
START = np.array([0.5, 1.2])
VEL = np.array([0.25, -0.15])  # [m/s]


def feed(filt: RobotFilter, frames: range, noise: float = 0.002, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for frame in frames:
        t = frame * DT
        filt.update(START + VEL * t + rng.normal(0.0, noise, 2), t)


def test_first_update_initialises_at_rest() -> None:
    filt = RobotFilter(RobotFilterConfig())
    assert filt.predict(0.0) is None and filt.last_update is None
    assert filt.coasting(1.0) == math.inf
    filt.update((1.0, 2.0), 10.0)
    assert filt.last_update == 10.0
    assert filt.predict(10.0) == pytest.approx((1.0, 2.0, 0.0, 0.0))
    assert filt.coasting(10.25) == pytest.approx(0.25)


def test_converges_to_a_constant_velocity() -> None:
    # defaults (1 m/s^2 process noise): unbiased, with a velocity error of a few cm/s
    t = 59 * DT
    states = []
    for seed in range(20):
        filt = RobotFilter(RobotFilterConfig())
        feed(filt, range(60), seed=seed)  # 2 s at 30 Hz, 2 mm noise
        state = filt.predict(t)
        assert state is not None
        states.append(state)
    est = np.array(states)
    np.testing.assert_allclose(est[:, 2:].mean(axis=0), VEL, atol=0.015)
    assert np.sqrt(np.mean(np.sum((est[:, 2:] - VEL) ** 2, axis=1))) < 0.08
    pos_err = np.hypot(*(est[:, :2] - (START + VEL * t)).T)
    assert np.max(pos_err) < 0.005


def test_predicts_through_a_gap_within_a_few_mm() -> None:
    # a robot known to move steadily: 0.1 m/s^2 process noise
    cfg = RobotFilterConfig(accel_noise=0.1)
    t = 59 * DT + 0.3
    truth = START + VEL * t
    errors = []
    for seed in range(20):
        filt = RobotFilter(cfg)
        feed(filt, range(60), seed=seed)
        state = filt.predict(t)
        assert state is not None
        errors.append(math.hypot(state[0] - truth[0], state[1] - truth[1]))
        # predict() does not change the filter: asking twice gives the same answer
        assert filt.predict(t) == state
        assert filt.last_update == pytest.approx(59 * DT)
    assert np.median(errors) < 0.004 and max(errors) < 0.008
    # the track resumes smoothly after the gap
    feed(filt, range(69, 75), seed=1)
    resumed = filt.predict(74 * DT)
    assert resumed is not None
    assert math.hypot(resumed[2] - VEL[0], resumed[3] - VEL[1]) < 0.03


def test_none_past_max_coast_then_reinitialised() -> None:
    filt = RobotFilter(RobotFilterConfig(max_coast=0.5))
    feed(filt, range(30))
    last = 29 * DT
    assert filt.predict(last + 0.49) is not None
    assert filt.predict(last + 0.51) is None
    filt.update((2.0, 0.1), last + 1.0)  # lost for 1 s: the old velocity is forgotten
    assert filt.predict(last + 1.0) == pytest.approx((2.0, 0.1, 0.0, 0.0))


def test_rejects_bad_measurements_and_old_times() -> None:
    filt = RobotFilter(RobotFilterConfig())
    filt.update(np.array([0.0, 0.0]), 1.0)
    with pytest.raises(ValueError, match="older"):
        filt.update((0.0, 0.0), 0.9)
    with pytest.raises(ValueError, match="two finite"):
        filt.update((0.0, math.nan), 1.1)
    with pytest.raises(ValueError, match="two finite"):
        filt.update((0.0, 1.0, 2.0), 1.1)  # type: ignore[arg-type]
    filt.update((0.001, 0.0), 1.0)  # the same time: fused without a prediction
    state = filt.predict(1.0)
    assert state is not None and 0.0 < state[0] < 0.001


@pytest.mark.parametrize(
    ("kwargs", "option"),
    [
        ({"accel_noise": 0.0}, "--accel-noise"),
        ({"measurement_noise": -1.0}, "--measurement-noise"),
        ({"max_coast": math.inf}, "--max-coast"),
        ({"velocity_std": 0.0}, "--velocity-std"),
    ],
)
def test_config_errors_name_the_option(kwargs: dict[str, float], option: str) -> None:
    with pytest.raises(ConfigError, match=option):
        RobotFilterConfig(**kwargs)


def test_a_bank_equals_one_filter_per_robot() -> None:
    cfg = RobotFilterConfig()
    bank = RobotFilterBank(("a", "b", "c"), cfg)
    single = {r: RobotFilter(cfg) for r in bank.robots}
    rng = np.random.default_rng(2)
    for frame in range(50):
        t = frame * DT
        seen = [r for r in bank.robots if rng.random() < 0.8 and not (r == "c" and frame < 20)]
        xy = rng.uniform(0, 2, (len(seen), 2))
        bank.update(seen, xy, t)
        for r, z in zip(seen, xy, strict=True):
            single[r].update(z, t)
        got = bank.predict(t + 0.01)
        want = {r: f.predict(t + 0.01) for r, f in single.items()}
        assert set(got) == {r for r, s in want.items() if s is not None}
        for r, state in got.items():
            assert state == pytest.approx(want[r], abs=1e-12)
    assert bank.last_update("c") == single["c"].last_update
    with pytest.raises(ValueError, match="older"):
        bank.update(["a"], [[0.0, 0.0]], 0.0)
    with pytest.raises(ValueError, match="duplicate"):
        RobotFilterBank(("a", "a"), cfg)
