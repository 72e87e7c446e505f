"""tegrastats lines from the virtual Jetson: the real Xavier format, and parsed back by the host's parser."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import pytest

from pnav.cli import main as pnav_main
from pnav.jetson.tegrastats import parse_line
from pnav_sim.jetson import RAILS, TaskSet, VirtualJetson

REAL_LINES = Path(__file__).resolve().parent.parent / "data" / "tegrastats" / "xavier_nano.txt"
STAMP = datetime(2026, 12, 13, 18, 30, 5)


def _real_xavier_line(marker: str) -> str:
    """The sample line following the '# model:' comment that contains marker."""
    lines = REAL_LINES.read_text(encoding="utf-8").splitlines()
    for index, line in enumerate(lines):
        if line.startswith("# model:") and marker in line:
            return next(item for item in lines[index + 1 :] if item and not item.startswith("#"))
    raise AssertionError(f"no real line for {marker!r} in {REAL_LINES}")


def _shape(line: str) -> str:
    """The line with every number replaced by N: what is left is the format."""
    return re.sub(r"-?\d+(?:\.\d+)?", "N", line)


@pytest.fixture
def jetson() -> Iterator[VirtualJetson]:
    with VirtualJetson(seed=11) as device:
        device.set_frequencies(2035.2, 1032.75)
        for _ in range(4):
            device.step(0.5, TaskSet(detector_rate_hz=4.0))
        yield device


def test_jetpack5_line_has_the_real_xavier_format(jetson: VirtualJetson) -> None:
    """GIVEN a real JetPack 5 AGX Xavier line (moskitoo/tegrastats_parser_fork, GPU loaded)
    WHEN the virtual Jetson prints a JetPack 5 line
    THEN both lines have the same format token for token once the numbers are blanked out."""
    real = _real_xavier_line("AGX Xavier (32GB, JetPack 5.x, GPU loaded)")
    generated = jetson.tegrastats_line(STAMP)
    assert _shape(generated) == _shape(real)
    assert generated.startswith("12-13-2026 18:30:05 RAM ")
    assert "GR3D_FREQ " in generated and "%@[1032]" in generated
    assert "CPU [" in generated and "%@2035," in generated


def test_jetpack4_line_has_the_real_xavier_format(jetson: VirtualJetson) -> None:
    """GIVEN a real JetPack 4 AGX Xavier line (dangraf/tegrastatsjson; run without root, so no clocks
    after EMC_FREQ and GR3D_FREQ) and the paper's line (with clocks: GR3D_FREQ 45%@318)
    WHEN the virtual Jetson prints a JetPack 4 line
    THEN its format matches the real one once the two clocks are dropped, with unitless cur/avg powers."""
    real = _real_xavier_line("AGX Xavier (16GB, JetPack 4.x")
    generated = jetson.tegrastats_line(STAMP, style="jetpack4")
    without_clocks = re.sub(r"(EMC_FREQ|GR3D_FREQ) (\d+)%@\d+", r"\1 \2%", generated)
    assert _shape(without_clocks) == _shape(real)
    assert re.search(r"GR3D_FREQ \d+%@1032 ", generated)
    assert re.search(r" GPU \d+/\d+ CPU \d+/\d+ SOC \d+/\d+ CV 0/0 VDDRQ \d+/\d+ SYS5V \d+/\d+$", generated)


@pytest.mark.parametrize("style", ["jetpack5", "jetpack4"])
def test_host_parser_reads_back_the_rails_clocks_and_loads(jetson: VirtualJetson, style: str) -> None:
    """GIVEN a generated line in each style
    WHEN the host's tegrastats parser (pnav.jetson.tegrastats) reads it
    THEN it gives back every rail's current and average power within rounding (0.5 mW), the clocks of all
    eight cores and of the GPU, and the loads."""
    sample = parse_line(jetson.tegrastats_line(STAMP, style=style))
    current = jetson.rail_power_mw()
    average = jetson.average_rail_power_mw()
    assert set(sample.rails) == set(RAILS)
    for rail in RAILS:
        assert sample.rails[rail].current_mw == pytest.approx(current[rail], abs=0.5)
        assert sample.rails[rail].average_mw == pytest.approx(average[rail], abs=0.5)
    assert [core.freq_mhz for core in sample.cpu_cores] == [2035.0] * 8
    assert [core.load_pct for core in sample.cpu_cores] == [round(100 * jetson.load.core_utilisation)] * 8
    assert sample.gpu is not None
    assert sample.gpu.freqs_mhz == (1032.0,)
    assert sample.gpu.load_pct == round(100 * jetson.load.gpu_utilisation)
    assert sample.timestamp == ("12-13-2026 18:30:05" if style == "jetpack5" else None)


def test_average_after_the_slash_is_the_time_weighted_mean() -> None:
    """GIVEN 1 s at the top clocks and then 3 s with the GPU held at 420.75 MHz
    WHEN the line is printed
    THEN the figure after each slash is the energy-weighted average since boot, not the current value."""
    with VirtualJetson(seed=2) as device:
        device.set_frequencies(2265.6, 1377.0)
        device.step(1.0)
        fast_gpu_mw = device.rail_power_mw()["GPU"]
        device.set_frequencies(2265.6, 420.75)
        for _ in range(3):
            device.step(1.0)
        slow_gpu_mw = device.rail_power_mw()["GPU"]
        sample = parse_line(device.tegrastats_line())
    assert sample.rails["GPU"].current_mw == pytest.approx(slow_gpu_mw, abs=0.5)
    assert sample.rails["GPU"].average_mw == pytest.approx((fast_gpu_mw + 3 * slow_gpu_mw) / 4, abs=0.5)


def test_pnav_tegrastats_command_parses_a_virtual_log(
    jetson: VirtualJetson, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """GIVEN a log of 20 lines from the virtual Jetson while the GPU cap moves down
    WHEN `pnav tegrastats LOG --json` reads it
    THEN all 20 parse, none is skipped, and the GPU rail of each JSON line is the one the model produced."""
    expected_gpu_mw: list[int] = []
    lines: list[str] = []
    for index in range(20):
        jetson.set_frequencies(2035.2, (1377.0, 1032.75, 624.75, 420.75)[index // 5])
        jetson.step(0.5)
        lines.append(jetson.tegrastats_line(STAMP))
        expected_gpu_mw.append(round(jetson.rail_power_mw()["GPU"]))
    log = tmp_path / "virtual.log"
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert pnav_main(["tegrastats", str(log), "--json"]) == 0
    output = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert output[-1]["summary"]["lines_parsed"] == 20
    assert output[-1]["summary"]["lines_skipped"] == 0
    assert [row["rails"]["GPU"]["current_mw"] for row in output[:-1]] == expected_gpu_mw
    assert expected_gpu_mw[0] > 3 * expected_gpu_mw[-1]


def test_unknown_style_is_refused(jetson: VirtualJetson) -> None:
    """GIVEN the virtual Jetson
    WHEN a line in an unknown style is asked for
    THEN a ValueError names the styles there are."""
    with pytest.raises(ValueError, match="use one of jetpack5, jetpack4"):
        jetson.tegrastats_line(style="jetpack9")
