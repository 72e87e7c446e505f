"""`pnav experiment` end to end in the rig: SP and pNav for one loop on the TurtleBot3 world, the agent's
code in the loop with the real firmware in simavr, the virtual drives and the virtual Jetson. The tables
come from the agent's bags (what the host measured) and the rig's ground truth."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import pytest
from rosbags.highlevel import AnyReader

from pnav.cli import main

pytest.importorskip("pnav_hil.rig", reason="the rig (pnav_hil.rig) is not in this tree")
pytestmark = [pytest.mark.hil, pytest.mark.slow]


@pytest.fixture(scope="module")
def short_run(
    tmp_path_factory: pytest.TempPathFactory, firmware_elf: Path
) -> tuple[Path, dict[str, Any], str]:
    out = tmp_path_factory.mktemp("experiment") / "out"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(
            [
                "experiment",
                "--cases",
                "SP,pNav",
                "--loops",
                "1",
                "--world",
                "turtlebot3",
                "--out",
                str(out),
                "--jobs",
                "2",
            ]
        )
    assert code == 0
    return out, json.loads((out / "report.json").read_text()), stdout.getvalue()


def test_a_short_run_completes_its_loops_and_pnav_draws_less_than_sp(
    short_run: tuple[Path, dict[str, Any], str],
) -> None:
    """GIVEN SP and pNav for one loop of the TurtleBot3 world WHEN the experiment runs THEN both complete
    their loop, every table figure is measured (power per rail from the board and tegrastats, latencies,
    finish time, localization error, TTC, prediction accuracy), pNav's total power is below SP's, the
    measured TTC never fell below t_d, and the comparison table was printed."""
    _, report, stdout = short_run
    for name in ("SP", "pNav"):
        case = report["cases"][name]
        assert case["loops_completed"] == 1, (name, case["events"])
        for rail in ("GPU", "CPU", "SOC", "VDDRQ", "SYS5V", "motor", "total"):
            assert case["power_w"][rail] is not None and case["power_w"][rail] >= 0.0, (name, rail)
        assert all(value is not None for value in case["latency_ms"].values()), case["latency_ms"]
        assert case["finish_time_s"]["avg"] > 0 and case["localization_error"]["position_m"] is not None
        assert case["ttc_s"]["below_t_d"] == 0 and case["ttc_s"]["samples"] > 0
        assert case["prediction_accuracy"] is not None and case["prediction_accuracy"] > 50.0
    assert report["cases"]["pNav"]["power_w"]["total"] < report["cases"]["SP"]["power_w"]["total"]
    assert "| Power (W) | SP | pNav |" in stdout and "targets met:" in stdout
    assert math.isfinite(report["reductions_pct"]["SP"])


def test_each_case_leaves_a_readable_bag_and_rrd(short_run: tuple[Path, dict[str, Any], str]) -> None:
    """GIVEN the same run WHEN its recordings are opened THEN each case has an MCAP bag that rosbags opens
    with the board's power, the Jetson's rails and the agent's monitors in it, the coordinator's decisions
    in pNav's only (SP runs without the coordinator), and a non-empty .rrd."""
    out, report, _ = short_run
    for name in ("SP", "pNav"):
        files = report["files"][name]
        with AnyReader([out / files["bag"]]) as reader:
            counts = {connection.topic: connection.msgcount for connection in reader.connections}
        for topic in ("/pdms/power", "/jetson/power", "/pnav/monitors", "/cmd_vel"):
            assert counts.get(topic, 0) > 0, (name, topic)
        assert (counts.get("/pnav/decision", 0) > 0) == (name == "pNav"), (name, counts)
        assert (out / files["rrd"]).stat().st_size > 0
