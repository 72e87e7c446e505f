"""The planner as the agent runs it (PowerAwarePlanner), driving the virtual robot lock-step: statuses and
plans, replanning around an obstacle the map does not know, braking, recovery when stuck, failing clearly
when boxed in, and the run-time settings the coordinator changes.

The true pose stands in for the localization: the planner is under test here, not MCL."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from pnav.agent.planner import PlannerConfig, PlannerOutput, PlannerStatus, PowerAwarePlanner
from pnav.agent.planner.path import PathTrack
from pnav.agent.planner.recovery import RecoveryMotion
from pnav.agent.types import Plan
from pnav.errors import PnavError
from pnav.geometry import Pose2D, Twist
from pnav.profile import load_profile
from pnav_sim.motor_model import DriveTrainModel
from pnav_sim.world import World, load_layout
from pnav_sim.world.layouts import PersonSpec, Rect, box_walls, from_rects

sys.path.insert(0, str(Path(__file__).resolve().parent))
from planner_sim import DriveLog, DriveTrainPowerPredictor, drive, laser_scan_of, occupancy_map_of, pose_of

WAFFLE = load_profile("turtlebot_waffle")


def waffle_planner(
    static_rects: list[Rect], *, theta: float = 0.0, predictor: bool = False
) -> PowerAwarePlanner:
    """The Waffle's planner with the static map of static_rects (the map the agent was given)."""
    config = PlannerConfig.from_profile(WAFFLE)
    static = from_rects("map", static_rects, start_pose=(0.0, 0.0, 0.0))
    physics = (
        DriveTrainPowerPredictor(DriveTrainModel.from_profile(WAFFLE), config.dwa.period_s)
        if predictor
        else None
    )
    planner = PowerAwarePlanner(config, occupancy_map_of(static.grid), physics)
    planner.configure(theta_power=theta)
    return planner


def test_statuses_and_plans_over_a_run() -> None:
    """GIVEN the Waffle in the TurtleBot3 world with a goal at the next loop waypoint
    WHEN the planner runs THEN: with no goal it is IDLE and commands nothing; the first cycle with the goal
    is PLANNING with a global plan (kind global) from the robot to the goal and a local plan (kind local,
    the chosen trajectory from the robot); later cycles are RUNNING, with the global plan shrinking; the
    predicted power of each command is given (theta > 0); the last status is GOAL_REACHED, near the goal."""
    layout = load_layout("turtlebot3")
    world = World(layout, WAFFLE, seed=2, people=0)
    config = PlannerConfig.from_profile(WAFFLE)
    physics = DriveTrainPowerPredictor(DriveTrainModel.from_profile(WAFFLE), config.dwa.period_s)
    planner = PowerAwarePlanner(config, occupancy_map_of(layout.grid), physics)
    scan = laser_scan_of(world.scan())
    idle = planner.step(0.0, pose_of(world), Twist(), scan)
    assert idle.status is PlannerStatus.IDLE
    assert idle.command.twist == Twist()
    goal = Pose2D(*layout.waypoints[1])
    log = drive(world, planner, [goal], max_seconds=40.0)
    first, second = log.outputs[0], log.outputs[1]
    assert first.status is PlannerStatus.PLANNING
    assert first.global_plan.kind == "global" and first.local_plan.kind == "local"
    assert (first.global_plan.x_m[0], first.global_plan.y_m[0]) == pytest.approx(
        layout.waypoints[0], abs=1e-6
    )
    assert (first.global_plan.x_m[-1], first.global_plan.y_m[-1]) == pytest.approx(
        layout.waypoints[1], abs=0.05
    )
    assert len(first.local_plan.x_m) > 2
    assert (first.local_plan.x_m[0], first.local_plan.y_m[0]) == pytest.approx(layout.waypoints[0], abs=1e-6)
    assert second.status is PlannerStatus.RUNNING
    running = [output for output in log.outputs if output.status is PlannerStatus.RUNNING]
    assert all(math.isfinite(output.predicted_power_w) for output in running)
    lengths = [output.global_plan.length_m for output in running]
    assert lengths[-1] < 0.2 * lengths[0]
    assert log.outputs[-1].status is PlannerStatus.GOAL_REACHED
    final = log.poses[-1]
    assert math.hypot(final.x_m - goal.x_m, final.y_m - goal.y_m) <= config.dwa.goal_tolerance_m
    assert world.wall_contact_steps == 0


def dense(plan: Plan, step_m: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Points every step_m along a plan's polyline (the planner sends its corners only)."""
    track = PathTrack.from_points(plan.x_m, plan.y_m)
    return track.points_at(np.arange(0.0, track.length_m, step_m))


def test_replans_when_a_new_obstacle_blocks_the_path() -> None:
    """GIVEN a 6 x 4 m room with a block in the middle (two ways round it: a wide one below, a narrow one
    above), a map of it, and a crate the map does not know closing the lower way
    WHEN the Waffle is sent from the left to the right side
    THEN its first plan takes the lower way; once the LiDAR shows the crate on it, the planner replans
    (status PLANNING again) round the upper way, and the robot reaches the goal without touching anything."""
    room = [*box_walls(0.0, 0.0, 6.0, 4.0), (1.5, 1.5, 4.5, 3.2)]
    crate = (3.0, 0.0, 3.4, 1.5)  # 2.6 m from the start: beyond the obstacle range (2.5 m) at first
    world = World(from_rects("room", [*room, crate], start_pose=(0.4, 0.75, 0.0)), WAFFLE, seed=4, people=0)
    planner = waffle_planner(room)
    log = drive(world, planner, [Pose2D(5.6, 0.75)], max_seconds=120.0)
    planning = [index for index, output in enumerate(log.outputs) if output.status is PlannerStatus.PLANNING]
    assert len(planning) >= 2 and planning[0] == 0
    first_x, first_y = dense(log.outputs[planning[0]].global_plan)
    at_crate = (first_x > 2.8) & (first_x < 3.6)
    assert at_crate.any() and np.all(first_y[at_crate] < 1.5)
    replan_x, replan_y = dense(log.outputs[planning[1]].global_plan)
    over_crate = (replan_x > 2.8) & (replan_x < 3.6)
    assert over_crate.any() and np.all(replan_y[over_crate] > 3.2)
    assert log.outputs[-1].status is PlannerStatus.GOAL_REACHED
    assert world.wall_contact_steps == 0


def drive_past_two_people_who_leave(replan_period_s: float) -> tuple[DriveLog, list[float]]:
    """A 6 x 4 m room with a block in the middle and two ways round it as wide, the lower one shorter, and
    two people standing side by side in the lower way; they leave as soon as the planner has replanned
    round them (its second PLANNING). Returns the drive and the time they left."""
    room = [*box_walls(0.0, 0.0, 6.0, 4.0), (1.5, 1.5, 4.5, 2.5)]
    world = World(from_rects("room", room, start_pose=(0.4, 0.75, 0.0)), WAFFLE, seed=4, people=0)
    for y_m in (0.4, 1.1):
        world.add_person(PersonSpec(start=(3.2, y_m), speed_m_s=0.0, route=((3.2, y_m),)))
    planner = waffle_planner(room)
    planner.config = dataclasses.replace(planner.config, replan_period_s=replan_period_s)
    left_s: list[float] = []
    plans = [0]

    def leave_after_the_detour(world: World, output: PlannerOutput) -> None:
        plans[0] += output.status is PlannerStatus.PLANNING
        if plans[0] == 2 and not left_s:
            world.remove_person(1)
            world.remove_person(0)
            left_s.append(output.stamp_s)

    log = drive(world, planner, [Pose2D(5.6, 0.75)], max_seconds=120.0, on_output=leave_after_the_detour)
    assert left_s, "the planner never replanned round the people"
    assert log.outputs[-1].status is PlannerStatus.GOAL_REACHED, log.failed_reason
    assert world.wall_contact_steps == 0 and world.person_contact_steps == 0
    return log, left_s


def passing_y_m(log: DriveLog) -> float:
    """Where the robot passed the block's middle (x = 3 m)."""
    return next(pose.y_m for pose in log.poses if pose.x_m >= 3.0)


def test_a_detour_ends_once_the_people_who_closed_the_way_have_left() -> None:
    """GIVEN two people closing the short way round a block, who leave once the planner has replanned
    round them by the long way
    WHEN the planner replans every replan_period_s = 1 s (Nav2's rate)
    THEN within 1.2 s of their leaving a new plan (status still RUNNING, new_plan set) takes the short way
    again, and the robot drives it; with replan_period_s = 0 (plans only for a goal, a block or a
    recovery, as move_base's planner_frequency 0) the robot keeps to the detour until a "no progress"
    recovery, and reaches the goal at least 10 s later."""
    log, left_s = drive_past_two_people_who_leave(1.0)
    refreshed = [
        output
        for output in log.outputs
        if output.stamp_s > left_s[0] and output.new_plan and output.status is PlannerStatus.RUNNING
    ]
    assert refreshed and refreshed[0].stamp_s - left_s[0] <= 1.2
    x_m, y_m = dense(refreshed[0].global_plan)
    at_block = (x_m > 2.8) & (x_m < 3.6)
    assert at_block.any() and np.all(y_m[at_block] < 1.5)
    assert passing_y_m(log) < 1.5
    assert not any(output.status is PlannerStatus.RECOVERING for output in log.outputs)
    kept, _ = drive_past_two_people_who_leave(0.0)
    recovering = [output for output in kept.outputs if output.status is PlannerStatus.RECOVERING]
    assert recovering and "no progress" in recovering[0].reason
    assert kept.reached[0] - log.reached[0] >= 10.0


def test_brakes_when_an_obstacle_is_suddenly_too_close() -> None:
    """GIVEN the Waffle at full speed (0.2 m/s) 0.45 m from a wall it faces (every trajectory of the window
    would end inside the footprint) WHEN the planner steps THEN it brakes at the drive's full deceleration
    (0.2 - 0.415 m/s^2 x 0.05 s) rather than recovering or failing."""
    rects = box_walls(0.0, 0.0, 6.0, 4.0)
    world = World(from_rects("room", rects, start_pose=(5.55, 2.0, 0.0)), WAFFLE, seed=1, people=0)
    planner = waffle_planner(rects)
    planner.set_goal(0.0, Pose2D(5.5, 0.5))
    output = planner.step(0.0, pose_of(world), Twist(0.2, 0.0, 0.0), laser_scan_of(world.scan()))
    assert output.status in (PlannerStatus.PLANNING, PlannerStatus.RUNNING)
    assert output.choice is None
    assert output.command.twist.linear_x_m_s == pytest.approx(
        0.2 - planner.config.limits.wheel_accel_m_s2 * 0.05
    )


def test_holds_still_without_a_fresh_scan() -> None:
    """GIVEN the Waffle with a goal in an empty room WHEN it has no scan yet THEN it commands nothing and
    says it waits for one; WHEN its last scan is older than scan_timeout_s (1 s) THEN it holds still
    again (the LiDAR stopped: it would drive blind); WHEN a fresh scan comes THEN it drives on."""
    rects = box_walls(0.0, 0.0, 4.0, 4.0)
    world = World(from_rects("room", rects, start_pose=(1.0, 2.0, 0.0)), WAFFLE, seed=1, people=0)
    planner = waffle_planner(rects)
    planner.set_goal(0.0, Pose2D(3.0, 2.0))
    blind = planner.step(0.0, pose_of(world), Twist(), None)
    assert blind.command.twist == Twist() and blind.reason == "waiting for a LiDAR scan"
    scan = laser_scan_of(world.scan())
    fresh = planner.step(0.05, pose_of(world), Twist(), scan)
    assert fresh.command.twist.linear_x_m_s > 0.0 and fresh.reason == ""
    stale = planner.step(1.55, pose_of(world), Twist(), scan)
    assert stale.command.twist == Twist()
    assert stale.reason == "no LiDAR scan for 1.55 s: holding still"
    assert stale.status is PlannerStatus.RUNNING


def test_recovery_frees_a_robot_stuck_in_a_tight_pocket() -> None:
    """GIVEN the Waffle (body 0.28 x 0.31 m, footprint circle 0.22 m) parked in a pocket the map does not
    know, 0.4 m wide and open behind: the side walls are inside its footprint circle, so it may neither turn
    on the spot nor drive on
    WHEN it is sent to a goal beyond the pocket
    THEN the planner RECOVERs (no admissible trajectory), backing off out of the pocket first, straight back
    with no sideways component (a differential base refuses even 1e-16 m/s), then plans round it and
    reaches the goal, never touching a wall."""
    room = box_walls(0.0, 0.0, 6.0, 4.0)
    pocket = [(2.3, 1.7, 2.4, 2.3), (1.95, 2.2, 2.4, 2.3), (1.95, 1.7, 2.4, 1.8)]
    world = World(from_rects("room", [*room, *pocket], start_pose=(2.0, 2.0, 0.0)), WAFFLE, seed=6, people=0)
    planner = waffle_planner(room)
    motions: list[RecoveryMotion | None] = []
    original_step = planner.recovery.step

    def watched(now_s: float, pose: Pose2D, costmap: object) -> Twist | None:
        motions.append(planner.recovery.motion)
        return original_step(now_s, pose, planner.local_costmap)

    planner.recovery.step = watched  # type: ignore[method-assign]
    log = drive(world, planner, [Pose2D(4.5, 2.0)], max_seconds=150.0)
    recovering = [output for output in log.outputs if output.status is PlannerStatus.RECOVERING]
    assert recovering and "no admissible trajectory" in recovering[0].reason
    assert motions[0] is RecoveryMotion.BACK_OFF
    assert min(output.command.twist.linear_x_m_s for output in recovering) < 0.0
    assert all(output.command.twist.linear_y_m_s == 0.0 for output in recovering)
    assert log.outputs[-1].status is PlannerStatus.GOAL_REACHED, log.failed_reason
    assert world.wall_contact_steps == 0


def test_boxed_in_robot_fails_clearly_after_its_recoveries() -> None:
    """GIVEN the Waffle inside a closed 0.6 m box the map does not know, sent to a goal outside it
    WHEN the planner runs THEN it replans, finds the way closed by what the LiDAR sees, RECOVERs (rotating
    on the spot: there is nowhere to back off to) max_recoveries times, then reports FAILED with the reason,
    commanding nothing more, and the robot never touched the box."""
    room = box_walls(0.0, 0.0, 6.0, 4.0)
    world = World(
        from_rects("room", [*room, *box_walls(1.7, 1.7, 2.3, 2.3)], start_pose=(2.0, 2.0, 0.0)),
        WAFFLE,
        seed=8,
        people=0,
    )
    planner = waffle_planner(room)
    log = drive(world, planner, [Pose2D(4.5, 2.0)], max_seconds=120.0)
    statuses = [output.status for output in log.outputs]
    assert PlannerStatus.RECOVERING in statuses
    assert statuses[-1] is PlannerStatus.FAILED
    assert log.failed_reason.startswith("stuck: 3 recoveries did not free the robot")
    assert "blocked by obstacles the LiDAR sees" in log.failed_reason
    assert log.outputs[-1].command.twist == Twist()
    assert world.wall_contact_steps == 0
    after = planner.step(world.time_s, pose_of(world), Twist(), None)
    assert after.status is PlannerStatus.FAILED and after.command.twist == Twist()


def test_goal_yaw_is_turned_to_when_a_tolerance_is_set() -> None:
    """GIVEN a yaw goal tolerance of 0.1 rad and a goal facing +y WHEN the Waffle arrives facing +x
    THEN it turns on the spot onto the goal's yaw before reporting GOAL_REACHED."""
    rects = box_walls(0.0, 0.0, 4.0, 4.0)
    world = World(from_rects("room", rects, start_pose=(1.0, 2.0, 0.0)), WAFFLE, seed=1, people=0)
    planner = waffle_planner(rects)
    planner.config = PlannerConfig(**{**planner.config.__dict__, "yaw_goal_tolerance_rad": 0.1})
    log = drive(world, planner, [Pose2D(2.5, 2.0, math.pi / 2)], max_seconds=60.0)
    assert log.outputs[-1].status is PlannerStatus.GOAL_REACHED
    assert abs(log.poses[-1].yaw_rad - math.pi / 2) <= 0.1


# Run-time settings.


def test_controller_frequency_and_theta_change_while_running() -> None:
    """GIVEN a running planner WHEN the coordinator sets 10 Hz THEN the dynamic window doubles (twice the
    period to accelerate in); WHEN it sets 30 Hz THEN it shrinks to a third of that; WHEN it sets theta
    THEN the next cycles weigh power; WHEN it asks for sample counts or a shorter sim time THEN they apply."""
    planner = waffle_planner(box_walls(0.0, 0.0, 4.0, 4.0))
    widths = {}
    for frequency in (10, 20, 30):
        planner.configure(controller_frequency_hz=frequency)
        samples, _ = planner.dwa.sample_window(Twist(0.1, 0.0, 0.0))
        widths[frequency] = np.ptp(samples[:, 0])
    assert widths[10] == pytest.approx(2 * widths[20])
    assert widths[30] == pytest.approx(widths[10] / 3)
    planner.configure(theta_power=0.7, sim_time_s=1.0, vx_samples=10, wz_samples=12)
    assert planner.settings.theta_power == 0.7
    samples, shape = planner.dwa.sample_window(Twist())
    assert shape == (10, 1, 12)
    planner.set_speed_cap(0.05)
    assert planner.settings.speed_cap_m_s == 0.05
    planner.set_speed_cap(None)
    assert planner.settings.speed_cap_m_s == math.inf


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"controller_frequency_hz": 0.0}, r"controller_frequency_hz = 0.0 Hz; use a value in \[1, 100\] Hz"),
        ({"theta_power": -1.0}, r"weights alpha, beta, gamma, theta"),
        ({"theta_power": math.nan}, r"theta_power is NaN"),
        (
            {"sim_time_s": 7.0},
            r"reach 1.62 m \(with the footprint\), beyond the local costmap's half size 1.50",
        ),
        ({"vy_samples": 5}, r"vy_samples = 5"),
        ({"max_vx_m_s": 0.5}, r"max_vx_m_s = 0.5 m/s; use a value in \[0.01, 0.210801\] m/s"),
        ({"sim_speed": 1.0}, r"unknown planner setting sim_speed"),
    ],
)
def test_bad_run_time_settings_are_refused_and_change_nothing(
    changes: dict[str, float], message: str
) -> None:
    """GIVEN a running planner WHEN a setting is out of range, NaN, unknown, sideways for a differential
    robot, or would make trajectories leave the local costmap THEN PnavError names it and the settings are
    unchanged."""
    planner = waffle_planner(box_walls(0.0, 0.0, 4.0, 4.0))
    before = planner.settings
    with pytest.raises(PnavError, match=message):
        planner.configure(**changes)
    assert planner.settings == before


def test_speed_cap_holds_in_closed_loop() -> None:
    """GIVEN a speed cap of 0.08 m/s set by the coordinator WHEN the Waffle drives 2.5 m across an empty room
    THEN no command exceeds 0.08 m/s and it still arrives."""
    rects = box_walls(0.0, 0.0, 4.0, 4.0)
    world = World(from_rects("room", rects, start_pose=(0.6, 2.0, 0.0)), WAFFLE, seed=1, people=0)
    planner = waffle_planner(rects)
    planner.set_speed_cap(0.08)
    log = drive(world, planner, [Pose2D(3.1, 2.0)], max_seconds=60.0)
    assert max(abs(output.command.twist.linear_x_m_s) for output in log.outputs) <= 0.08 + 1e-9
    assert log.outputs[-1].status is PlannerStatus.GOAL_REACHED
