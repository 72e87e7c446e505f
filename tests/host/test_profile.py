"""GIVEN the shipped profiles WHEN loaded THEN they parse; GIVEN bad values THEN errors name the key."""

from __future__ import annotations

from pathlib import Path

import pytest

from pnav.profile import ProfileError, load_profile, shipped_profiles


def test_shipped_profiles_load() -> None:
    names = shipped_profiles()
    assert {"donkey", "turtlebot_waffle"} <= set(names)
    for name in names:
        assert load_profile(name).name == name


def test_out_of_range_value_names_key_and_range(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('[robot]\nname = "bad"\n[kinematics]\nwheel_radius_m = -1.0\n')
    section = load_profile(path).section("kinematics")
    with pytest.raises(ProfileError) as caught:
        section.get_float("wheel_radius_m", minimum=0.001, maximum=1.0, unit="m")
    message = str(caught.value)
    assert "kinematics.wheel_radius_m" in message and "[0.001, 1] m" in message


def test_unknown_profile_lists_the_shipped_ones() -> None:
    with pytest.raises(ProfileError, match="donkey"):
        load_profile("no_such_robot")


def test_invalid_toml_is_one_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("[robot\n")
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_profile(path)
