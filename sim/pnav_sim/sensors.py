"""Analog front-end models of the PDMS board: simulated amps and volts -> millivolts at an analog pin.

The simulator produces physical quantities; these models turn them into what the ATmega's ADC pin sees,
so the real firmware's scaling, calibration and filtering run on realistic inputs (ARCHITECTURE.md,
"simulate at the lowest boundary").

- ACS712 (Hall effect, bipolar): V_out = VCC/2 + sensitivity * I, zero and sensitivity ratiometric to VCC;
  datasheet total output error +-1.5 % at 25 C; output noise 21 mV p-p (05B) at 2 kHz bandwidth.
- INA169 (high-side shunt monitor, unipolar): V_out = I * R_S * R_L / 1 kOhm; negative currents read 0;
  the paper quotes +-2 %.
- Voltage divider: V_pin = V_bus / ratio, with resistor tolerance.

Every model has an ideal transfer function (`ideal_mv`), an instance error drawn once from its datasheet
error band with a seeded generator (`with_errors`), and gaussian output noise (`noise_rms_mv`), sampled
by `sample_mv`. Outputs are clamped to the 0..VCC pin range (saturation).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol

import numpy as np

VCC_MV = 5000.0
PEAK_TO_PEAK_PER_RMS = 6.0  # a gaussian stays within +-3 sigma 99.7 % of the time


class SensorModel(Protocol):
    @property
    def kind(self) -> str: ...

    @property
    def noise_rms_mv(self) -> float:
        """Gaussian output noise, one sigma, in mV at the pin."""
        ...

    @property
    def vcc_mv(self) -> float:
        """Supply (and ADC reference): the pin saturates at 0 and at this."""
        ...

    def ideal_mv(self, value: float) -> float:
        """The datasheet transfer function, no error, no noise, not clamped."""
        ...

    def output_mv(self, value: float) -> float:
        """The mean pin voltage of this instance (its drawn errors included), clamped to 0..VCC."""
        ...

    def value_from_mv(self, pin_mv: float) -> float:
        """The inverse of ideal_mv: what a datasheet conversion reads back from a pin voltage."""
        ...

    def full_scale(self) -> float:
        """The largest magnitude (A or V) the sensor converts before the pin saturates."""
        ...

    def with_errors(self, rng: np.random.Generator) -> SensorModel:
        """An instance with its errors drawn from the datasheet band."""
        ...


def _clamp_mv(pin_mv: float, vcc_mv: float) -> float:
    return min(max(pin_mv, 0.0), vcc_mv)


@dataclass(frozen=True)
class Acs712:
    """Allegro ACS712: 05B 185 mV/A (+-5 A), 20A 100 mV/A (+-20 A), 30A 66 mV/A (+-30 A) at VCC = 5 V.

    The output is ratiometric: both the zero (VCC/2) and the sensitivity scale with the supply, so an
    ADC referenced to the same supply reads the same codes whatever VCC is."""

    variant: str = "05b"
    sensitivity_mv_per_a: float = 185.0  # at the datasheet's 5 V supply
    noise_pp_mv: float = 21.0
    vcc_mv: float = VCC_MV
    error_band: float = 0.015
    gain_error: float = 0.0
    offset_mv: float = 0.0
    kind: str = "acs712"

    @property
    def noise_rms_mv(self) -> float:
        return self.noise_pp_mv / PEAK_TO_PEAK_PER_RMS

    @property
    def zero_mv(self) -> float:
        return self.vcc_mv / 2.0

    @property
    def sensitivity_at_vcc_mv_per_a(self) -> float:
        return self.sensitivity_mv_per_a * self.vcc_mv / VCC_MV

    def ideal_mv(self, value: float) -> float:
        return self.zero_mv + self.sensitivity_at_vcc_mv_per_a * value

    def output_mv(self, value: float) -> float:
        slope = self.sensitivity_at_vcc_mv_per_a * (1.0 + self.gain_error)
        return _clamp_mv(self.zero_mv + self.offset_mv + slope * value, self.vcc_mv)

    def value_from_mv(self, pin_mv: float) -> float:
        return (pin_mv - self.zero_mv) / self.sensitivity_at_vcc_mv_per_a

    def full_scale(self) -> float:
        return self.zero_mv / self.sensitivity_at_vcc_mv_per_a

    def with_errors(self, rng: np.random.Generator) -> Acs712:
        """Gain error inside the datasheet band; zero off by up to one 10-bit LSB."""
        return replace(
            self,
            gain_error=float(rng.uniform(-self.error_band, self.error_band)),
            offset_mv=float(rng.uniform(-1.0, 1.0) * self.vcc_mv / 1024.0),
        )


ACS712_VARIANTS: dict[str, tuple[float, float]] = {
    # variant: (sensitivity mV/A, noise mV p-p), ACS712 datasheet table "x05B / x20A / x30A"
    "05b": (185.0, 21.0),
    "20a": (100.0, 11.0),
    "30a": (66.0, 7.0),
}


def acs712(variant: str = "05b", vcc_mv: float = VCC_MV) -> Acs712:
    if variant not in ACS712_VARIANTS:
        raise ValueError(f"unknown ACS712 variant {variant!r}; choose one of {sorted(ACS712_VARIANTS)}")
    sensitivity, noise_pp = ACS712_VARIANTS[variant]
    return Acs712(variant=variant, sensitivity_mv_per_a=sensitivity, noise_pp_mv=noise_pp, vcc_mv=vcc_mv)


@dataclass(frozen=True)
class Ina169:
    """TI INA169 shunt monitor: V_out = I_s * R_S * R_L / 1 kOhm (unipolar)."""

    r_shunt_ohm: float = 0.1
    r_load_ohm: float = 10_000.0
    vcc_mv: float = VCC_MV
    error_band: float = 0.02
    noise_rms_mv: float = 0.5
    gain_error: float = 0.0
    offset_mv: float = 0.0
    kind: str = "ina169"

    @property
    def gain_mv_per_a(self) -> float:
        return 1000.0 * self.r_shunt_ohm * self.r_load_ohm / 1000.0

    def ideal_mv(self, value: float) -> float:
        return self.gain_mv_per_a * max(value, 0.0)

    def output_mv(self, value: float) -> float:
        pin_mv = self.offset_mv + self.gain_mv_per_a * (1.0 + self.gain_error) * max(value, 0.0)
        return _clamp_mv(pin_mv, self.vcc_mv)

    def value_from_mv(self, pin_mv: float) -> float:
        return pin_mv / self.gain_mv_per_a

    def full_scale(self) -> float:
        return self.vcc_mv / self.gain_mv_per_a

    def with_errors(self, rng: np.random.Generator) -> Ina169:
        """Gain error inside the band (shunt and R_L tolerance); offset up to +-1 mV (input offset)."""
        return replace(
            self,
            gain_error=float(rng.uniform(-self.error_band, self.error_band)),
            offset_mv=float(rng.uniform(0.0, 1.0)),
        )


@dataclass(frozen=True)
class VoltageDivider:
    """A resistive divider: V_pin = V_bus / ratio (ratio = (R1 + R2) / R2)."""

    ratio: float = 11.0
    vcc_mv: float = VCC_MV
    error_band: float = 0.01
    noise_rms_mv: float = 0.3
    gain_error: float = 0.0
    kind: str = "divider"

    def ideal_mv(self, value: float) -> float:
        return 1000.0 * value / self.ratio

    def output_mv(self, value: float) -> float:
        return _clamp_mv(1000.0 * value * (1.0 + self.gain_error) / self.ratio, self.vcc_mv)

    def value_from_mv(self, pin_mv: float) -> float:
        return pin_mv * self.ratio / 1000.0

    def full_scale(self) -> float:
        return self.vcc_mv * self.ratio / 1000.0

    def with_errors(self, rng: np.random.Generator) -> VoltageDivider:
        return replace(self, gain_error=float(rng.uniform(-self.error_band, self.error_band)))


def sample_mv(model: SensorModel, value: float, rng: np.random.Generator, count: int = 1) -> np.ndarray:
    """count noisy pin voltages (mV) for a steady input, clamped to 0..VCC like the real pin."""
    if count < 0:
        raise ValueError(f"count must be >= 0, not {count}")
    vcc_mv = model.vcc_mv
    noise = rng.normal(0.0, model.noise_rms_mv, count) if model.noise_rms_mv > 0 else np.zeros(count)
    return np.clip(model.output_mv(value) + noise, 0.0, vcc_mv)


def sensor_from_channel(channel: Mapping[str, Any]) -> SensorModel:
    """The model for one profile [[channels]] entry (keys: sensor, r_shunt_ohm, r_load_ohm, divider_ratio)."""
    sensor = str(channel.get("sensor", ""))
    if sensor.startswith("acs712_"):
        return acs712(sensor.removeprefix("acs712_"))
    if sensor == "ina169":
        return Ina169(
            r_shunt_ohm=float(channel.get("r_shunt_ohm", 0.1)),
            r_load_ohm=float(channel.get("r_load_ohm", 10_000.0)),
        )
    if sensor == "divider":
        ratio = float(channel.get("divider_ratio", 0.0))
        if not (math.isfinite(ratio) and ratio >= 1.0):
            raise ValueError(f"divider_ratio must be a number >= 1, not {channel.get('divider_ratio')!r}")
        return VoltageDivider(ratio=ratio)
    raise ValueError(
        f"unknown sensor {sensor!r}; choose acs712_05b, acs712_20a, acs712_30a, ina169 or divider"
    )
