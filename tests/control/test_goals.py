"""Goal selection: every transition of the paper's state machine."""

from __future__ import annotations

from app.control.goals import GoalParams, GoalState, lift_goal, start, step_goal
from app.core.scene import Scene

S = Scene()
P = GoalParams()
LOW = (0.0, 0.0, 0.67)  # near the table
HIGH = (0.0, 0.0, 0.50)  # lifted (150 mm or more above the table)


def go(state: GoalState, *, tip: tuple = LOW, grasped: bool, auto: bool) -> GoalState:
    return step_goal(state, tip=tip, grasped=grasped, eversion_automated=auto, scene=S, params=P)


def test_starts_grasping_item_one() -> None:
    s = start(S)
    assert (s.phase, s.item, s.goal) == ("grasping", 0, S.item_grasp_point(0))
    assert go(s, grasped=False, auto=False) == s


def test_manual_eversion_has_no_lifting_phases() -> None:
    s = go(start(S), grasped=True, auto=False)
    assert (s.phase, s.goal) == ("placing", S.target_place_point(0))
    s = go(s, grasped=False, auto=False)
    assert (s.phase, s.item, s.goal) == ("grasping", 1, S.item_grasp_point(1))
    s = go(s, grasped=True, auto=False)
    assert (s.phase, s.goal) == ("placing", S.target_place_point(1))
    s = go(s, tip=(0.1, 0.2, 0.67), grasped=False, auto=False)
    assert (s.phase, s.goal) == ("done", (0.1, 0.2, 0.67))  # goal = tip: no force at the end


def test_automated_eversion_lifts_before_each_new_goal() -> None:
    tip = (-0.15, -0.12, 0.67)
    s = go(start(S), tip=tip, grasped=True, auto=True)
    assert s.phase == "lifting-with-item"
    assert abs((tip[2] - s.goal[2]) - 0.15) < 1e-12  # 150 mm above the tip, along the body
    assert go(s, tip=tip, grasped=True, auto=True).phase == "lifting-with-item"
    s = go(s, tip=(-0.12, -0.1, 0.54), grasped=True, auto=True)
    assert (s.phase, s.goal) == ("placing", S.target_place_point(0))
    s = go(s, grasped=False, auto=True)
    assert s.phase == "lifting-without-item"
    s = go(s, tip=HIGH, grasped=False, auto=True)
    assert (s.phase, s.item) == ("grasping", 1)
    s = go(go(s, grasped=True, auto=True), tip=HIGH, grasped=True, auto=True)
    assert s.phase == "placing"
    assert go(s, grasped=False, auto=True).phase == "done"  # nothing left to lift clear for


def test_done_is_final() -> None:
    s = GoalState("done", 1, LOW)
    assert go(s, tip=HIGH, grasped=True, auto=True).phase == "done"


def test_lift_goal_lies_on_the_body() -> None:
    tip = (0.2, -0.1, 0.6)
    g = lift_goal(tip, 0.15)
    cross = (tip[1] * g[2] - tip[2] * g[1], tip[2] * g[0] - tip[0] * g[2])
    assert max(abs(c) for c in cross) < 1e-12 and abs(g[2] - 0.45) < 1e-12
