"""The INA3221 hwmon reader on a sysfs-like tree (the real file layout and formats of the ina3221
driver, created in tmp_path) and the power source registry."""

from __future__ import annotations

from pathlib import Path

import pytest

from pnav.errors import PnavError
from pnav.jetson.hwmon import Ina3221Source, find_ina3221_channels
from pnav.jetson.sources import create_source, registered_sources


def hwmon_device(root: Path, name: str, driver: str, channels: dict[int, tuple[str, int, int]]) -> Path:
    device = root / name
    device.mkdir(parents=True)
    (device / "name").write_text(driver + "\n")
    for n, (label, voltage_mv, current_ma) in channels.items():
        (device / f"in{n}_label").write_text(label + "\n")
        (device / f"in{n}_input").write_text(f"{voltage_mv}\n")
        (device / f"curr{n}_input").write_text(f"{current_ma}\n")
    return device


def test_orin_style_tree(tmp_path: Path) -> None:
    """GIVEN an Orin-like hwmon tree (one INA3221 with three labelled rails, plus another sensor)
    WHEN read THEN power per rail is bus mV times mA / 1000, and non-INA3221 devices are ignored."""
    hwmon_device(tmp_path, "hwmon0", "cpu_thermal", {})
    hwmon_device(
        tmp_path,
        "hwmon1",
        "ina3221",
        {1: ("VDD_IN", 5072, 1210), 2: ("VDD_CPU_GPU_CV", 5064, 280), 3: ("VDD_SOC", 5064, 300)},
    )
    source = Ina3221Source(tmp_path)
    power = source.read()
    assert power is not None and power.source == "ina3221"
    assert power.rails_mw == pytest.approx(
        {"VDD_IN": 5072 * 1210 / 1000, "VDD_CPU_GPU_CV": 5064 * 280 / 1000, "VDD_SOC": 5064 * 300 / 1000}
    )
    assert power.voltage_mv["VDD_IN"] == 5072 and power.current_ma["VDD_SOC"] == 300


def test_disabled_channel_and_duplicate_labels(tmp_path: Path) -> None:
    """GIVEN two monitors (AGX Orin has two) with a repeated label and a channel without a label
    WHEN scanned THEN the unlabelled channel is skipped and the repeated label gets its device name."""
    hwmon_device(tmp_path, "hwmon2", "ina3221", {1: ("VDD_GPU_SOC", 19000, 500), 2: ("NC", 0, 0)})
    (tmp_path / "hwmon2" / "in2_label").unlink()
    hwmon_device(tmp_path, "hwmon3", "ina3221", {1: ("VDD_GPU_SOC", 19000, 100)})
    rails = [channel.rail for channel in find_ina3221_channels(tmp_path)]
    assert rails == ["VDD_GPU_SOC", "VDD_GPU_SOC@hwmon3"]


def test_unreadable_value_is_counted_not_invented(tmp_path: Path) -> None:
    """GIVEN a channel whose current file holds garbage WHEN read THEN that rail is absent and counted."""
    device = hwmon_device(
        tmp_path, "hwmon1", "ina3221", {1: ("VDD_IN", 5000, 1000), 2: ("VDD_SOC", 5000, 200)}
    )
    (device / "curr2_input").write_text("garbage\n")
    source = Ina3221Source(tmp_path)
    power = source.read()
    assert power is not None and list(power.rails_mw) == ["VDD_IN"] and source.read_errors == 1


def test_no_monitor_is_a_clear_error(tmp_path: Path) -> None:
    """GIVEN no INA3221 under the root WHEN the source is made THEN a PnavError says what to check."""
    with pytest.raises(PnavError, match="no INA3221 hwmon channel"):
        Ina3221Source(tmp_path)


def test_registry_builds_sources_by_name(tmp_path: Path) -> None:
    """GIVEN the registry WHEN asked by name THEN it builds the source; an unknown name lists the others."""
    assert {"tegrastats", "ina3221"} <= set(registered_sources())
    hwmon_device(tmp_path, "hwmon1", "ina3221", {1: ("VDD_IN", 5000, 1000)})
    source = create_source("ina3221", root=tmp_path)
    assert source.read() is not None
    with pytest.raises(PnavError, match="use one of ina3221, tegrastats"):
        create_source("nvml")
