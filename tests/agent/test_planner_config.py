"""The [planner] table of the robot profiles: both shipped profiles load, bad tables are refused with the
file, the key and the fix, and the host's planner imports neither the simulator nor SciPy."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from pnav.agent.planner import PlannerConfig
from pnav.errors import PnavError
from pnav.profile import PROFILES_DIR, ProfileError, load_profile


@pytest.mark.parametrize("name", ["donkey", "turtlebot_waffle"])
def test_shipped_profiles_give_a_planner_within_the_robot_limits(name: str) -> None:
    """GIVEN a shipped profile WHEN its planner settings are read THEN the DWA runs at 20 Hz with Nav2 DWB's
    1.7 s and 20 x 20 samples (x 5 sideways for the mecanum Donkey), its speeds fit the wheels' limits,
    theta is positive (pNav; the coordinator sets 0 for SP), trajectories fit the local costmap and
    the global plan is refreshed every second (Nav2's rate)."""
    config = PlannerConfig.from_profile(load_profile(name))
    dwa, limits = config.dwa, config.limits
    assert (dwa.controller_frequency_hz, dwa.sim_time_s, dwa.vx_samples, dwa.wz_samples) == (
        20.0,
        1.7,
        20,
        20,
    )
    assert dwa.vy_samples == (5 if limits.kind == "mecanum" else 1)
    assert dwa.max_vx_m_s <= limits.wheel_speed_m_s and dwa.max_wz_rad_s <= limits.max_wz_rad_s
    assert dwa.theta_power > 0
    reach = dwa.sim_time_s * math.hypot(dwa.max_vx_m_s, dwa.max_vy_m_s) + limits.footprint_radius_m
    assert reach <= config.local_costmap_size_m / 2
    assert config.inflation.inscribed_radius_m == limits.footprint_radius_m
    assert config.obstacle_range_m <= config.raytrace_range_m
    assert config.replan_period_s == 1.0


def edited(tmp_path: Path, name: str, old: str, new: str) -> Path:
    text = (PROFILES_DIR / f"{name}.toml").read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("name", "old", "new", "message"),
    [
        (
            "turtlebot_waffle",
            "sim_time_s = 1.7",
            "sim_time_s = 1.7\nsim_tme_s = 2.0",
            r"profile turtlebot_waffle.toml: planner.sim_tme_s is not a known key; use only",
        ),
        (
            "turtlebot_waffle",
            "vx_samples = 20",
            "vx_samples = 20\nvy_samples = 5",
            r"planner.vy_samples is set for a differential robot; remove vy_samples",
        ),
        (
            "turtlebot_waffle",
            "max_vx_m_s = 0.2",
            "max_vx_m_s = 0.5",
            r"planner.max_vx_m_s = 0.5 is out of range; use a value in \[0.01, 0.210801\] m/s",
        ),
        (
            "donkey",
            "theta_power = 0.5",
            'theta_power = "high"',
            r"planner.theta_power = 'high' is not a finite number",
        ),
        (
            "donkey",
            "replan_period_s = 1.0",
            "replan_period_s = -1.0",
            r"planner.replan_period_s = -1 is out of range; use a value in \[0, 60\] s",
        ),
        (
            "donkey",
            "local_costmap_size_m = 4.0",
            "local_costmap_size_m = 2.0",
            r"profile donkey.toml: \[planner\] trajectories of 1.7 s reach 1.39 m \(with the footprint\), "
            r"beyond the local costmap's half size 1.00 m; use a shorter sim_time_s",
        ),
        (
            "donkey",
            "max_recoveries = 3\n",
            "",
            r"planner.max_recoveries is missing; add `max_recoveries = \.\.\.`",
        ),
    ],
)
def test_bad_planner_tables_are_refused_clearly(
    tmp_path: Path, name: str, old: str, new: str, message: str
) -> None:
    """GIVEN a profile whose [planner] table has an unknown key, a sideways setting on a differential robot,
    a speed above the wheels' limit, a non-number, a local costmap too small for the trajectories or a
    missing key WHEN the planner reads it THEN PnavError names the file, the key and the fix."""
    with pytest.raises(PnavError, match=message):
        PlannerConfig.from_profile(load_profile(edited(tmp_path, name, old, new)))


def test_profile_errors_are_profile_errors() -> None:
    """GIVEN no [planner] table WHEN read THEN the error is the profile's own type, naming the table."""
    profile = load_profile("donkey")
    stripped = type(profile)(
        profile.path, {key: value for key, value in profile.raw.items() if key != "planner"}
    )
    with pytest.raises(ProfileError, match=r"\[planner\] is missing"):
        PlannerConfig.from_profile(stripped)


def test_planner_imports_neither_the_simulator_nor_scipy() -> None:
    """GIVEN a fresh interpreter WHEN the host's planner is imported and run once THEN neither pnav_sim nor
    scipy is loaded: the robot installs the host alone, and SciPy is not among its dependencies."""
    code = (
        "import sys, numpy as np\n"
        "from pnav.agent.planner import PlannerConfig, PowerAwarePlanner, OccupancyMap\n"
        "from pnav.profile import load_profile\n"
        "from pnav.geometry import Pose2D, Twist\n"
        "grid = OccupancyMap.from_int8(np.zeros(400, np.int8), 20, 20, 0.1, 0.0, 0.0)\n"
        "planner = PowerAwarePlanner(PlannerConfig.from_profile(load_profile('turtlebot_waffle')), grid)\n"
        "planner.set_goal(0.0, Pose2D(1.5, 1.5))\n"
        "planner.step(0.0, Pose2D(0.5, 0.5), Twist(), None)\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pnav_sim', 'pnav_hil', 'scipy')))\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert result.stdout.strip() == "[]"
