"""The harness's cycle profiler (`profile on|off|dump FILE`, docs/hil.md) on the product firmware: what
the firmware benchmark's CPU figures (tests/bench/bench_firmware.py) stand on."""

from __future__ import annotations

from pathlib import Path

import pytest

from pnav_hil.board import HarnessError, VirtualBoard

F_CPU_HZ = 16_000_000
ADC_CEILING_PER_S = 9615  # prescaler 128: 13 ADC clocks of 8 us


def test_the_profile_accounts_for_every_cycle_and_counts_interrupt_entries(
    run_board, firmware_elf: Path
) -> None:
    """GIVEN the idle firmware (sampling, no stream) WHEN the profiler runs from power-on for 110 ms THEN the
    cycles by address add up to exactly the cycles that passed, the ADC interrupt's first instruction ran
    once per conversion started (the last one may still be converting), and Board::poll() was entered."""
    import pdms_board_run as runner  # loaded by conftest.py

    run = run_board(110, None, profile_from_ms=0)
    total_cycles = sum(cycles for _, cycles in run.profile.values())
    assert total_cycles == run.cycles
    assert abs(run.cycles - 110e-3 * F_CPU_HZ) <= 100  # the last instruction may overshoot the end
    adc_entries = run.profile[runner.symbol_address(firmware_elf, "__vector_29")][0]
    assert run.adc_conversions - 1 <= adc_entries <= run.adc_conversions
    assert 0.8 * ADC_CEILING_PER_S * 0.1 <= adc_entries <= ADC_CEILING_PER_S * 0.11
    by_function = runner.cycles_by_function(firmware_elf, run.profile)
    assert sum(by_function.values()) == total_cycles
    assert run.profile[runner.symbol_address(firmware_elf, "pdms::Board::poll()")][0] > 100


def test_profile_commands_refuse_bad_use_with_the_fix(firmware_elf: Path, tmp_path: Path) -> None:
    """GIVEN a running board WHEN the profile is dumped before `profile on`, or an unknown subcommand or an
    unwritable file is given THEN the harness answers err with what to do; WHEN profiled for 1 ms, then
    switched on again for 0.5 ms THEN each dump holds the cycles of its own span; after `off` a dump fails
    again."""
    with VirtualBoard(firmware_elf, tmp_path / "pdms0") as board:
        with pytest.raises(HarnessError, match="send `profile on` first"):
            board.command(f"profile dump {tmp_path / 'p.txt'}")
        with pytest.raises(HarnessError, match=r"usage: profile on\|off\|dump FILE"):
            board.command("profile start")
        assert board.command("profile on")["profile"] == "1"
        board.advance_us(1000)
        with pytest.raises(HarnessError, match="cannot write"):
            board.command(f"profile dump {tmp_path / 'missing' / 'p.txt'}")
        fields = board.command(f"profile dump {tmp_path / 'p.txt'}")
        assert 0 <= int(fields["cycles"]) - 1000e-6 * F_CPU_HZ <= 100 and int(fields["addresses"]) > 10
        assert len((tmp_path / "p.txt").read_text().splitlines()) == int(fields["addresses"])
        board.command("profile on")  # again: a fresh profile
        board.advance_us(500)
        fields = board.command(f"profile dump {tmp_path / 'p.txt'}")
        assert abs(int(fields["cycles"]) - 500e-6 * F_CPU_HZ) <= 100
        assert board.command("profile off")["profile"] == "0"
        with pytest.raises(HarnessError, match="send `profile on` first"):
            board.command(f"profile dump {tmp_path / 'p.txt'}")
