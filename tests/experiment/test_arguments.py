"""`pnav experiment`'s arguments: cases, worlds (built-in, a ROS map YAML, --waypoints, a loop chosen
through a map's free space), loops and the output folder. Every bad argument is one line, exit 2, before
any case runs."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import label  # type: ignore[import-untyped]

from pnav.cli import main
from pnav.errors import PnavError
from pnav_hil.experiment.cases import CASES, parse_cases
from pnav_hil.experiment.worlds import (
    LOOP_CLEARANCE_MARGIN_M,
    MIN_WAYPOINT_SPACING_M,
    footprint_radius_m,
    resolve_world,
)
from pnav_sim.world.layouts import MAPS_DIR

MAP_YAML = MAPS_DIR / "turtlebot3_world.yaml"


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    code = main(["experiment", *args])
    return code, capsys.readouterr().err


def test_cases_are_the_papers_four_by_name_or_policy() -> None:
    """GIVEN case lists WHEN parsed THEN names match in any letter case or by their agent policy, the order
    is kept, and an unknown or repeated case is refused naming it."""
    assert [case.policy for case in CASES] == ["default", "udvfs", "pnav+udvfs", "pnav"]
    assert [case.name for case in parse_cases("pnav, sp")] == ["pNav", "SP"]
    assert [case.name for case in parse_cases("udvfs,PNAV+UDVFS")] == ["SP+uDVFS", "pNav+uDVFS"]
    assert [case.slug for case in CASES] == ["sp", "sp-udvfs", "pnav-udvfs", "pnav"]
    with pytest.raises(PnavError, match="unknown case 'fast'"):
        parse_cases("SP,fast")
    with pytest.raises(PnavError, match="given twice"):
        parse_cases("SP,default")


def test_built_in_worlds_run_their_robot_and_their_own_loop() -> None:
    """GIVEN the built-in worlds WHEN resolved THEN the TurtleBot3 world runs the TurtleBot Waffle and the
    office and warehouse run Donkey, each with the world's own loop; --profile overrides the robot."""
    expected = {"turtlebot3": "turtlebot_waffle", "office": "donkey", "warehouse": "donkey"}
    for name, robot in expected.items():
        world = resolve_world(name)
        assert world.profile_name == robot and world.waypoints_source == "world"
        assert len(world.waypoints) == 4
    assert resolve_world("office", profile="turtlebot_waffle").profile_name == "turtlebot_waffle"


def test_a_map_without_waypoints_gets_a_loop_through_its_free_space() -> None:
    """GIVEN a ROS map YAML and no --waypoints WHEN resolved THEN the loop has four waypoints, each where
    the robot fits with the margin to spare, at least MIN_WAYPOINT_SPACING_M apart, all in one connected
    free region (so every leg can be driven), the robot starts on the first facing the second, and the
    choice is the same every time."""
    world = resolve_world(str(MAP_YAML))
    assert world.waypoints_source == "chosen" and len(world.waypoints) == 4
    grid = world.layout.grid
    needed = footprint_radius_m(world.profile) + LOOP_CLEARANCE_MARGIN_M
    roomy = grid.clearance_m() >= needed
    components, _ = label(roomy)
    cells = [grid.cell_of(x, y) for x, y in world.waypoints]
    assert all(roomy[row, column] for row, column in cells)
    assert len({int(components[row, column]) for row, column in cells}) == 1
    points = np.asarray(world.waypoints)
    spacing = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    assert spacing[~np.eye(4, dtype=bool)].min() >= MIN_WAYPOINT_SPACING_M
    assert world.layout.start_pose[:2] == world.waypoints[0]
    assert resolve_world(str(MAP_YAML)).waypoints == world.waypoints


def test_waypoints_from_a_file_are_checked_against_the_map(tmp_path: Path) -> None:
    """GIVEN waypoint files WHEN resolved THEN `x y` and `x, y` lines with comments are read; a waypoint in
    a wall, a line that is not two numbers, or a single waypoint is refused naming the line or count."""
    good = tmp_path / "loop.txt"
    good.write_text("# the lanes\n-1.65 -0.55\n1.65, -0.55  # east\n\n1.65 0.55\n")
    world = resolve_world("turtlebot3", waypoints_file=good)
    assert world.waypoints == ((-1.65, -0.55), (1.65, -0.55), (1.65, 0.55))
    assert world.waypoints_source == "file"
    for text, message in (
        ("-1.65 -0.55\n0 0\n", "waypoint 2 (0, 0) is 0.10 m from a wall"),
        ("-1.65 -0.55\n1.65 x\n", "line 2"),
        ("-1.65 -0.55\n", "holds 1 waypoints"),
        ("-1.65 -0.55\n40 40\n", "outside the map"),
    ):
        bad = tmp_path / "bad.txt"
        bad.write_text(text)
        with pytest.raises(PnavError, match=re.escape(message)):
            resolve_world("turtlebot3", waypoints_file=bad)


def test_bad_arguments_are_one_line_errors_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """GIVEN an unknown case, world, fault or profile, loops < 1, a map too tight for the robot, an out dir
    that is a file, one that holds an earlier experiment and one that cannot be written WHEN `pnav
    experiment` runs THEN each exits 2 with one line naming the problem, and no case ran (no case folder)."""
    out = tmp_path / "out"
    a_file = tmp_path / "file"
    a_file.write_text("")
    earlier = tmp_path / "earlier"
    (earlier / "sp").mkdir(parents=True)
    cases: list[tuple[list[str], str]] = [
        (["--cases", "SP,turbo"], "unknown case 'turbo'"),
        (["--world", "moon"], "unknown world 'moon'"),
        (["--world", str(tmp_path / "none.yaml")], "not found"),
        (["--loops", "0"], "--loops 0 is out of range"),
        (["--loops", "x"], "'x' is not a whole number"),
        (["--jobs", "0"], "--jobs 0 is out of range"),
        (["--max-seconds", "-1"], "--max-seconds -1 is out of range"),
        (["--fault", "meteor"], "invalid choice: 'meteor'"),
        (["--profile", "unicycle"], "profile unicycle not found"),
        (["--world", str(MAP_YAML), "--profile", "donkey"], "smaller than"),
        (["--out", str(a_file)], "is a file"),
        (["--out", str(earlier)], "holds an earlier experiment (sp)"),
    ]
    if os.geteuid() != 0:  # root writes into read-only folders
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        cases.append((["--out", str(locked / "x")], "cannot be written"))
    for arguments, message in cases:
        if "--out" not in arguments:
            arguments = [*arguments, "--out", str(out)]
        try:
            code, err = run(capsys, *arguments)
        except SystemExit as exit_:  # argparse's own errors exit from parse_args
            code, err = int(exit_.code or 0), capsys.readouterr().err
        assert code == 2 and message in err and err.count("\n") == 1, (arguments, err)
    assert not (out / "sp").exists()
    shutil.rmtree(out, ignore_errors=True)
