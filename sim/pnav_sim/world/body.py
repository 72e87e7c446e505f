"""The robot body from the profile's [body] and [kinematics] tables, and its wheel-slip model.

Slip: each step the body moves by the wheels' twist times (1 - s), with s drawn per step from
N(slip_mean, slip_std) for translation and N(yaw_slip_mean, yaw_slip_std) for rotation, clipped to [0, 0.9].
Wheel odometry integrates the wheels' twist without slip, so on open floor it over-reports distance by
1 / (1 - slip_mean) on average: that is the odometry drift model the tests check.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnav.profile import Profile
from pnav_sim.world.kinematics import Twist, WheelKinematics, kinematics_from_profile

SLIP_MAX = 0.9


@dataclass(frozen=True)
class SlipModel:
    slip_mean: float = 0.0
    slip_std: float = 0.0
    yaw_slip_mean: float = 0.0
    yaw_slip_std: float = 0.0

    def apply(self, twist: Twist, rng: np.random.Generator) -> Twist:
        linear = self._draw(self.slip_mean, self.slip_std, rng)
        angular = self._draw(self.yaw_slip_mean, self.yaw_slip_std, rng)
        return Twist(
            twist.linear_x_m_s * (1.0 - linear),
            twist.linear_y_m_s * (1.0 - linear),
            twist.angular_z_rad_s * (1.0 - angular),
        )

    @staticmethod
    def _draw(mean: float, std: float, rng: np.random.Generator) -> float:
        value = mean + (float(rng.normal(0.0, std)) if std > 0 else 0.0)
        return min(max(value, 0.0), SLIP_MAX)


@dataclass(frozen=True)
class BodySpec:
    mass_kg: float
    length_m: float
    width_m: float
    yaw_inertia_kg_m2: float
    kinematics: WheelKinematics
    slip: SlipModel

    @property
    def radius_m(self) -> float:
        """Half the diagonal: the circle the body fits in."""
        return float(np.hypot(self.length_m, self.width_m) / 2.0)


def body_from_profile(profile: Profile) -> BodySpec:
    section = profile.section("body")
    section.reject_unknown(
        (
            "mass_kg",
            "length_m",
            "width_m",
            "yaw_inertia_kg_m2",
            "slip_mean",
            "slip_std",
            "yaw_slip_mean",
            "yaw_slip_std",
        )
    )
    slip = SlipModel(
        slip_mean=section.get_float("slip_mean", 0.0, minimum=0.0, maximum=0.5),
        slip_std=section.get_float("slip_std", 0.0, minimum=0.0, maximum=0.5),
        yaw_slip_mean=section.get_float("yaw_slip_mean", 0.0, minimum=0.0, maximum=0.5),
        yaw_slip_std=section.get_float("yaw_slip_std", 0.0, minimum=0.0, maximum=0.5),
    )
    return BodySpec(
        mass_kg=section.get_float("mass_kg", minimum=0.1, maximum=2000.0, unit="kg"),
        length_m=section.get_float("length_m", minimum=0.05, maximum=5.0, unit="m"),
        width_m=section.get_float("width_m", minimum=0.05, maximum=5.0, unit="m"),
        yaw_inertia_kg_m2=section.get_float("yaw_inertia_kg_m2", minimum=1e-4, unit="kg m^2"),
        kinematics=kinematics_from_profile(profile),
        slip=slip,
    )
