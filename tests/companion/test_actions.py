"""The reference an action is flown along: constant velocity to its target, or a braking stop."""

from __future__ import annotations

import math

import pytest

from companion.actions import Action, ActionSpeeds, Pose, action_reference, apply_action
from companion.config import load_config

SPEEDS = ActionSpeeds()


def test_a_move_runs_at_constant_velocity_and_ends_on_its_target() -> None:
    start = Pose(1.0, 2.0, 1.5, math.pi / 2)  # facing north
    target = apply_action(start, Action.FORWARD, SPEEDS)
    half, v = action_reference(start, target, (0.0, 0.0, 0.0), 1.0, 0.5, 1.5)
    assert (half.x_m, half.y_m) == pytest.approx((1.0, 2.4)) and v == pytest.approx((0.0, 0.8, 0.0))
    end, v_end = action_reference(start, target, (0.0, 0.0, 0.0), 1.0, 1.0, 1.5)
    assert (end.x_m, end.y_m, end.z_m) == pytest.approx((target.x_m, target.y_m, target.z_m))
    assert v_end == (0.0, 0.0, 0.0)


def test_a_turn_while_moving_brakes_to_a_stop_instead_of_holding_the_spot() -> None:
    start = Pose(0.0, 0.0, 1.5, 0.0)
    target = apply_action(start, Action.TURN_LEFT, SPEEDS)
    v0, a = (0.8, 0.0, 0.0), 1.5  # moving east at the paper's v_x
    t_stop = 0.8 / a
    mid, v_mid = action_reference(start, target, v0, 1.0, t_stop / 2, a)
    assert mid.x_m == pytest.approx(0.8 * t_stop / 2 - 0.5 * a * (t_stop / 2) ** 2)
    assert v_mid[0] == pytest.approx(0.4) and mid.yaw_rad == target.yaw_rad
    end, v_end = action_reference(start, target, v0, 1.0, 1.0, a)
    assert end.x_m == pytest.approx(0.8**2 / (2 * a)) and end.y_m == pytest.approx(0.0)  # v^2 / 2a = 0.21 m
    assert v_end == pytest.approx((0.0, 0.0, 0.0))


def test_a_climb_brakes_horizontally_and_rises_at_v_z() -> None:
    start = Pose(0.0, 0.0, 1.5, 0.0)
    target = apply_action(start, Action.GO_UP, SPEEDS)
    ref, v = action_reference(start, target, (0.0, -0.3, 0.0), 1.0, 0.4, 1.5)
    assert ref.z_m == pytest.approx(1.7) and v[2] == pytest.approx(0.5)
    assert ref.y_m < 0.0 and v[1] == pytest.approx(-0.3 + 1.5 * 0.2)  # stopped after 0.2 s
    hover, v_hover = action_reference(start, apply_action(start, Action.HOVER, SPEEDS), (0.0, 0.0, 0.0), 1.0, 0.7, 1.5)
    assert (hover.x_m, hover.y_m, hover.z_m) == (0.0, 0.0, 1.5) and v_hover == (0.0, 0.0, 0.0)


def test_speeds_of_the_default_config_are_the_papers_and_their_steps_are_v_t_f(tmp_path) -> None:
    (tmp_path / "c.toml").write_text("")
    speeds = ActionSpeeds.from_config(load_config(tmp_path / "c.toml"))
    assert speeds == SPEEDS
    fast = ActionSpeeds(t_f_s=0.5)
    assert (fast.forward_m, fast.side_m, fast.climb_m, fast.turn_rad) == (0.4, 0.2, 0.25, math.radians(30.0) * 0.5)
