"""The paper's tables computed from a run: on bags of known contents written by pnav's recorder (an honest
unit test of the computations: the readings are constant per phase, so each mean is known) and on
ground-truth series built in the test. End-to-end runs through the rig are in test_experiment_run.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from experiment_bags import Phase, is_close, motor_w, write_bag

from pnav.agent.power_model import LinearEmbeddedPowerModel, MlpMotorPowerModel, PowerModel, RailModel
from pnav_hil.experiment import paper
from pnav_hil.experiment.series import GroundTruth, Loop, Measured, Series, read_measured
from pnav_hil.experiment.tables import (
    CaseResult,
    TtcStats,
    case_result,
    check_targets,
    localization_error,
    power_w,
    prediction_accuracy_pct,
    run_window,
    sample_and_hold,
    ttc_stats,
)

XAVIER_SP = {"GPU": 15000.0, "CPU": 9000.0, "SOC": 5000.0, "CV": 0.0, "VDDRQ": 3000.0, "SYS5V": 5000.0}
XAVIER_SAVING = {"GPU": 2000.0, "CPU": 7000.0, "SOC": 4000.0, "CV": 0.0, "VDDRQ": 1500.0, "SYS5V": 4000.0}


def truth_of(loops: tuple[Loop, ...], end_s: float, **latency: list[float]) -> GroundTruth:
    scan_s = np.arange(0.0, end_s, 0.2)
    true_pose = np.column_stack((scan_s, np.zeros_like(scan_s), np.zeros_like(scan_s)))
    return GroundTruth(
        scan_s=scan_s,
        true_pose=true_pose,
        estimate=true_pose.copy(),
        loops=loops,
        latency_ms={name: np.asarray(values) for name, values in latency.items()},
        end_s=end_s,
    )


@pytest.fixture(scope="module")
def two_phase_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 s at SP-like readings (1.5 A on the motor rail), then 3 s at power-saving readings (0.5 A)."""
    folder = tmp_path_factory.mktemp("bag")
    return write_bag(
        folder / "agent",
        [Phase(2.0, 1500, XAVIER_SP), Phase(3.0, 500, XAVIER_SAVING, cpu_mhz=1190.4, gpu_mhz=420.75)],
    )


def test_power_per_rail_is_the_mean_of_what_the_host_recorded(two_phase_bag: Path) -> None:
    """GIVEN a bag whose board telemetry carries 1.5 A then 0.5 A at 24 V on the motor rail and whose
    tegrastats readings carry known Jetson rails WHEN the power table is computed over the second phase
    only, and then over both THEN each rail is the phase's value (motor 12 W from the board's telemetry;
    GPU 2 W...), the total is the sum of the six rails (CV left out, as in the paper), and over both phases
    each rail is the time-weighted mean (2 s and 3 s)."""
    measured = read_measured(two_phase_bag, "motor_24v")
    saving = power_w(measured, 3.05, 5.95)
    assert is_close(saving["motor"], motor_w(Phase(0, 500, {})))
    for rail in ("GPU", "CPU", "SOC", "VDDRQ", "SYS5V"):
        assert is_close(saving[rail], XAVIER_SAVING[rail] / 1000.0), rail
    assert is_close(saving["total"], 12.0 + (2.0 + 7.0 + 4.0 + 1.5 + 4.0))
    both = power_w(measured, 1.0, 6.0)
    assert is_close(both["motor"], (2 * 36.0 + 3 * 12.0) / 5, tolerance=0.01)
    assert is_close(both["GPU"], (2 * 15.0 + 3 * 2.0) / 5, tolerance=0.01)
    assert measured.topic_counts["/pdms/power"] == 500
    assert measured.cpu_mhz.values.max() == pytest.approx(2265.6, abs=0.01)


def constant_model(motor_w: float, embedded_w: float) -> PowerModel:
    """A power model that predicts motor_w + embedded_w whatever the input (an MLP with zero weights)."""
    motor = MlpMotorPowerModel(
        weights=(np.zeros((9, 1)), np.zeros((1, 1))),
        biases=(np.zeros(1), np.zeros(1)),
        activation="relu",
        input_offset=np.zeros(9),
        input_scale=np.ones(9),
        output_offset=motor_w,
        output_scale=1.0,
    )
    embedded = LinearEmbeddedPowerModel({"GPU": RailModel(("one",), np.array([embedded_w]))})
    return PowerModel("donkey", motor, embedded)


def test_prediction_accuracy_is_the_papers_formula_over_the_control_cycles(two_phase_bag: Path) -> None:
    """GIVEN the second phase (measured 12 W motor + 18.5 W Jetson = 30.5 W) and a model that predicts
    32 W WHEN the e2e accuracy is computed THEN it is 1 - 1.5 / 30.5 (the paper's 1 - mean |error| / mean
    measured), in %; a model that predicts exactly gives 100 %."""
    measured = read_measured(two_phase_bag, "motor_24v")
    off = prediction_accuracy_pct(measured, constant_model(12.0, 20.0), 3.2, 5.8)
    assert off == pytest.approx(100.0 * (1.0 - 1.5 / 30.5), abs=0.05)
    exact = prediction_accuracy_pct(measured, constant_model(12.0, 18.5), 3.2, 5.8)
    assert exact == pytest.approx(100.0, abs=0.05)


def test_ttc_is_sampled_at_5_hz_and_the_safety_check_sees_every_sample() -> None:
    """GIVEN a TTC at 20 Hz that dips to 0.5 s for one 50 ms sample between two 5 Hz ticks, and is infinite
    (nothing within the horizon) for one second WHEN the TTC table is computed THEN the 5 Hz grid holds
    5 samples per second and misses the dip (as a 5 Hz recorder would), its infinite samples are counted
    apart, and the safety figures (min_all, below_t_d) still see the dip."""
    t = np.round(np.arange(0.0, 4.0, 0.05), 6)
    values = np.full(len(t), 4.0)
    values[(t >= 1.0) & (t < 2.0)] = math.inf
    values[np.isclose(t, 3.05)] = 0.5
    stats = ttc_stats(Series(t, values), 0.0, 3.8, t_d_s=1.0)
    assert stats.samples == 20 and stats.infinite == 5
    assert stats.min == 4.0 and stats.avg == 4.0 and stats.max == 4.0
    assert stats.min_all == 0.5 and stats.below_t_d == 1
    held = sample_and_hold(Series(np.array([0.1, 0.5]), np.array([1.0, 2.0])), 0.0, 1.0, 5.0)
    assert held.tolist() == [1.0, 1.0, 2.0, 2.0, 2.0]  # the tick at 0.0 s is before the first sample


def test_the_window_localization_error_and_finish_times_come_from_the_ground_truth() -> None:
    """GIVEN two loops (finished after 10 s and 12 s) and a third unfinished, and an estimate 0.1 m beside
    the true pose and 0.05 rad off WHEN the tables are computed THEN the window runs from the first start to
    the run's end, the finish times are 10 and 12 s, 2 of 3 loops completed, and the error is 0.1 m and
    0.05 rad."""
    loops = (Loop(1.0, 11.0), Loop(11.0, 23.0), Loop(23.0, None))
    truth = truth_of(loops, 30.0)
    assert run_window(truth) == (1.0, 30.0)
    estimate = truth.true_pose + np.array([0.0, 0.1, -0.05])
    shifted = GroundTruth(truth.scan_s, truth.true_pose, estimate, loops, {}, end_s=30.0)
    assert localization_error(shifted, 1.0, 30.0) == pytest.approx((0.1, 0.05))
    empty = Measured("none", _empty_recording(), Series(), Series(), {}, {})
    result = case_result("SP", empty, shifted, loops=3, t_d_s=1.0, model=None)
    assert result.finish_times_s == (10.0, 12.0) and result.loops_completed == 2
    assert result.finish_time == paper.Spread(11.0, 10.0, 12.0)
    json = result.to_json()
    assert json["finish_time_s"] == {"avg": 11.0, "min": 10.0, "max": 12.0, "loops": [10.0, 12.0]}
    assert json["power_w"]["total"] is None  # no readings: unmeasured, not zero


def _empty_recording() -> object:
    from pnav.agent.training import Recording

    empty = np.zeros(0)
    return Recording(
        "none", empty, np.zeros((0, 3)), empty, np.zeros((0, 3)), empty, empty, empty, {}, empty, empty, 0, 0
    )


def result_of(
    case: str,
    total_w: float,
    *,
    latency: float = 100.0,
    finish: float = 20.0,
    error: float = 0.1,
    ttc_min: float = 2.0,
    completed: int = 1,
) -> CaseResult:
    rails = {
        "GPU": 0.0,
        "CPU": 0.0,
        "SOC": 0.0,
        "VDDRQ": 0.0,
        "SYS5V": 0.0,
        "motor": total_w,
        "total": total_w,
    }
    return CaseResult(
        case=case,
        power_w=rails,
        latency_ms=dict.fromkeys(paper.TASKS, latency),
        finish_times_s=(finish,) * completed,
        localization_error=(error, error),
        ttc=TtcStats(5.0, ttc_min, 9.0, 10, 0, ttc_min, 1 if ttc_min < 1.0 else 0),
        t_d_s=1.0,
        loops=1,
        loops_completed=completed,
        prediction_accuracy_pct=96.0,
        window_s=(0.0, 20.0),
    )


def test_targets_are_judged_against_sp_and_sp_udvfs_of_the_same_run() -> None:
    """GIVEN pNav at 36 W against SP at 60 W (-40 %) and SP+uDVFS at 54 W (-33.3 %), pNav's latency +5 %,
    its finish time +7 %, its error the same, and SP+uDVFS's TTC once below t_d and one loop unfinished
    WHEN the targets are checked THEN both power targets are met, latency is met, the finish time is not,
    localization is met, SP+uDVFS fails the TTC and loops targets; without SP the SP targets are n/a."""
    results = {
        "SP": result_of("SP", 60.0),
        "SP+uDVFS": result_of("SP+uDVFS", 54.0, ttc_min=0.8, completed=0),
        "pNav": result_of("pNav", 36.0, latency=105.0, finish=21.4),
    }
    checks = {check.name: check for check in check_targets(results)}
    assert checks["pNav total power below SP"].met is True
    assert checks["pNav total power below SP"].value == "40.0 %"
    assert checks["pNav total power below SP+uDVFS"].met is True
    assert checks["pNav End-to-end latency vs SP"].met is True
    assert checks["pNav loop finish time vs SP"].met is False
    assert checks["pNav localization error (position) vs SP"].met is True
    assert checks["SP+uDVFS measured TTC never below t_d"].met is False
    assert checks["SP+uDVFS loops completed"].met is False
    assert checks["pNav measured TTC never below t_d"].met is True
    without_sp = {check.name: check for check in check_targets({"pNav": results["pNav"]})}
    assert without_sp["pNav total power below SP"].met is None


def test_end_to_end_latency_is_scan_stamp_to_the_command_sent_with_it() -> None:
    """GIVEN commands every 50 ms and scans taken at 0.0 and 0.2 s that reached the agent 101 ms and 130 ms
    later (the costmap's latency) WHEN the end-to-end latency is computed THEN each is from the scan's stamp
    to the first command at or after its arrival (150 ms each), and it fills the End-to-end row when
    the rig gives none."""
    from pnav.agent.training import Recording

    commands = np.round(np.arange(0.0, 1.0, 0.05), 6)
    empty = np.zeros(0)
    recording = Recording(
        "e2e",
        commands,
        np.zeros((len(commands), 3)),
        empty,
        np.zeros((0, 3)),
        empty,
        empty,
        empty,
        {},
        empty,
        empty,
        0.0,
        1.0,
    )
    scans = Series(np.array([0.101, 0.33]), np.array([0.0, 0.2]))
    measured = Measured("e2e", recording, Series(), Series(), {}, {}, scans=scans)
    assert measured.end_to_end_ms().values == pytest.approx([150.0, 150.0])
    from pnav_hil.experiment.tables import latency_ms, latency_samples_ms

    truth = truth_of((), 1.0, AMCL=[40.0])
    means = latency_ms(latency_samples_ms(measured, truth))
    assert means["End-to-end"] == pytest.approx(150.0) and means["AMCL"] == 40.0
    assert math.isnan(means["Local costmap"])


def test_a_bag_without_commands_gives_its_power_and_na_for_the_rest(tmp_path: Path) -> None:
    """GIVEN a bag with the board's and the Jetson's readings but no commands, feedback or monitors (an
    agent that never drove) WHEN it is read and its row computed THEN the power is there, the prediction
    accuracy and the TTC are NaN (n/a in the report), and nothing raises."""
    bag = write_bag(tmp_path / "bag", [Phase(1.0, 500, XAVIER_SAVING)], with_drive_topics=False)
    measured = read_measured(bag, "motor_24v")
    assert len(measured.recording.command_s) == 0 and len(measured.ttc_s) == 0
    result = case_result(
        "SP", measured, truth_of((), 2.0), loops=1, t_d_s=1.0, model=constant_model(12.0, 18.5)
    )
    assert is_close(result.power_w["motor"], 12.0) and math.isnan(result.prediction_accuracy_pct)
    assert math.isnan(result.ttc.min_all) and result.loops_completed == 0
