"""PDMS firmware figures, measured cycle-accurately in simulated time on simavr's ATmega2560 (16 MHz)
running the real build/firmware/pdms.elf: ADC conversions per second, telemetry frames and bytes per
second at 1 Mbaud and 500 kbaud, CPU load above the idle loop, worst loop time, step latency, and the
simulator's own speed. simavr 1.6 times a UART byte as 11 bits (real hardware: 10), so its serial-bound
figures are about 10 % below the hardware's.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[2]
F_CPU_HZ = 16_000_000
FULL_RESOLUTION_CEILING = 9615  # conversions/s at prescaler 128 (13 ADC clocks of 8 us)


def _runner() -> ModuleType:
    path = REPO_ROOT / "tests" / "firmware" / "simavr_runner.py"
    spec = importlib.util.spec_from_file_location("pdms_simavr_runner", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _poll_address(elf: Path) -> int:
    symbols = subprocess.run(["avr-nm", "-C", str(elf)], capture_output=True, text=True, check=True).stdout
    for line in symbols.splitlines():
        if "Board::poll()" in line:
            return int(line.split()[0], 16)
    raise RuntimeError(f"no Board::poll symbol in {elf}")


def _build_500k(out: Path) -> Path:
    subprocess.run(
        ["make", "--no-print-directory", "firmware", f"BUILD={out}", "PDMS_BAUD=500000"],
        cwd=REPO_ROOT,
        check=True,
        capture_output=True,
        timeout=600,
    )
    return out / "firmware" / "pdms.elf"


def run() -> list[dict[str, Any]]:
    sim = _runner()
    from pnav.protocol import (
        DEFINITION_HASH,
        PROTOCOL_VERSION,
        ConfigureStream,
        Heartbeat,
        Hello,
        Status,
        Telemetry,
    )

    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        simavr = sim.compile_runner(Path(tmp))
        elf = sim.FIRMWARE_ELF
        poll = _poll_address(elf)

        def stream(rate_hz: int, averaging: int, mask: int, run_ms: int) -> Any:
            script = sim.HostScript()
            script.at(
                5, Hello(request_id=1, protocol_version=PROTOCOL_VERSION, definition_hash=DEFINITION_HASH)
            )
            # after the handshake's 18 frames have left (~10 ms at 500 kbaud): the board is busy until then
            script.at(
                40,
                ConfigureStream(
                    request_id=2, rate_hz=rate_hz, averaging_samples=averaging, channel_mask=mask
                ),
            )
            for ms in range(100, run_ms, 100):
                script.at(ms, Heartbeat(host_uptime_ms=ms))
            return script

        def telemetry_rate(run: Any, after_us: int = 200_000) -> tuple[float, float]:
            frames = [t for t in run.timed(Telemetry) if t.end_us > after_us]
            seconds = (frames[-1].end_us - frames[0].end_us) / 1e6
            return (len(frames) - 1) / seconds, seconds

        # Idle: no stream; the loop only samples. Its iteration rate is the baseline for CPU load.
        wall_start = time.monotonic()
        idle = simavr.run(2000, None, watch_address=poll)
        wall_s = time.monotonic() - wall_start
        idle_s = idle.cycles / F_CPU_HZ
        conversions_per_s = idle.adc_conversions / idle_s
        idle_cycles_per_poll = idle.cycles / max(idle.watch_hits, 1)
        results += [
            {
                "name": "ADC conversions, all channels",
                "value": conversions_per_s,
                "unit": "conv/s",
                "target": ">= 8000",
                "note": f"{conversions_per_s / FULL_RESOLUTION_CEILING:.1%} of the 9,615/s ceiling",
            },
            {
                "name": "ADC conversions per channel (8 channels)",
                "value": conversions_per_s / 8,
                "unit": "conv/s",
                "target": ">= 1000",
            },
            {
                "name": "simavr speed",
                "value": idle.cycles / wall_s / 1e6,
                "unit": "sim MHz",
                "note": f"{idle_s / wall_s:.1f}x real time",
            },
        ]

        cases = [
            ("1 Mbaud, 8 ch, 1000 Hz, avg 1", elf, 1000, 1, 0xFF),
            ("1 Mbaud, 4 ch, 1000 Hz, avg 1", elf, 1000, 1, 0x0F),
            ("1 Mbaud, 8 ch, 250 Hz, avg 4", elf, 250, 4, 0xFF),
            ("1 Mbaud, 8 ch, 100 Hz, avg 8", elf, 100, 8, 0xFF),
        ]
        elf_500k = _build_500k(Path(tmp) / "build-500k")
        cases += [
            ("500 kbaud, 8 ch, 1000 Hz asked", elf_500k, 1000, 1, 0xFF),
            ("500 kbaud, 4 ch, 1000 Hz, avg 1", elf_500k, 1000, 1, 0x0F),
        ]
        for label, image, rate, averaging, mask in cases:
            run = simavr.run(
                2100, stream(rate, averaging, mask, 2100), elf=image, watch_address=_poll_address(image)
            )
            frames_per_s, _ = telemetry_rate(run)
            frame_bytes = 13 + 6 * bin(mask).count("1") + 7
            load = 1 - run.watch_hits * idle_cycles_per_poll / run.cycles
            status = run.messages(Status)[-1]
            results += [
                {
                    "name": f"telemetry frames/s ({label})",
                    "value": frames_per_s,
                    "unit": "frames/s",
                    "target": f"{rate}",
                    "note": f"{frames_per_s * frame_bytes / 1000:.1f} kB/s of frames",
                },
                {"name": f"CPU load above idle ({label})", "value": 100 * load, "unit": "%"},
                {
                    "name": f"worst loop time ({label})",
                    "value": status.loop_time_max_us,
                    "unit": "us",
                    "note": f"tx_dropped {status.tx_dropped}, adc_overruns {status.adc_overruns}",
                },
            ]

        # Where the cycles go at the heaviest load (8 channels at 1 kHz, 1 Mbaud): cycles spent per program
        # address over one second of streaming, summed by function.
        profile_from_ms, profile_ms = 200, 1200
        profiled = simavr.run(
            profile_ms, stream(1000, 1, 0xFF, profile_ms), elf=elf, profile_from_ms=profile_from_ms
        )
        by_function = sim.cycles_by_function(elf, profiled.profile_cycles)
        profiled_cycles = sum(by_function.values())
        profiled_s = profiled_cycles / F_CPU_HZ
        after_us = profile_from_ms * 1000
        frames = sum(1 for t in profiled.timed(Telemetry) if t.end_us > after_us)
        uart_bytes = sum(1 for t in profiled.uart_byte_us if t > after_us)
        conversions = profiled.adc_conversions * profiled_s / (profiled.cycles / F_CPU_HZ)  # a steady rate
        shares = [
            (
                "TELEMETRY encode (codec: fields, CRC-16, COBS)",
                "bool pdms::Board::send<pdms::Telemetry>",
                frames,
                "frame",
            ),
            (
                "TELEMETRY values (windows -> milli-units)",
                "pdms::Board::update_telemetry_values",
                frames,
                "frame",
            ),
            ("UART transmit interrupt", "__vector_26", uart_bytes, "byte sent"),
            ("ADC interrupt", "__vector_29", conversions, "conversion"),
            (
                "sample drain (ring, decimator, trip check; also idle calls)",
                "pdms::Board::drain_samples",
                conversions,
                "conversion",
            ),
            ("frame copy into the transmit ring", "memcpy", frames, "frame"),
        ]
        for label, symbol, count, per in shares:
            cycles = sum(c for name, c in by_function.items() if name.startswith(symbol))
            results.append(
                {
                    "name": f"CPU at 8 ch x 1 kHz: {label}",
                    "value": 100 * cycles / profiled_cycles,
                    "unit": "%",
                    "note": f"{cycles / max(count, 1):.0f} cycles per {per}",
                }
            )

        # Step latency: 0 -> 2 A on the INA169 (2000 mV) at 600 ms, streaming 1 kHz.
        step_ms = 600
        script = stream(1000, 1, 0xFF, 1000)
        run = simavr.run(1000, script, adc_mv={0: 0}, adc_steps=[(step_ms, 0, 2000)])
        seen = [t for t in run.timed(Telemetry) if t.frame.message.mean_milli[0] >= 1900]
        latency_us = seen[0].end_us - step_ms * 1000 if seen else float("nan")
        results.append(
            {
                "name": "step to first telemetry showing it (1 kHz)",
                "value": latency_us,
                "unit": "us",
                "note": "rail current step -> end of the frame on the wire",
            }
        )
    return results


if __name__ == "__main__":
    for row in run():
        print(row)
