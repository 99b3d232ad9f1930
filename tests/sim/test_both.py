"""What FIRMWARE-NOTES.md measured on both firmwares, each to its own figure."""

from __future__ import annotations

import pytest

from tests.sim.harness import arducopter_hovering, px4_offboard_hovering

HOVERING = {"ardupilot": arducopter_hovering, "px4": px4_offboard_hovering}


@pytest.mark.parametrize(
    ("firmware", "low_m", "high_m", "speed_m_s"),
    [("ardupilot", 4.2, 4.3, None), ("px4", 3.5, 4.0, (1.35, 1.65))],
)
def test_body_forward_two_m_s_for_three_s_as_measured(
    firmware: str, low_m: float, high_m: float, speed_m_s: tuple[float, float] | None
) -> None:
    """Fly 2 m/s body-forward (frame 8, mask 1479) for 3 s from a hover.

    ArduCopter covers 4.2-4.3 m; PX4 3.5-4.0 m and is still near 1.5 m/s.
    """
    rig = HOVERING[firmware]()
    start = rig.state.north_m
    rig.setpoint(2.0)
    rig.run(3.0, rig.streaming(2.0))
    assert low_m <= rig.state.north_m - start <= high_m
    if speed_m_s is not None:
        assert speed_m_s[0] <= rig.state.v_north_m_s <= speed_m_s[1]


@pytest.mark.parametrize(
    ("firmware", "low_rad", "high_rad"),
    [("ardupilot", 0.86, 0.87), ("px4", 0.68, 0.72)],
)
def test_yaw_rate_for_three_s_as_measured(
    firmware: str, low_rad: float, high_rad: float
) -> None:
    """Turn at 0.3 rad/s for 3 s: ArduCopter 0.86-0.87 rad, PX4 0.68-0.72 rad."""
    rig = HOVERING[firmware]()
    start = rig.state.yaw_rad
    rig.setpoint(yaw_rate=0.3)
    rig.run(3.0, rig.streaming(yaw_rate=0.3))
    assert low_rad <= rig.state.yaw_rad - start <= high_rad
