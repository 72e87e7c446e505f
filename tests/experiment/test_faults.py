"""Faults in the loop: each scenario as `pnav experiment --fault NAME`, pNav on the TurtleBot3 world in the
rig, the fault injected at 8 s of simulated time, the run cut at 20 s (45 s for
person-ahead). Each must end in its defined state
(pnav_hil.experiment.faults): the robot stops safely or slows to keep TTC >= t_d, the agent reconnects and
goes on where it can, and the recording keeps the messages before and after with the gap counted."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from pnav.cli import main
from pnav_hil.experiment.faults import FAULT_NAMES

pytest.importorskip("pnav_hil.rig", reason="the rig (pnav_hil.rig) is not in this tree")
pytestmark = [pytest.mark.hil, pytest.mark.slow]
RUN_S = 20.0
# After the person leaves (13 s) the robot, which had turned to go round the other way, realigns and
# needs a rotate recovery before it drives on: about 23 s in the TurtleBot3 world (seed 0).
RUN_S_BY_FAULT = {"person-ahead": 45.0}


@pytest.mark.parametrize("fault", FAULT_NAMES)
def test_a_fault_mid_loop_ends_in_its_defined_state(fault: str, tmp_path: Path, firmware_elf: Path) -> None:
    """GIVEN pNav driving the TurtleBot3 loop WHEN the fault is injected at 8 s THEN every check of the
    fault's defined state holds: telemetry before and after in the bag, TTC never below t_d, and the
    fault's own (reset counted, gap not filled and the link reconnected, the robot stopped for good after
    a lost drive or bus, the refused DVFS write reported, the robot going on after a passing fault)."""
    out = tmp_path / "out"
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(
            [
                "experiment",
                "--cases",
                "pNav",
                "--loops",
                "1",
                "--world",
                "turtlebot3",
                "--fault",
                fault,
                "--max-seconds",
                str(RUN_S_BY_FAULT.get(fault, RUN_S)),
                "--out",
                str(out),
            ]
        )
    assert code == 0
    report = json.loads((out / "report.json").read_text())
    case = report["cases"]["pNav"]
    assert report["fault"] == fault and case["faults"] == [fault]
    failed = [check for check in case["fault_checks"] if not check["met"]]
    assert case["fault_checks"] and not failed, (failed, case["events"])
    assert f"## Fault: {fault}" in (out / "report.md").read_text()
