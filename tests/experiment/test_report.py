"""The report writer: report.md with the paper's tables (each cell this run's figure and the paper's),
report.json with the issue's schema, and the PNG figures. The runs here are bags of known contents written
by pnav's recorder and ground truth built in the test (a unit test of the writer, not of the rig: the
rig's runs are in test_experiment_run.py); the same inputs give the same bytes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from experiment_bags import Phase, write_bag

from pnav_hil.experiment.cases import CASES, Case
from pnav_hil.experiment.runner import CaseRun, ExperimentOptions, prepare_out_dir, run_experiment
from pnav_hil.experiment.series import GroundTruth, Loop
from pnav_hil.experiment.worlds import resolve_world

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# Per case: the motor current (mA at 24 V) and the GPU rail (mW); the other rails the same in every case.
READINGS = {
    "SP": (1000, 15000.0),
    "SP+uDVFS": (1000, 10000.0),
    "pNav+uDVFS": (700, 6000.0),
    "pNav": (700, 2000.0),
}
OTHER_RAILS = {"CPU": 8000.0, "SOC": 4000.0, "CV": 0.0, "VDDRQ": 2000.0, "SYS5V": 4000.0}


def recorded_case(options: ExperimentOptions, case: Case, out_dir: Path) -> CaseRun:
    """A case 'run': a 6 s bag of constant readings and two loops of 2.5 s (the second unfinished in
    SP+uDVFS), latencies 10 % higher in pNav."""
    out_dir.mkdir(parents=True)
    motor_ma, gpu_mw = READINGS[case.name]
    bag = write_bag(out_dir / "bag", [Phase(6.0, motor_ma, {"GPU": gpu_mw, **OTHER_RAILS})], start_s=0.0)
    scan_s = np.arange(0.0, 6.0, 0.2)
    pose = np.column_stack((scan_s, np.zeros_like(scan_s), np.zeros_like(scan_s)))
    loops = (Loop(0.5, 3.0), Loop(3.0, None if case.name == "SP+uDVFS" else 5.5))
    scale = 1.1 if case.name == "pNav" else 1.0
    latency = {
        "AMCL": [40.0 * scale],
        "Local costmap": [100.0],
        "Local planner": [560.0],
        "End-to-end": [100.0],
    }
    estimate = pose + np.array([0.05, 0.0, 0.02])
    samples = {task: np.array(values) for task, values in latency.items()}
    truth = GroundTruth(scan_s, pose, estimate, loops, samples, end_s=6.0)
    return CaseRun(case, bag, None, truth, None)


def experiment(out_dir: Path) -> ExperimentOptions:
    world = resolve_world("turtlebot3")
    prepare_out_dir(out_dir, CASES)
    return ExperimentOptions(CASES, 2, world, 7, out_dir, None, "pnav experiment --loops=2 --seed=7")


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    run_experiment(experiment(out), recorded_case, progress=lambda _: None)
    return out


def test_report_json_holds_the_issues_schema(written: Path) -> None:
    """GIVEN four recorded cases WHEN the report is written THEN report.json holds world, seed and waypoints
    and, per case, power_w per rail and total (the host's readings: SP 24 W motor + 33 W Jetson), latency_ms,
    finish_time_s, localization_error, ttc_s, t_d_s, loops, loops_completed, prediction_accuracy; pNav's
    reduction over SP is computed from the totals."""
    data = json.loads((written / "report.json").read_text())
    assert data["world"] == "turtlebot3" and data["seed"] == 7
    assert data["waypoints"] == [[-1.65, -0.55], [1.65, -0.55], [1.65, 0.55], [-1.65, 0.55]]
    assert list(data["cases"]) == ["SP", "SP+uDVFS", "pNav+uDVFS", "pNav"]
    sp = data["cases"]["SP"]
    for key in (
        "power_w",
        "latency_ms",
        "finish_time_s",
        "localization_error",
        "ttc_s",
        "t_d_s",
        "loops",
        "loops_completed",
        "prediction_accuracy",
    ):
        assert key in sp, key
    assert sp["power_w"]["motor"] == pytest.approx(24.0, abs=0.01)
    assert sp["power_w"]["GPU"] == pytest.approx(15.0, abs=0.001)
    assert sp["power_w"]["total"] == pytest.approx(24.0 + 15.0 + 8.0 + 4.0 + 2.0 + 4.0, abs=0.01)
    pnav_total = 16.8 + 2.0 + 18.0
    assert data["cases"]["pNav"]["power_w"]["total"] == pytest.approx(pnav_total, abs=0.01)
    assert data["reductions_pct"]["SP"] == pytest.approx(100 * (1 - pnav_total / 57.0), abs=0.01)
    assert sp["localization_error"] == {"position_m": 0.05, "orientation_rad": 0.02}
    assert sp["finish_time_s"]["avg"] == 2.5 and sp["loops_completed"] == 2
    assert data["cases"]["SP+uDVFS"]["loops_completed"] == 1
    assert sp["t_d_s"] == 1.0 and sp["latency_ms"]["amcl"] == 40.0
    assert data["cases"]["pNav"]["latency_ms"]["amcl"] == 44.0
    assert sp["ttc_s"]["avg"] is None  # the bag holds no monitors: unmeasured, not invented


def test_report_md_puts_the_papers_figure_beside_each_of_ours(written: Path) -> None:
    """GIVEN the same report WHEN report.md is read THEN every table of the paper is there, each cell is
    'this run (the paper)' (the GPU row: 15.00 (15.19) for SP ... 2.00 (2.22) for pNav), the targets are
    judged (pNav's AMCL latency +10 % misses the +6 % target), and the figures and the world are linked."""
    text = (written / "report.md").read_text()
    for heading in (
        "## Power",
        "## Task latency",
        "## Loop finish time",
        "## Localization error",
        "## Time to collision",
        "## Power predictor",
        "## Targets (issue 12)",
        "## Figures",
    ):
        assert heading in text, heading
    gpu_row = next(line for line in text.splitlines() if line.startswith("| GPU |"))
    assert "15.00 (15.19)" in gpu_row and "10.00 (10.30)" in gpu_row and "2.00 (2.22)" in gpu_row
    assert "86.7 % (85.4 %)" in gpu_row  # pNav below SP: this run, the paper's 85.41 %
    amcl = next(line for line in text.splitlines() if line.startswith("| pNav AMCL latency vs SP |"))
    assert "+10.0 %" in amcl and "**no**" in amcl
    assert "| SP+uDVFS loops completed | 2 of 2 | 1 of 2 | 5 of 5 | **no** |" in text
    assert "Waypoints (the world's own loop): (-1.65, -0.55)" in text
    for name in ("power_per_rail", "ttc", "latency", "timeline_sp", "timeline_pnav", "world"):
        assert f"](figures/{name}.png)" in text, name


def test_figures_are_pngs_and_the_same_inputs_give_the_same_bytes(written: Path, tmp_path: Path) -> None:
    """GIVEN the report's figures WHEN read THEN each is a PNG of some size, and a second report of the same
    runs is byte for byte the same (report.md, report.json and every figure)."""
    figures = sorted((written / "figures").glob("*.png"))
    assert len(figures) == 8  # world, power per rail, TTC, latency, four timelines
    assert all(path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 5000 for path in figures)
    again = tmp_path / "again"
    run_experiment(experiment(again), recorded_case, progress=lambda _: None)
    for path in [written / "report.md", written / "report.json", *figures]:
        relative = path.relative_to(written)
        assert (again / relative).read_bytes() == path.read_bytes(), relative
