"""The coordinator: frequency choice under the safe-time constraint, modes with hysteresis, the TTC floor.

P_ES comes from pnav_sim.jetson.export.ModelPowerPredictor: the virtual Jetson's rail model
(model.operating_point) behind the EmbeddedPowerPredictor interface, standing in for the trained linear
model, which another part of the agent provides.
"""

from __future__ import annotations

import itertools
import math
import random
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pnav.agent.coordinator import (
    CONTROLLER_FREQUENCIES_HZ,
    MAX_PARTICLES_RANGE,
    YOLO_WAIT_RANGE_MS,
    Coordinator,
    CoordinatorConfig,
    CoordinatorInputs,
    Decision,
    Mode,
    ModeState,
    PlannerStatus,
    decide,
)
from pnav.agent.timeline import DelayTable, DelayTableError
from pnav.errors import PnavError
from pnav.profile import ProfileError, load_profile, resolve_profile_path
from pnav_sim.jetson.export import ModelPowerPredictor

PREDICTOR = ModelPowerPredictor()
DONKEY = load_profile("donkey")
COORDINATOR = Coordinator.from_profile(DONKEY, PREDICTOR)
TABLE = DelayTable.load(CoordinatorConfig.from_profile(DONKEY).delay_table_path)
T_D_S = COORDINATOR.config.t_d_s
PERIOD_S = 1.0 / DONKEY.section("lidar").get_float("rate_hz")
DT0_WORST_MS = 1000.0 / max(
    DONKEY.section("camera").get_float("rate_hz"), DONKEY.section("lidar").get_float("rate_hz")
)
WINDOW_S = 5.0


def inputs(
    stamp_s: float = 0.0,
    ttc_s: float = math.inf,
    *,
    fov: float | None = 0.95,
    confidence: float | None = 80.0,
    progressing: bool = True,
    deviating: bool = False,
    status: PlannerStatus = PlannerStatus.RUNNING,
    speed_mps: float = 0.5,
    window_s: float = WINDOW_S,
) -> CoordinatorInputs:
    return CoordinatorInputs(
        stamp_s, fov, confidence, progressing, deviating, status, ttc_s, window_s, speed_mps
    )


def brute_force_worst_ms(cpu_mhz: float, gpu_mhz: float, yolo_wait_ms: float = 0.0) -> float:
    """dt0 + dt1 + dt2 + dt3 (worst case), straight from the table file, without the coordinator's code."""
    row = TABLE.at(cpu_mhz, gpu_mhz)
    return (
        DT0_WORST_MS
        + max(row.slam_worst_ms, row.detector_worst_ms + yolo_wait_ms)
        + row.costmap_worst_ms
        + row.planner_worst_ms
    )


FASTEST_ROW = min(TABLE.pairs, key=lambda row: brute_force_worst_ms(row.cpu_mhz, row.gpu_mhz))
SLOWDOWN = 1.0 + COORDINATOR.config.max_cpu_slowdown_pct / 100.0


def within_slowdown(row: Any) -> bool:
    """Localization and costmap + planner (worst case) within the profile's slowdown of the fastest row."""
    return (
        row.slam_worst_ms <= FASTEST_ROW.slam_worst_ms * SLOWDOWN
        and row.costmap_worst_ms + row.planner_worst_ms
        <= (FASTEST_ROW.costmap_worst_ms + FASTEST_ROW.planner_worst_ms) * SLOWDOWN
    )


def brute_force_feasible(t_c_s: float) -> list[tuple[float, float, float]]:
    """(P_ES, cpu, gpu) of every pair keeping t_c - delays - P >= t_d and the CPU tasks' pace."""
    return [
        (PREDICTOR.total_w(row.cpu_mhz, row.gpu_mhz), row.cpu_mhz, row.gpu_mhz)
        for row in TABLE.pairs
        if t_c_s - brute_force_worst_ms(row.cpu_mhz, row.gpu_mhz) / 1000.0 - PERIOD_S >= T_D_S
        and within_slowdown(row)
    ]


CHEAPEST_IN_OPEN_SPACE = min(brute_force_feasible(math.inf))[1:]


SAVING = ModeState(mode=Mode.POWER_SAVING)
TTCS = st.one_of(st.floats(min_value=0.0, max_value=15.0), st.just(math.inf))


@settings(max_examples=300, deadline=None)
@given(ttc_s=TTCS, window_s=st.floats(min_value=0.5, max_value=10.0))
def test_power_saving_picks_the_cheapest_pair_that_keeps_the_constraint(
    ttc_s: float, window_s: float
) -> None:
    """GIVEN power-saving mode and any TTC (inf: no obstacle in the window)
    WHEN the coordinator decides
    THEN if some pair keeps the constraint, its pair has the least P_ES of all such pairs (brute force
    over the table file) and keeps the constraint with its yolo_wait too; if none does, the fastest pair."""
    decision, _ = decide(COORDINATOR, inputs(10.0, ttc_s, window_s=window_s), SAVING)
    t_c_s = ttc_s if math.isfinite(ttc_s) else window_s
    feasible = brute_force_feasible(t_c_s)
    if feasible:
        assert decision.constraint_met and decision.mode is Mode.POWER_SAVING
        assert decision.predicted_power_w == pytest.approx(min(feasible)[0], rel=1e-12)
        worst_ms = brute_force_worst_ms(decision.cpu_mhz, decision.gpu_mhz, decision.yolo_wait_ms)
        assert t_c_s - worst_ms / 1000.0 - PERIOD_S >= T_D_S - 1e-9
    else:
        assert not decision.constraint_met and decision.mode is Mode.PERFORMANCE
        fastest = min(TABLE.pairs, key=lambda row: brute_force_worst_ms(row.cpu_mhz, row.gpu_mhz))
        assert (decision.cpu_mhz, decision.gpu_mhz) == (fastest.cpu_mhz, fastest.gpu_mhz) == (2265.6, 1377.0)
        assert decision.yolo_wait_ms == 0


@settings(max_examples=300, deadline=None)
@given(
    ttc_s=TTCS,
    mode=st.sampled_from(list(Mode)),
    previous_ms=st.floats(min_value=0.0, max_value=3000.0),
    speed_mps=st.floats(min_value=0.05, max_value=1.5),
)
def test_no_decision_breaks_the_constraint(
    ttc_s: float, mode: Mode, previous_ms: float, speed_mps: float
) -> None:
    """GIVEN any mode, TTC, speed and pipeline state WHEN the coordinator decides
    THEN either the chosen pair keeps s_t >= t_d + P at the current speed, or the velocity is capped so that
    at the capped speed the same TTC distance keeps it with the slowest pipeline in flight, or it stops."""
    state = ModeState(mode=mode, pipeline_worst_ms=previous_ms)
    decision, _ = decide(COORDINATOR, inputs(3.0, ttc_s, speed_mps=speed_mps), state)
    t_c_s = ttc_s if math.isfinite(ttc_s) else WINDOW_S
    worst_s = brute_force_worst_ms(decision.cpu_mhz, decision.gpu_mhz, decision.yolo_wait_ms) / 1000.0
    if decision.constraint_met:
        assert t_c_s - worst_s - PERIOD_S >= T_D_S - 1e-9
    else:
        assert all(
            t_c_s - brute_force_worst_ms(row.cpu_mhz, row.gpu_mhz) / 1000.0 - PERIOD_S < T_D_S
            for row in TABLE.pairs
            if mode is Mode.POWER_SAVING or (row.cpu_mhz, row.gpu_mhz) == (2265.6, 1377.0)
        )
    if math.isinf(ttc_s):
        assert math.isinf(decision.velocity_cap_mps)
        return
    reacting_s = max(worst_s, previous_ms / 1000.0)
    if decision.velocity_cap_mps < speed_mps:
        if decision.velocity_cap_mps > 0.0:
            free_distance_m = ttc_s * speed_mps
            capped_ttc_s = free_distance_m / decision.velocity_cap_mps
            assert capped_ttc_s - reacting_s - PERIOD_S >= T_D_S - 1e-9
        else:
            assert speed_mps * (ttc_s - reacting_s - PERIOD_S) / T_D_S < COORDINATOR.config.stop_below_mps
    else:
        assert ttc_s - reacting_s - PERIOD_S >= T_D_S - 1e-9


def test_obstacle_too_close_for_any_pair_means_full_performance_and_a_stop() -> None:
    """GIVEN power saving at 0.5 m/s WHEN an obstacle appears 1.0 s ahead (less than t_d + the fastest
    pipeline) THEN the fastest pair, yolo_wait 0, the performance parameters and a velocity cap of 0."""
    decision, state = decide(COORDINATOR, inputs(1.0, 1.0), SAVING)
    assert (decision.cpu_mhz, decision.gpu_mhz) == (2265.6, 1377.0)
    assert decision.velocity_cap_mps == 0.0 and not decision.constraint_met
    performance = COORDINATOR.config.performance
    assert (decision.mode, decision.yolo_wait_ms, decision.max_particles) == (
        Mode.PERFORMANCE,
        0,
        performance.max_particles,
    )
    assert decision.reason.startswith("performance for safety (locality: power saving")
    assert "no pair keeps" in decision.reason and decision.reason.endswith("stop")
    # The state keeps the locality's mode: once the obstacle is gone, power saving returns at once.
    assert state.mode is Mode.POWER_SAVING
    after, _ = decide(COORDINATOR, inputs(1.2, math.inf), state)
    assert after.mode is Mode.POWER_SAVING and math.isinf(after.velocity_cap_mps)


@pytest.mark.parametrize("arc_given", [False, True], ids=["cap-on-the-window", "cap-on-the-arc"])
def test_ttc_floor_holds_when_an_obstacle_appears_ahead(arc_given: bool) -> None:
    """GIVEN the robot at 0.5 m/s in power saving (open space, cheapest pair) and a closed loop where the
    coordinator decides once per scan (5 Hz), its velocity cap reaches the wheels only after the worst-case
    pipeline delay of the pair in force when the scan was taken, and the wheels accelerate at 0.5 m/s^2 and
    brake at 1 m/s^2
    WHEN a static obstacle appears 2.0 m ahead (TTC 4 s: the pair in force can still react) and the goal
    lies beyond it
    THEN the coordinator climbs to full performance, caps the velocity down to a stop short of the obstacle,
    and the measured TTC (distance / speed) never falls below t_d; whether the cap reads the window's TTC
    or the TTC along the robot's arc at its own speed (path_ttc_s, as the agent gives it)."""
    coordinator = Coordinator.from_profile(DONKEY, PREDICTOR)
    max_speed_mps, accel, decel, step_s = 0.5, 0.5, 1.0, 0.01
    appear_s, appear_distance_m = 4.0, 2.0
    position_m, speed_mps, cap_in_force = 0.0, 0.0, math.inf
    obstacle_m: float | None = None
    pending: list[tuple[float, float]] = []
    in_force_worst_s = 0.0
    lowest_ttc_s = math.inf
    decisions: list[Decision] = []
    for index in range(4000):  # 40 s
        now_s = index * step_s
        if obstacle_m is None and now_s >= appear_s:
            obstacle_m = position_m + appear_distance_m
        if index % 20 == 0:  # one scan, one TTC, one decision
            distance_m = math.inf if obstacle_m is None else obstacle_m - position_m
            # On its way: at its own speed, or straight ahead at V at rest (as CollisionPredictor gives it).
            way_speed_mps = speed_mps if speed_mps > 0.0 else max_speed_mps
            sample = CoordinatorInputs(
                now_s, 0.92, 70.0, True, False, PlannerStatus.RUNNING, distance_m / max_speed_mps, WINDOW_S,
                speed_mps, max_speed_mps, distance_m / way_speed_mps if arc_given else None,
                way_speed_mps if arc_given else None,
            )  # fmt: skip
            decision = coordinator.decide(sample)
            decisions.append(decision)
            pending.append((now_s + in_force_worst_s, decision.velocity_cap_mps))
            in_force_worst_s = (
                brute_force_worst_ms(decision.cpu_mhz, decision.gpu_mhz, decision.yolo_wait_ms) / 1e3
            )
        while pending and pending[0][0] <= now_s:
            cap_in_force = pending.pop(0)[1]
        target = min(max_speed_mps, cap_in_force)
        speed_mps = (
            min(target, speed_mps + accel * step_s)
            if target > speed_mps
            else max(target, speed_mps - decel * step_s)
        )
        position_m += speed_mps * step_s
        if obstacle_m is not None:
            assert position_m < obstacle_m
            if speed_mps > 0.0:
                lowest_ttc_s = min(lowest_ttc_s, (obstacle_m - position_m) / speed_mps)
    before = [d for d in decisions if d.stamp_s < appear_s]
    assert before[-1].mode is Mode.POWER_SAVING
    assert (before[-1].cpu_mhz, before[-1].gpu_mhz) == CHEAPEST_IN_OPEN_SPACE
    after = [d for d in decisions if d.stamp_s >= appear_s]
    assert any((d.cpu_mhz, d.gpu_mhz) == (2265.6, 1377.0) and not d.constraint_met for d in after)
    assert after[-1].velocity_cap_mps == 0.0 and speed_mps == 0.0
    assert lowest_ttc_s >= T_D_S, f"measured TTC fell to {lowest_ttc_s:.3f} s"
    assert obstacle_m is not None and obstacle_m - position_m > 0.1


def run_modes(coordinator: Coordinator, overlaps: list[float], period_s: float = 0.2) -> list[Mode]:
    modes = []
    for index, overlap in enumerate(overlaps):
        modes.append(coordinator.decide(inputs(index * period_s, fov=overlap)).mode)
    return modes


def transitions(modes: list[Mode]) -> int:
    return sum(1 for a, b in itertools.pairwise(modes) if a is not b)


def test_locality_noise_around_a_threshold_does_not_flap() -> None:
    """GIVEN FOV overlap noise of +-0.02 around the exit threshold 0.80 (band 0.05, hold 1 s)
    WHEN 300 decisions are made, starting in power saving
    THEN the mode changes at most once; the same noise with no band and no hold flaps many times."""
    rng = random.Random(7)
    config = COORDINATOR.config
    noisy = [config.fov_overlap_min + rng.uniform(-0.02, 0.02) for _ in range(300)]
    coordinator = Coordinator.from_profile(DONKEY, PREDICTOR)
    coordinator.state = ModeState(mode=Mode.POWER_SAVING)
    assert transitions(run_modes(coordinator, noisy)) <= 1
    entering = [
        config.fov_overlap_min + config.fov_overlap_hysteresis + rng.uniform(-0.02, 0.02) for _ in range(300)
    ]
    coordinator.state = ModeState()
    assert transitions(run_modes(coordinator, entering)) <= 1
    plain = Coordinator(
        replace(config, fov_overlap_hysteresis=0.0, power_saving_hold_s=0.0), COORDINATOR.timeline, PREDICTOR
    )
    assert transitions(run_modes(plain, noisy)) > 20


def test_modes_follow_the_locality_checker() -> None:
    """GIVEN good locality WHEN it holds for the hold time THEN power saving; WHEN the overlap drops, the
    confidence drops, the planner deviates or there are no frames THEN performance in the same decision;
    WHEN the planner is PLANNING or not progressing THEN power saving is not entered."""
    config = COORDINATOR.config
    coordinator = Coordinator.from_profile(DONKEY, PREDICTOR)
    hold_s = config.power_saving_hold_s
    assert coordinator.decide(inputs(0.0)).mode is Mode.PERFORMANCE
    assert coordinator.decide(inputs(hold_s - 0.01)).mode is Mode.PERFORMANCE
    assert coordinator.decide(inputs(hold_s)).mode is Mode.POWER_SAVING
    drops = [
        {"fov": config.fov_overlap_min - 0.01},
        {"confidence": config.confidence_min - 1.0},
        {"deviating": True},
        {"fov": None},
        {"confidence": None},
    ]
    for drop in drops:
        coordinator.state = ModeState(mode=Mode.POWER_SAVING)
        decision = coordinator.decide(inputs(5.0, **drop))  # type: ignore[arg-type]
        assert decision.mode is Mode.PERFORMANCE, drop
        assert decision.yolo_wait_ms == 0 and decision.max_particles == config.performance.max_particles
    for blocker in ({"status": PlannerStatus.PLANNING}, {"progressing": False}, {"fov": 0.82}):
        coordinator.state = ModeState()
        modes = [coordinator.decide(inputs(t * 0.2, **blocker)).mode for t in range(20)]  # type: ignore[arg-type]
        assert set(modes) == {Mode.PERFORMANCE}, blocker
    # Inside the band, power saving holds: 0.82 is above the exit threshold.
    coordinator.state = ModeState(mode=Mode.POWER_SAVING)
    assert coordinator.decide(inputs(9.0, fov=0.82)).mode is Mode.POWER_SAVING


def test_parameters_are_the_modes_rows_within_the_papers_ranges() -> None:
    """GIVEN both shipped profiles WHEN the coordinator decides in each mode with a clear path
    THEN the parameters are the mode's row, inside the paper's table (yolo_wait [0, 200] ms, max_particles
    [500, 3000], controller_frequency {10, 20, 30}); power saving waits the most the slack allows."""
    for name in ("donkey", "turtlebot_waffle"):
        profile = load_profile(name)
        coordinator = Coordinator.from_profile(profile, PREDICTOR)
        config = coordinator.config
        for mode, row in ((Mode.POWER_SAVING, config.power_saving), (Mode.PERFORMANCE, config.performance)):
            decision, _ = decide(coordinator, inputs(0.0, math.inf, window_s=8.0), ModeState(mode=mode))
            assert decision.mode is mode
            assert (decision.max_particles, decision.amcl_beams) == (row.max_particles, row.amcl_beams)
            assert (
                decision.controller_frequency_hz == row.controller_frequency_hz in CONTROLLER_FREQUENCIES_HZ
            )
            assert decision.planner_theta == row.planner_theta
            assert decision.yolo_wait_ms == row.yolo_wait_ms
            assert YOLO_WAIT_RANGE_MS[0] <= decision.yolo_wait_ms <= YOLO_WAIT_RANGE_MS[1]
            assert MAX_PARTICLES_RANGE[0] <= decision.max_particles <= MAX_PARTICLES_RANGE[1]
        assert config.power_saving.max_particles < config.performance.max_particles
        assert config.power_saving.controller_frequency_hz < config.performance.controller_frequency_hz
        assert config.performance.yolo_wait_ms == 0 and config.performance.planner_theta == 0.0
    # Little slack (50 ms above what the cheapest pair needs): the wait shrinks to what the detector
    # branch can still afford.
    t_c_s = COORDINATOR.required_ttc_horizon_s + 0.05
    decision, _ = decide(COORDINATOR, inputs(0.0, t_c_s), SAVING)
    assert decision.constraint_met
    assert 0 <= decision.yolo_wait_ms < COORDINATOR.config.power_saving.yolo_wait_ms
    with_more = brute_force_worst_ms(decision.cpu_mhz, decision.gpu_mhz, decision.yolo_wait_ms + 2)
    assert t_c_s - with_more / 1000.0 - PERIOD_S < T_D_S


def test_walls_beside_a_corridor_raise_the_clocks_but_do_not_stop_the_robot() -> None:
    """GIVEN the robot at rest or moving in a corridor: the window's worst case is 1.3 s (a turn into the
    wall beside it) but nothing lies on its own arc (path_ttc_s inf)
    WHEN the coordinator decides
    THEN the clocks go to full performance (no pair keeps s_t >= t_d at 1.3 s) and the speed is not capped,
    so the robot is never held at a standstill by walls it is not driving into; and with an obstacle on
    its arc the cap follows the free distance on the arc."""
    for speed_mps in (0.0, 0.2):
        corridor = CoordinatorInputs(
            0.0, 0.95, 80.0, True, False, PlannerStatus.RUNNING, 1.3, WINDOW_S, speed_mps, 0.5,
            path_ttc_s=math.inf, path_speed_mps=speed_mps or 0.5,
        )  # fmt: skip
        decision = COORDINATOR.decide(corridor)
        assert (decision.cpu_mhz, decision.gpu_mhz) == (2265.6, 1377.0) and not decision.constraint_met
        assert decision.velocity_cap_mps == math.inf, decision.reason
    ahead = replace(inputs(ttc_s=1.3, speed_mps=0.2), ttc_speed_mps=0.5, path_ttc_s=10.0)  # 2 m ahead
    decision = COORDINATOR.decide(ahead)
    assert 0.0 < decision.velocity_cap_mps < (2.0 - 0.5 * PERIOD_S) / T_D_S, decision.reason


def test_power_saving_lowers_the_gpu_and_keeps_the_cpu_tasks_pace() -> None:
    """GIVEN open space in power saving WHEN the profile allows the CPU tasks 6 % of slowdown THEN the
    coordinator runs the GPU at its lowest level and a CPU clock whose localization and costmap + planner
    (worst case) are within 6 % of the fastest pair's: 2188.8 / 420.75 MHz on the AGX Xavier, about 17 W
    below full performance; WHEN the profile sets no limit THEN the cheapest pair of all, 1190.4 / 420.75."""
    open_space = inputs(0.0, math.inf, window_s=WINDOW_S)
    paced, _ = decide(COORDINATOR, open_space, SAVING)
    assert COORDINATOR.config.max_cpu_slowdown_pct == 6.0
    assert (paced.cpu_mhz, paced.gpu_mhz) == (2188.8, 420.75) == CHEAPEST_IN_OPEN_SPACE
    assert within_slowdown(TABLE.at(paced.cpu_mhz, paced.gpu_mhz))
    assert PREDICTOR.total_w(2265.6, 1377.0) - paced.predicted_power_w > 15.0
    unlimited = Coordinator(
        replace(COORDINATOR.config, max_cpu_slowdown_pct=math.inf), COORDINATOR.timeline, PREDICTOR
    )
    cheapest, _ = decide(unlimited, open_space, SAVING)
    assert (cheapest.cpu_mhz, cheapest.gpu_mhz) == (1190.4, 420.75)
    assert cheapest.predicted_power_w < paced.predicted_power_w


def test_an_infinite_ttc_counts_as_the_window() -> None:
    """GIVEN no obstacle in the TTC window WHEN the window is at least required_ttc_horizon_s
    THEN power saving runs the cheapest pair; WHEN it is shorter THEN a dearer pair, and no velocity cap."""
    cheapest = COORDINATOR.cheapest_allowed
    window_s = COORDINATOR.required_ttc_horizon_s
    decision, _ = decide(COORDINATOR, inputs(0.0, math.inf, window_s=window_s + 1e-6), SAVING)
    assert (decision.cpu_mhz, decision.gpu_mhz) == (cheapest.cpu_mhz, cheapest.gpu_mhz)
    assert (cheapest.cpu_mhz, cheapest.gpu_mhz) == CHEAPEST_IN_OPEN_SPACE
    shorter, _ = decide(COORDINATOR, inputs(0.0, math.inf, window_s=window_s - 0.05), SAVING)
    assert shorter.predicted_power_w > decision.predicted_power_w
    assert math.isinf(shorter.velocity_cap_mps)


def test_decide_is_a_pure_function_of_inputs_and_state() -> None:
    """GIVEN one state and one input WHEN decided twice THEN the same decision and next state, the state
    untouched."""
    state = ModeState(mode=Mode.POWER_SAVING, pipeline_worst_ms=900.0)
    first = decide(COORDINATOR, inputs(2.0, 3.3), state)
    second = decide(COORDINATOR, inputs(2.0, 3.3), state)
    assert first == second and state == ModeState(mode=Mode.POWER_SAVING, pipeline_worst_ms=900.0)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"ttc_s": math.nan}, "ttc_s = nan"),
        ({"ttc_s": -1.0}, "ttc_s = -1.0"),
        ({"fov_overlap": 1.5}, "fov_overlap = 1.5"),
        ({"particle_confidence": math.nan}, "particle_confidence"),
        ({"speed_mps": math.nan}, "speed_mps = nan"),
        ({"ttc_horizon_s": math.inf}, "ttc_horizon_s"),
        ({"ttc_s": 2.0, "speed_mps": 0.0}, "ttc_speed_mps"),
        ({"stamp_s": math.inf}, "stamp_s"),
    ],
)
def test_bad_inputs_are_one_line_errors(changes: dict[str, float], message: str) -> None:
    """GIVEN a NaN, negative or inconsistent input WHEN the inputs are built THEN one line names it."""
    with pytest.raises(PnavError, match=message) as error:
        replace(inputs(), **changes)
    assert "\n" not in str(error.value) and error.value.fix


def test_a_predictor_without_a_value_is_refused() -> None:
    """GIVEN a predictor that gives NaN for a pair WHEN the coordinator is built THEN one line names it."""

    class Broken(ModelPowerPredictor):
        def total_w(self, cpu_mhz: float, gpu_mhz: float) -> float:
            return math.nan if cpu_mhz > 2200 else super().total_w(cpu_mhz, gpu_mhz)

    with pytest.raises(PnavError, match=r"P_ES = nan W at 2265\.6"):
        Coordinator.from_profile(DONKEY, Broken())


def _profile_with(tmp_path: Path, old: str, new: str) -> Path:
    text = resolve_profile_path("donkey").read_text()
    table = CoordinatorConfig.from_profile(DONKEY).delay_table_path
    text = text.replace('delay_table = "delays/agx_xavier.toml"', f'delay_table = "{table}"')
    assert old in text
    path = tmp_path / "robot.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "error", "message"),
    [
        ("t_d_s = 1.0", "t_d_s = 1.0\nt_safe = 2", ProfileError, "coordinator.t_safe is not a known key"),
        (
            "amcl_beams = 30\ncontroller_frequency_hz = 20",
            "amcl_beams = 30\ncontroller_frequency_hz = 15",
            ProfileError,
            "is not allowed",
        ),
        ("yolo_wait_ms = 200", "yolo_wait_ms = 300", ProfileError, "yolo_wait_ms = 300 is out of range"),
        ("max_particles = 500", "max_particles = 100", ProfileError, "max_particles = 100 is out of range"),
        ('frequencies = "optimise"', 'frequencies = "fast"', ProfileError, "is not allowed"),
        ("amcl_beams = 180", "amcl_beams = 360", DelayTableError, "amcl_beams 180 < 360"),
        ('model = "agx_xavier"', 'model = "agx_orin"', DelayTableError, "profiled on 'agx_xavier'"),
        (
            "fov_overlap_min = 0.8",
            "fov_overlap_min = 1.2",
            ProfileError,
            "fov_overlap_min = 1.2 is out of range",
        ),
    ],
)
def test_profile_mistakes_are_one_line_errors(
    tmp_path: Path, old: str, new: str, error: type[Exception], message: str
) -> None:
    """GIVEN a [coordinator] (or [jetson]) table with one mistake WHEN the coordinator is built from it
    THEN one line names the file, the key and the fix."""
    path = _profile_with(tmp_path, old, new)
    with pytest.raises(error, match=message) as raised:
        Coordinator.from_profile(load_profile(path), PREDICTOR)
    assert "\n" not in str(raised.value)
