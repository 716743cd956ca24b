"""Servo models: exact following, lag settling to the first-order time constant, limits and dead time."""

import math

import numpy as np
import pytest

from rollflap_ros.sim.servo import IdealServo, LagServo


def test_ideal_servo_follows_exactly():
    servo = IdealServo()
    servo.reset(0.2)
    assert servo.update(setpoint=0.5, dt=0.01) == pytest.approx((0.5, 30.0))


def test_lag_settles_like_a_first_order_system_when_limits_are_loose():
    tau, dt = 0.02, 1e-5
    servo = LagServo(time_constant=tau, max_speed=math.inf, max_accel=math.inf)
    angles = [servo.update(setpoint=1.0, dt=dt)[0] for _ in range(int(5 * tau / dt))]
    # Analytic step response 1 − exp(−t/τ) (forward Euler with dt ≪ τ).
    assert angles[int(tau / dt) - 1] == pytest.approx(1 - math.exp(-1), abs=1e-3)
    assert angles[-1] == pytest.approx(1 - math.exp(-5), abs=1e-3)


def test_speed_and_acceleration_limits_respected_and_it_settles_without_overshoot():
    dt, v_max, a_max = 1e-3, 5.0, 200.0
    servo = LagServo(time_constant=0.005, max_speed=v_max, max_accel=a_max)
    out = np.array([servo.update(setpoint=2.0, dt=dt) for _ in range(1500)])
    angle, rate = out[:, 0], out[:, 1]
    assert np.abs(rate).max() <= v_max + 1e-12
    assert np.abs(np.diff(np.concatenate([[0.0], rate]))).max() <= a_max * dt + 1e-12
    assert angle.max() <= 2.0 + a_max * dt**2 and angle[-1] == pytest.approx(2.0, abs=1e-3)
    assert np.abs(rate).max() == pytest.approx(v_max)  # the speed limit is actually reached


def test_dead_time_delays_the_response():
    dt = 1e-3
    servo = LagServo(time_constant=0.0, max_speed=math.inf, max_accel=math.inf, dead_time=0.01)
    angles = [servo.update(setpoint=1.0, dt=dt)[0] for _ in range(20)]
    assert max(angles[:9]) == 0.0 and angles[10] == pytest.approx(1.0)


@pytest.mark.parametrize("name, value", [("time_constant", -1.0), ("max_speed", 0.0), ("max_accel", math.nan),
                                         ("dead_time", math.inf)])
def test_bad_parameters_rejected(name, value):
    kwargs = dict(time_constant=0.01, max_speed=1.0, max_accel=1.0, dead_time=0.0)
    with pytest.raises(ValueError, match=name):
        LagServo(**{**kwargs, name: value})
