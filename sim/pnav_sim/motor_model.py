"""Electrical model of the robot's brushless DC motors with gearboxes: motion in, amps and watts out.

Model (per wheel, SI units, motor-shaft quantities unless named wheel_*):
  normal load        N = m g / n_wheels
  wheel force        F = N (C_rr + C_scrub s) sign(w) + m_eff a_wheel
                     s = yaw share of the wheel's surface speed, |L wz| / (|vx| + |vy| + |L wz|): spinning on
                     the spot scrubs the mecanum rollers sideways, driving straight only rolls them;
                     m_eff = (1 - s) m / n + s I_z / (n L^2) (linear mass or yaw inertia seen by the wheel)
  shaft torque       tau = F r / (G eta) + b w_m + J_rotor dw_m/dt
  phase current      i = tau / k_t
  electrical power   P = max(0, tau w_m) + R i^2 + P_idle   (the controllers do not regenerate)
  supply current     I_bus = P / V_bus  (the 24 V motor rail the PDMS board measures)

Calibration (Donkey profile: 30 kg, 4 mecanum wheels r = 0.076 m, L = lx + ly = 0.5 m, 40:1 gearbox)
against the pNav paper (../shared/reference/FIGURES.md), checked by tests/can/test_motor_model.py:
- e2e power for spin and straight at 1000/1500/2000 motor RPM (Table tab:power_stats) is whole-robot power
  P_AMR = P_M + P_ES. The paper does not say what P_ES was in those runs; the baseline assumed is
  P_ES = 33.38 W, the cyber subsystem running its software pipeline at the top GPU frequency (1377 MHz,
  Table gpu_power_accuracy), i.e. without DVFS. With the next level down (28.45 W) every P_M would be
  4.9 W higher and the idle draw 1.76 W per controller instead of 0.525 W. Minus the baseline, the spin
  rows give P_M = 18.6/31.4/47.4 W, the straight rows 10.7/20.1/28.4 W. The spin rows fix the scrub
  coefficient and the viscous term (the quadratic part), their zero-speed intercept (35.48 - 33.38 W) the
  four controllers' idle draw, 0.525 W each; the straight rows fix C_rr (0.026, rubber rollers on a hard
  floor).
- "Reducing angular speed from 1.2 to 0.4 rad/s reduces power consumption from 92.1 W to 19.4 W" (section
  "Coordination of C and P Subsystems", before Observation 3) is read as the P subsystem's (motor) power:
  the sentence is the example of "saving ... power for the P subsystem", and as whole-robot power 19.4 W
  would be below the 30 W the paper gives as the robot's lowest total and would leave 2.5 W for motors
  and sensors above the cyber subsystem's minimum 16.91 W. (FIGURES.md glosses it as "robot power while
  spinning"; the paper's own words decide.) 19.4 W is the spin table's motor power at 1000 RPM
  (18.6 W), so 0.4 rad/s is about 1000 motor RPM: with r and L above that is a 40:1 gearbox (the profile's
  gear_ratio), and 1.2 rad/s is 3016 RPM (max_motor_rpm is 3200 to allow it).
- Motor share of the breakdown (16.6-54.6 %): scenario 1 (1000 RPM, manual, no navigation) is taken as
  spinning on the spot with P_ES = 16.91 W (cyber power at the lowest GPU frequency, nothing running);
  scenarios 2/3 add the paper's 30 W of navigation and detection (P_ES = 46.91 W); scenario 4 (autonomous,
  0-1000 RPM) is taken as a straight cruise at 1000 RPM with the same 46.91 W. The largest share is
  scenario 1's (52.6 %), the smallest scenario 4's (17.4 %). Spinning is forced, not chosen: driving
  straight at 1000 RPM, scenario 1's share would be 37 %, far from 54.6 %. The cost is scenario 3's total,
  94.2 W, 4.7 % above the paper's 90 W upper bound (inside the +-10 % band).
The motor constants (k_t, R, J) are typical of a 24 V, ~100 W BLDC; with the calibrated loads the copper
loss is a few percent of the power, so they matter little for the figures above.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from pnav.motors.kinematics import RAD_S_PER_RPM, Kinematics
from pnav.profile import Profile

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class MotorParams:
    """One BLDC motor with its gearbox and controller."""

    torque_constant_nm_per_a: float = 0.065
    winding_resistance_ohm: float = 0.30
    viscous_nm_per_rad_s: float = 1.36e-4
    rotor_inertia_kg_m2: float = 2.0e-5
    gear_efficiency: float = 0.90
    controller_idle_w: float = 0.525
    bus_voltage_v: float = 24.0


@dataclass(frozen=True)
class LoadParams:
    """What the wheels push against: the robot body and the floor."""

    mass_kg: float
    yaw_inertia_kg_m2: float
    rolling_coefficient: float = 0.026
    scrub_coefficient: float = 0.132

    @classmethod
    def from_profile(cls, profile: Profile) -> LoadParams:
        body = profile.section("body")
        return cls(
            mass_kg=body.get_float("mass_kg", minimum=0.1, maximum=1000.0, unit="kg"),
            yaw_inertia_kg_m2=body.get_float(
                "yaw_inertia_kg_m2", minimum=1e-4, maximum=1000.0, unit="kg m^2"
            ),
        )


@dataclass(frozen=True)
class MotorElectrical:
    """One motor's electrical state: shaft torque, phase current, supply power and supply current."""

    torque_nm: float
    phase_current_a: float
    power_w: float
    bus_current_a: float


class DriveTrainModel:
    """Currents and powers of all motors of a robot from their speeds and accelerations."""

    def __init__(self, kinematics: Kinematics, load: LoadParams, motor: MotorParams | None = None) -> None:
        self.kinematics = kinematics
        self.load = load
        self.motor = motor or MotorParams()

    @classmethod
    def from_profile(cls, profile: Profile, motor: MotorParams | None = None) -> DriveTrainModel:
        return cls(Kinematics.from_profile(profile), LoadParams.from_profile(profile), motor)

    def yaw_share(self, motor_rpm: Sequence[float]) -> float:
        twist = self.kinematics.motor_rpm_to_twist(motor_rpm)
        yaw_m_s = abs(twist.angular_z_rad_s) * self.kinematics.yaw_lever_m
        total_m_s = abs(twist.linear_x_m_s) + abs(twist.linear_y_m_s) + yaw_m_s
        return yaw_m_s / total_m_s if total_m_s > 1e-9 else 0.0

    def motors(
        self, motor_rpm: Sequence[float], motor_accel_rpm_per_s: Sequence[float] | None = None
    ) -> list[MotorElectrical]:
        """Electrical state of each motor (wheel_names order; speeds signed forward-positive)."""
        accel = list(motor_accel_rpm_per_s) if motor_accel_rpm_per_s is not None else [0.0] * len(motor_rpm)
        share = self.yaw_share(motor_rpm)
        wheels = len(motor_rpm)
        kin, load, motor = self.kinematics, self.load, self.motor
        normal_n = load.mass_kg * GRAVITY_M_S2 / wheels
        lever_m = kin.yaw_lever_m
        effective_mass_kg = (1.0 - share) * load.mass_kg / wheels + share * load.yaw_inertia_kg_m2 / (
            wheels * lever_m * lever_m
        )
        coefficient = load.rolling_coefficient + load.scrub_coefficient * share
        result = []
        for rpm, rpm_per_s in zip(motor_rpm, accel, strict=True):
            speed_rad_s = rpm * RAD_S_PER_RPM
            accel_rad_s2 = rpm_per_s * RAD_S_PER_RPM
            wheel_accel_m_s2 = accel_rad_s2 / kin.gear_ratio * kin.wheel_radius_m
            direction = 0.0 if abs(rpm) < 1e-6 else math.copysign(1.0, rpm)
            force_n = normal_n * coefficient * direction + effective_mass_kg * wheel_accel_m_s2
            torque_nm = (
                force_n * kin.wheel_radius_m / (kin.gear_ratio * motor.gear_efficiency)
                + motor.viscous_nm_per_rad_s * speed_rad_s
                + motor.rotor_inertia_kg_m2 * accel_rad_s2
            )
            result.append(self.electrical(speed_rad_s, torque_nm))
        return result

    def electrical(self, speed_rad_s: float, torque_nm: float) -> MotorElectrical:
        motor = self.motor
        phase_current_a = torque_nm / motor.torque_constant_nm_per_a
        power_w = (
            max(0.0, torque_nm * speed_rad_s)
            + motor.winding_resistance_ohm * phase_current_a * phase_current_a
            + motor.controller_idle_w
        )
        return MotorElectrical(torque_nm, phase_current_a, power_w, power_w / motor.bus_voltage_v)

    def total_power_w(self, motor_rpm: Sequence[float]) -> float:
        """Steady-state power of all motors together (the P subsystem, P_M)."""
        return sum(state.power_w for state in self.motors(motor_rpm))
