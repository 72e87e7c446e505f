"""Sensor models against their datasheet transfer functions (ACS712, INA169, voltage divider)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pnav.profile import load_profile
from pnav_sim.sensors import Acs712, Ina169, VoltageDivider, acs712, sample_mv, sensor_from_channel


def test_acs712_05b_transfer_function() -> None:
    """GIVEN an ideal ACS712-05B on a 5 V supply
    WHEN it carries 0 A, +1 A and -2 A
    THEN it outputs VCC/2, VCC/2 + 185 mV and VCC/2 - 370 mV."""
    sensor = acs712("05b")
    assert sensor.output_mv(0.0) == pytest.approx(2500.0)
    assert sensor.output_mv(1.0) == pytest.approx(2685.0)
    assert sensor.output_mv(-2.0) == pytest.approx(2130.0)
    assert sensor.full_scale() == pytest.approx(2500.0 / 185.0)


def test_acs712_is_ratiometric() -> None:
    """GIVEN ACS712s on 4.8 V and 5.2 V supplies
    WHEN they carry no current, then 2 A
    THEN each outputs half its own supply, its sensitivity scales with the supply too (185 mV/A at 5 V
    is 177.6 mV/A at 4.8 V), and the fraction of VCC an ADC on the same supply sees does not change."""
    low, high = acs712("05b", vcc_mv=4800.0), acs712("20a", vcc_mv=5200.0)
    assert low.output_mv(0.0) == pytest.approx(2400.0)
    assert high.output_mv(0.0) == pytest.approx(2600.0)
    assert low.output_mv(2.0) - low.output_mv(0.0) == pytest.approx(2 * 177.6)
    assert low.output_mv(2.0) / 4800.0 == pytest.approx(acs712("05b").output_mv(2.0) / 5000.0)
    assert low.value_from_mv(low.output_mv(-1.5)) == pytest.approx(-1.5)


@pytest.mark.parametrize(
    ("variant", "mv_per_a", "noise_pp_mv"), [("05b", 185.0, 21.0), ("20a", 100.0, 11.0), ("30a", 66.0, 7.0)]
)
def test_acs712_variants(variant: str, mv_per_a: float, noise_pp_mv: float) -> None:
    """GIVEN each ACS712 variant
    WHEN it carries 1 A
    THEN the step from zero is its datasheet sensitivity and its noise is the datasheet p-p / 6."""
    sensor = acs712(variant)
    assert sensor.output_mv(1.0) - sensor.output_mv(0.0) == pytest.approx(mv_per_a)
    assert sensor.noise_rms_mv == pytest.approx(noise_pp_mv / 6.0)


def test_unknown_acs712_variant_is_refused() -> None:
    """GIVEN a variant name that does not exist
    WHEN a model is asked for
    THEN the error names the allowed variants."""
    with pytest.raises(ValueError, match="05b"):
        acs712("10a")


def test_ina169_is_unipolar_one_volt_per_amp() -> None:
    """GIVEN an INA169 board with R_S = 0.1 ohm, R_L = 10 kohm
    WHEN it carries 2.5 A, then -1 A
    THEN it outputs 2500 mV (1 V/A), then 0 mV (it cannot go negative)."""
    sensor = Ina169(r_shunt_ohm=0.1, r_load_ohm=10_000.0)
    assert sensor.output_mv(2.5) == pytest.approx(2500.0)
    assert sensor.output_mv(-1.0) == 0.0
    assert Ina169(r_shunt_ohm=0.01, r_load_ohm=20_000.0).output_mv(10.0) == pytest.approx(2000.0)


def test_outputs_saturate_at_the_supply_rails() -> None:
    """GIVEN currents and voltages beyond each sensor's range
    WHEN converted
    THEN the pin voltage stays within 0..VCC (the sensor saturates)."""
    assert Ina169().output_mv(7.0) == 5000.0
    assert acs712("05b").output_mv(20.0) == 5000.0
    assert acs712("05b").output_mv(-20.0) == 0.0
    assert VoltageDivider(ratio=4.0).output_mv(30.0) == 5000.0


def test_voltage_divider() -> None:
    """GIVEN a divider of ratio 11 on the 24 V motor bus
    WHEN the bus is at 24 V
    THEN the pin sees 24/11 V, and the inverse reads 24 V back."""
    divider = VoltageDivider(ratio=11.0)
    assert divider.output_mv(24.0) == pytest.approx(2181.818, abs=1e-3)
    assert divider.value_from_mv(divider.output_mv(24.0)) == pytest.approx(24.0)


@given(st.floats(min_value=-13.0, max_value=13.0))
def test_acs712_inverse_round_trips(current_a: float) -> None:
    """GIVEN any current inside the ACS712-05B range
    WHEN converted to mV and back with the datasheet inverse
    THEN the current is recovered."""
    sensor = acs712("05b")
    assert sensor.value_from_mv(sensor.ideal_mv(current_a)) == pytest.approx(current_a, abs=1e-9)


def test_instance_errors_stay_in_the_datasheet_band() -> None:
    """GIVEN 200 sensor instances drawn with a seeded generator
    WHEN each converts its reference input
    THEN every gain error is within the band (1.5 % ACS712, 2 % INA169, 1 % divider), the draws are not all
    equal, and the same seed draws the same instances."""
    rng = np.random.default_rng(3)
    acs = [acs712("05b").with_errors(rng) for _ in range(200)]
    ina = [Ina169().with_errors(rng) for _ in range(200)]
    div = [VoltageDivider(ratio=6.0).with_errors(rng) for _ in range(200)]
    assert all(abs(a.gain_error) <= 0.015 for a in acs)
    assert all(abs(i.gain_error) <= 0.02 for i in ina)
    assert all(abs(d.gain_error) <= 0.01 for d in div)
    assert len({a.gain_error for a in acs}) == 200
    again = acs712("05b").with_errors(np.random.default_rng(3))
    assert again == acs[0]
    slope = (acs[0].output_mv(2.0) - acs[0].output_mv(0.0)) / 2.0
    assert slope == pytest.approx(185.0 * (1.0 + acs[0].gain_error))


def test_noise_has_the_modelled_spread_and_is_seeded() -> None:
    """GIVEN an ACS712-05B at 1 A
    WHEN 20,000 samples are drawn twice with the same seed
    THEN they are identical, their mean is the noise-free output and their rms spread is 21/6 mV."""
    sensor = acs712("05b")
    first = sample_mv(sensor, 1.0, np.random.default_rng(11), 20_000)
    second = sample_mv(sensor, 1.0, np.random.default_rng(11), 20_000)
    assert np.array_equal(first, second)
    assert float(first.mean()) == pytest.approx(2685.0, abs=0.2)
    assert float(first.std()) == pytest.approx(3.5, rel=0.05)
    assert sample_mv(Ina169(), -5.0, np.random.default_rng(1), 1000).min() >= 0.0  # clamped at the rail
    with pytest.raises(ValueError, match="count"):
        sample_mv(sensor, 0.0, np.random.default_rng(1), -1)


def test_models_from_the_shipped_profile() -> None:
    """GIVEN the donkey profile's channel table
    WHEN a model is built for each channel
    THEN A0 is the INA169 (1 V/A), A1..A3 ACS712-05B and A4..A7 dividers with the profile's ratios."""
    channels = {
        c.get_int("index"): sensor_from_channel(c.data) for c in load_profile("donkey").tables("channels")
    }
    assert isinstance(channels[0], Ina169) and channels[0].output_mv(1.0) == pytest.approx(1000.0)
    assert all(isinstance(channels[i], Acs712) for i in (1, 2, 3))
    dividers = [channels[i] for i in (4, 5, 6, 7)]
    assert [d.ratio if isinstance(d, VoltageDivider) else None for d in dividers] == [11.0, 4.0, 6.0, 2.0]


def test_bad_channel_entries_are_refused() -> None:
    """GIVEN channel entries with an unknown sensor or a divider ratio below 1
    WHEN models are built
    THEN each error names the problem and the allowed values."""
    with pytest.raises(ValueError, match="ina169"):
        sensor_from_channel({"sensor": "hall_thing"})
    with pytest.raises(ValueError, match=">= 1"):
        sensor_from_channel({"sensor": "divider", "divider_ratio": 0.5})
