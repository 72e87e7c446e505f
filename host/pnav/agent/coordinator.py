"""The coordinator (paper Sec. "Coordinator"): CPU/GPU frequencies and navigation parameters per decision.

Frequencies (paper Eq. optimisation model), over the profile's 7 x 6 pairs with the worst-case delays:

    min P_ES(f_cpu, f_gpu)  s.t.  s_t = t_c - (dt0 + dt1 + dt2 + dt3) >= t_d + P

P is the TTC's sample period (one TTC per LiDAR scan): between two samples the TTC falls by up to P unseen,
so the constraint must still hold one period after it was checked. An infinite TTC (nothing in the TTC
window) counts as t_c = the window: nothing more is known.

Mode (paper "Navigation Coordination"): power saving when the FOV overlap and the particle confidence are
above their thresholds, the waypoint monitor reports progress and the planner is RUNNING; performance when
either falls below its threshold or the planner deviates. Hysteresis: entering power saving needs every
value a band above its threshold, held for `power_saving_hold_s`; leaving is immediate (safety first).

Safety floor: when no pair meets the constraint, full performance (the pair with the least worst-case
delay) and a velocity cap V x (t_c - D - P) / t_d, down to a stop, where V is the speed the TTC divides
the free distance by: the robot covers at most V x D while the pipeline reacts, so when the cap takes
effect the TTC at the capped speed is >= t_d + P, and >= t_d until the next sample's cap.

`decide(inputs, state)` is a pure function of its inputs and the mode state; `Coordinator` holds the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path

from pnav.agent.timeline import Case, DelayTable, NavigationLoad, TimelineAnalyzer
from pnav.agent.types import EmbeddedPowerPredictor
from pnav.agent.waypoints import PlanStatus
from pnav.errors import PnavError
from pnav.profile import Profile, ProfileError, Section

# The paper's parameter table (FIGURES.md): yolo_wait [0, 200] ms, max_particles [500, 3000],
# controller_frequency {10, 20, 30} Hz.
YOLO_WAIT_RANGE_MS = (0, 200)
MAX_PARTICLES_RANGE = (500, 3000)
CONTROLLER_FREQUENCIES_HZ = (10, 20, 30)
AMCL_BEAMS_RANGE = (2, 10000)
COORDINATOR_KEYS: tuple[str, ...] = (
    "t_d_s",
    "delay_table",
    "stop_below_mps",
    "fov_overlap_min",
    "fov_overlap_hysteresis",
    "confidence_min",
    "confidence_hysteresis",
    "power_saving_hold_s",
    "max_cpu_slowdown_pct",
    "power_saving",
    "performance",
    "dvfs",
)
MODE_KEYS: tuple[str, ...] = (
    "frequencies",
    "yolo_wait_ms",
    "max_particles",
    "amcl_beams",
    "controller_frequency_hz",
    "planner_theta",
)


# The local planner's status (the paper's dwa_status) is the one the waypoint monitor reports: one enum, so
# the agent hands the monitor's status to the coordinator as it is.
PlannerStatus = PlanStatus


class Mode(str, Enum):
    POWER_SAVING = "power_saving"
    PERFORMANCE = "performance"


class FrequencyChoice(str, Enum):
    """How a mode picks its clocks: the cheapest safe pair, or the fastest pair."""

    OPTIMISE = "optimise"
    MAXIMUM = "maximum"


@dataclass(frozen=True)
class CoordinatorInputs:
    """What the coordinator decides from: the locality checker, the waypoint monitor, the TTC, the time.

    fov_overlap: 0..1, None when there is no pair of frames yet (counts as locality lost).
    particle_confidence: 1 / (Var(x) + Var(y)) of the AMCL particles in 1/m^2, None when unknown.
    ttc_s: the time to collision, inf when nothing is hit within ttc_horizon_s.
    speed_mps: the robot's current forward speed.
    ttc_speed_mps: the speed the TTC divides the free distance by (the paper's V_max of the drivable
        window, nonzero even at rest); None: speed_mps (a constant-velocity TTC).
    path_ttc_s: the TTC on the robot's own way (inf: nothing on it) at path_speed_mps, the collision the
        velocity cap prevents; None: ttc_s at the reference speed caps the speed too.
    path_speed_mps: the speed path_ttc_s was taken at (None: speed_mps).
    """

    stamp_s: float
    fov_overlap: float | None
    particle_confidence: float | None
    planner_progressing: bool
    planner_deviating: bool
    planner_status: PlannerStatus
    ttc_s: float
    ttc_horizon_s: float
    speed_mps: float
    ttc_speed_mps: float | None = None
    path_ttc_s: float | None = None
    path_speed_mps: float | None = None

    def __post_init__(self) -> None:
        def bad(name: str, value: object, allowed: str) -> PnavError:
            return PnavError(f"coordinator input {name} = {value!r} is invalid", f"give {allowed}")

        if not math.isfinite(self.stamp_s):
            raise bad("stamp_s", self.stamp_s, "a finite time in s")
        if self.fov_overlap is not None and not (0.0 <= self.fov_overlap <= 1.0):
            raise bad("fov_overlap", self.fov_overlap, "a ratio in [0, 1] or None")
        if self.particle_confidence is not None and not (self.particle_confidence >= 0.0):
            raise bad("particle_confidence", self.particle_confidence, "a value >= 0 (1/m^2) or None")
        if not isinstance(self.planner_status, PlannerStatus):
            raise bad("planner_status", self.planner_status, "PlannerStatus.PLANNING or RUNNING")
        if not (self.ttc_s >= 0.0):
            raise bad("ttc_s", self.ttc_s, "a time >= 0 s (inf: no obstacle in the window)")
        if not (math.isfinite(self.ttc_horizon_s) and self.ttc_horizon_s > 0.0):
            raise bad("ttc_horizon_s", self.ttc_horizon_s, "a finite horizon > 0 s")
        if not (math.isfinite(self.speed_mps) and self.speed_mps >= 0.0):
            raise bad("speed_mps", self.speed_mps, "a finite speed >= 0 m/s")
        if self.ttc_speed_mps is not None and not (
            math.isfinite(self.ttc_speed_mps) and self.ttc_speed_mps >= 0.0
        ):
            raise bad("ttc_speed_mps", self.ttc_speed_mps, "a finite speed >= 0 m/s or None")
        if self.path_ttc_s is not None and not (self.path_ttc_s >= 0.0):
            raise bad("path_ttc_s", self.path_ttc_s, "a time >= 0 s (inf: nothing on the arc) or None")
        if self.path_speed_mps is not None and not (
            math.isfinite(self.path_speed_mps) and self.path_speed_mps >= 0.0
        ):
            raise bad("path_speed_mps", self.path_speed_mps, "a finite speed >= 0 m/s or None")
        if math.isfinite(self.ttc_s) and self.reference_speed_mps <= 0.0:
            raise bad("ttc_speed_mps", self.ttc_speed_mps, "> 0 with a finite ttc_s (the TTC's speed)")

    @property
    def reference_speed_mps(self) -> float:
        return self.speed_mps if self.ttc_speed_mps is None else self.ttc_speed_mps


@dataclass(frozen=True)
class ModeParameters:
    """One mode's row of the paper's parameter table, and how it picks its clocks."""

    frequencies: FrequencyChoice
    yolo_wait_ms: int
    max_particles: int
    amcl_beams: int
    controller_frequency_hz: int
    planner_theta: float

    @classmethod
    def from_section(cls, section: Section) -> ModeParameters:
        section.reject_unknown(MODE_KEYS)
        frequencies = section.get_str("frequencies", choices=[choice.value for choice in FrequencyChoice])
        controller = section.get_int("controller_frequency_hz", unit="Hz")
        if controller not in CONTROLLER_FREQUENCIES_HZ:
            raise ProfileError(
                f"profile {section.source}: {section.where}.controller_frequency_hz = {controller} "
                "is not allowed",
                f"use one of {', '.join(map(str, CONTROLLER_FREQUENCIES_HZ))} (the paper's parameter table)",
            )
        return cls(
            frequencies=FrequencyChoice(frequencies),
            yolo_wait_ms=section.get_int(
                "yolo_wait_ms", minimum=YOLO_WAIT_RANGE_MS[0], maximum=YOLO_WAIT_RANGE_MS[1], unit="ms"
            ),
            max_particles=section.get_int(
                "max_particles", minimum=MAX_PARTICLES_RANGE[0], maximum=MAX_PARTICLES_RANGE[1]
            ),
            amcl_beams=section.get_int(
                "amcl_beams", minimum=AMCL_BEAMS_RANGE[0], maximum=AMCL_BEAMS_RANGE[1]
            ),
            controller_frequency_hz=controller,
            planner_theta=section.get_float("planner_theta", minimum=0.0),
        )


@dataclass(frozen=True)
class CoordinatorConfig:
    """The profile's [coordinator] table (the [coordinator.dvfs] subtable is read by pnav.dvfs)."""

    t_d_s: float
    delay_table_path: Path
    stop_below_mps: float
    fov_overlap_min: float
    fov_overlap_hysteresis: float
    confidence_min: float
    confidence_hysteresis: float
    power_saving_hold_s: float
    power_saving: ModeParameters
    performance: ModeParameters
    # The cheapest pair may slow the CPU-bound tasks (localization, costmap, local planner: worst case) by
    # at most this much against the fastest pair: the clocks that save power are the GPU's, as in the paper.
    max_cpu_slowdown_pct: float = math.inf

    @classmethod
    def from_profile(cls, profile: Profile) -> CoordinatorConfig:
        section = profile.section("coordinator")
        section.reject_unknown(COORDINATOR_KEYS)
        overlap_min = section.get_float("fov_overlap_min", minimum=0.0, maximum=1.0)
        overlap_band = section.get_float("fov_overlap_hysteresis", minimum=0.0, maximum=1.0 - overlap_min)
        table = section.get_str("delay_table")
        return cls(
            t_d_s=section.get_float("t_d_s", minimum=0.05, maximum=60.0, unit="s"),
            delay_table_path=(profile.path.parent / table).resolve(),
            stop_below_mps=section.get_float("stop_below_mps", minimum=0.0, maximum=1.0, unit="m/s"),
            fov_overlap_min=overlap_min,
            fov_overlap_hysteresis=overlap_band,
            confidence_min=section.get_float("confidence_min", minimum=0.0, unit="1/m^2"),
            confidence_hysteresis=section.get_float("confidence_hysteresis", minimum=0.0, unit="1/m^2"),
            power_saving_hold_s=section.get_float("power_saving_hold_s", minimum=0.0, maximum=60.0, unit="s"),
            max_cpu_slowdown_pct=section.get_float("max_cpu_slowdown_pct", math.inf, minimum=0.0, unit="%"),
            power_saving=ModeParameters.from_section(section.section("power_saving")),
            performance=ModeParameters.from_section(section.section("performance")),
        )

    def heaviest(self) -> NavigationLoad:
        """The heaviest navigation load either mode runs: what the delay table must be profiled at."""
        modes = (self.power_saving, self.performance)
        return NavigationLoad(
            max_particles=max(mode.max_particles for mode in modes),
            amcl_beams=max(mode.amcl_beams for mode in modes),
            controller_frequency_hz=max(mode.controller_frequency_hz for mode in modes),
        )


@dataclass(frozen=True)
class ModeState:
    """What the coordinator remembers between decisions.

    enter_since_s: since when the power-saving conditions have held (None: they do not).
    pipeline_worst_ms: the worst-case delay of the pair chosen last: the work in flight still runs at it.
    """

    mode: Mode = Mode.PERFORMANCE
    enter_since_s: float | None = None
    pipeline_worst_ms: float = 0.0


@dataclass(frozen=True)
class Decision:
    """One decision: the mode, the clocks, the paper's parameters, a velocity cap and why."""

    stamp_s: float
    mode: Mode
    cpu_mhz: float
    gpu_mhz: float
    yolo_wait_ms: int
    max_particles: int
    amcl_beams: int
    controller_frequency_hz: int
    planner_theta: float
    velocity_cap_mps: float  # inf: no cap
    safe_time_s: float  # s_t at the chosen pair, worst case (inf for an infinite TTC)
    constraint_met: bool  # s_t >= t_d + P at the chosen pair, at the current speed
    predicted_power_w: float  # P_ES at the chosen pair
    reason: str


@dataclass(frozen=True)
class _Pair:
    power_w: float
    cpu_mhz: float
    gpu_mhz: float
    slam_ms: float
    detector_ms: float
    costmap_planner_ms: float  # dt2 + dt3

    def worst_ms(self, yolo_wait_ms: float) -> float:
        """dt1 + dt2 + dt3 (worst case) with the detector waiting yolo_wait_ms between frames."""
        return max(self.slam_ms, self.detector_ms + yolo_wait_ms) + self.costmap_planner_ms


class Coordinator:
    """Holds the mode state and the pairs ranked by predicted power; `decide()` once per TTC sample."""

    def __init__(
        self,
        config: CoordinatorConfig,
        timeline: TimelineAnalyzer,
        predictor: EmbeddedPowerPredictor,
        *,
        ttc_period_s: float | None = None,
    ) -> None:
        """ttc_period_s: the TTC's sample period P (None: one LiDAR scan, 1 / the timeline's LiDAR rate)."""
        self.config = config
        self.timeline = timeline
        self.ttc_period_s = 1.0 / timeline.lidar_rate_hz if ttc_period_s is None else ttc_period_s
        self.dt0_worst_ms = timeline.dt0_worst_ms
        pairs = []
        for row in timeline.table.pairs:
            power_w = float(predictor.total_w(row.cpu_mhz, row.gpu_mhz))
            if not math.isfinite(power_w):
                raise PnavError(
                    f"power predictor gives P_ES = {power_w!r} W at {row.cpu_mhz:g} / {row.gpu_mhz:g} MHz",
                    "train or load a predictor that covers every profiled pair",
                )
            line = timeline.timeline(row.cpu_mhz, row.gpu_mhz, Case.WORST)
            pairs.append(
                _Pair(
                    power_w,
                    row.cpu_mhz,
                    row.gpu_mhz,
                    line.slam_ms,
                    line.detector_ms,
                    line.dt2_ms + line.dt3_ms,
                )
            )
        # Cheapest first; among equal powers, the faster pair first.
        self.pairs_by_power: tuple[_Pair, ...] = tuple(
            sorted(pairs, key=lambda p: (p.power_w, p.worst_ms(0)))
        )
        self.fastest: _Pair = min(pairs, key=lambda p: (p.worst_ms(0), -p.cpu_mhz, -p.gpu_mhz))
        # The pairs "optimise" may choose (within max_cpu_slowdown_pct), cheapest first: fixed by the
        # table and the profile, so ranked once here rather than filtered at each decision.
        self.paced_by_power: tuple[_Pair, ...] = tuple(
            pair for pair in self.pairs_by_power if self.cpu_tasks_within_slowdown(pair)
        )
        self.state = ModeState()

    @classmethod
    def from_profile(
        cls, profile: Profile, predictor: EmbeddedPowerPredictor, *, ttc_period_s: float | None = None
    ) -> Coordinator:
        """Reads [coordinator], loads its delay table and checks it against [jetson] and the modes."""
        config = CoordinatorConfig.from_profile(profile)
        table = DelayTable.load(config.delay_table_path)
        jetson = profile.section("jetson")
        table.check_matches(
            config.delay_table_path.name,
            jetson.get_str("model"),
            jetson.get_float_list("cpu_freqs_mhz"),
            jetson.get_float_list("gpu_freqs_mhz"),
            config.heaviest(),
        )
        return cls(
            config, TimelineAnalyzer.from_profile(profile, table), predictor, ttc_period_s=ttc_period_s
        )

    @property
    def cheapest_allowed(self) -> _Pair:
        """The cheapest pair within max_cpu_slowdown_pct (the fastest pair always is)."""
        return self.paced_by_power[0]

    def cpu_tasks_within_slowdown(self, pair: _Pair) -> bool:
        """Whether the pair keeps localization and costmap + local planner (worst case) within
        max_cpu_slowdown_pct of the fastest pair's."""
        factor = 1.0 + self.config.max_cpu_slowdown_pct / 100.0
        fastest = self.fastest
        return (
            pair.slam_ms <= fastest.slam_ms * factor
            and pair.costmap_planner_ms <= fastest.costmap_planner_ms * factor
        )

    @property
    def required_ttc_horizon_s(self) -> float:
        """The shortest TTC horizon with which the cheapest pair can be chosen in open space."""
        cheapest = self.cheapest_allowed
        return self.config.t_d_s + self.ttc_period_s + (self.dt0_worst_ms + cheapest.worst_ms(0)) / 1000.0

    def decide(self, inputs: CoordinatorInputs) -> Decision:
        decision, self.state = decide(self, inputs, self.state)
        return decision


def _locality(
    config: CoordinatorConfig, inputs: CoordinatorInputs, state: ModeState
) -> tuple[Mode, float | None, str]:
    overlap, confidence = inputs.fov_overlap, inputs.particle_confidence
    lost: list[str] = []
    if overlap is None or overlap < config.fov_overlap_min:
        lost.append(f"FOV overlap {_value(overlap)} < {config.fov_overlap_min:g}")
    if confidence is None or confidence < config.confidence_min:
        lost.append(f"confidence {_value(confidence)} < {config.confidence_min:g}")
    if inputs.planner_deviating:
        lost.append("planner deviating")
    if state.mode is Mode.POWER_SAVING:
        if lost:
            return Mode.PERFORMANCE, None, "performance: " + ", ".join(lost)
        return Mode.POWER_SAVING, None, "power saving: locality holds"
    entered = (
        overlap is not None
        and overlap >= config.fov_overlap_min + config.fov_overlap_hysteresis
        and confidence is not None
        and confidence >= config.confidence_min + config.confidence_hysteresis
        and inputs.planner_progressing
        and not inputs.planner_deviating
        and inputs.planner_status is PlannerStatus.RUNNING
    )
    if not entered:
        why = ", ".join(lost) or "locality not yet above the hysteresis band or no progress"
        return Mode.PERFORMANCE, None, "performance: " + why
    since = inputs.stamp_s if state.enter_since_s is None else state.enter_since_s
    held_s = inputs.stamp_s - since
    if held_s >= config.power_saving_hold_s:
        return Mode.POWER_SAVING, None, f"power saving: locality held {held_s:.2f} s"
    return (
        Mode.PERFORMANCE,
        since,
        f"performance: locality held {held_s:.2f} of {config.power_saving_hold_s:g} s",
    )


def _value(value: float | None) -> str:
    return "none" if value is None else f"{value:.3g}"


def decide(
    coordinator: Coordinator, inputs: CoordinatorInputs, state: ModeState
) -> tuple[Decision, ModeState]:
    """The decision for these inputs and this state, and the state after it (no clock, no I/O)."""
    config = coordinator.config
    locality_mode, since, mode_reason = _locality(config, inputs, state)
    mode = locality_mode
    parameters = config.power_saving if mode is Mode.POWER_SAVING else config.performance
    finite_ttc = math.isfinite(inputs.ttc_s)
    t_c_s = inputs.ttc_s if finite_ttc else inputs.ttc_horizon_s
    # Time left for dt1 + dt2 + dt3 (worst case) once t_d, the TTC period and dt0 are set aside.
    budget_ms = (t_c_s - config.t_d_s - coordinator.ttc_period_s) * 1000.0 - coordinator.dt0_worst_ms
    chosen: _Pair | None = None
    if parameters.frequencies is FrequencyChoice.OPTIMISE:
        for pair in coordinator.paced_by_power:
            if pair.worst_ms(0) <= budget_ms:
                chosen = pair
                break
    elif coordinator.fastest.worst_ms(0) <= budget_ms:
        chosen = coordinator.fastest
    met = chosen is not None
    if chosen is None:
        chosen = coordinator.fastest
        yolo_wait_ms = 0
        parameters = config.performance
        mode = Mode.PERFORMANCE
        mode_reason = f"performance for safety (locality: {mode_reason})"
        frequency_reason = f"no pair keeps s_t >= t_d at t_c {t_c_s:.2f} s: full performance"
    else:
        slack_ms = budget_ms - (chosen.detector_ms + chosen.costmap_planner_ms)
        yolo_wait_ms = int(max(0.0, min(float(parameters.yolo_wait_ms), math.floor(slack_ms))))
        how = (
            "cheapest pair keeping" if parameters.frequencies is FrequencyChoice.OPTIMISE else "fastest pair,"
        )
        frequency_reason = f"{how} s_t >= t_d at t_c {t_c_s:.2f} s"
    pair_worst_ms = coordinator.dt0_worst_ms + chosen.worst_ms(yolo_wait_ms)
    safe_time_s = inputs.ttc_s - pair_worst_ms / 1000.0
    reacting_ms = max(pair_worst_ms, state.pipeline_worst_ms)
    # The cap guards the collision ahead on the robot's arc when that TTC is given: the window's worst
    # case (a wall beside a corridor) sets the clocks, but capping on it would stop the robot for good.
    # Either way the free distance is covered at up to the reference speed while the pipeline reacts.
    speed = inputs.reference_speed_mps
    if inputs.path_ttc_s is None:
        free_m = inputs.ttc_s * speed
    else:
        path_speed = inputs.speed_mps if inputs.path_speed_mps is None else inputs.path_speed_mps
        free_m = inputs.path_ttc_s * path_speed if path_speed > 0.0 else math.inf
    if math.isfinite(free_m):
        cap = (free_m - speed * (reacting_ms / 1000.0 + coordinator.ttc_period_s)) / config.t_d_s
        if cap < config.stop_below_mps:
            cap = 0.0
    else:
        cap = math.inf
    if cap < speed:
        cap_reason = "stop" if cap == 0.0 else f"speed capped to {cap:.3f} m/s"
    else:
        cap_reason = "speed not capped"
    decision = Decision(
        stamp_s=inputs.stamp_s,
        mode=mode,
        cpu_mhz=chosen.cpu_mhz,
        gpu_mhz=chosen.gpu_mhz,
        yolo_wait_ms=yolo_wait_ms,
        max_particles=parameters.max_particles,
        amcl_beams=parameters.amcl_beams,
        controller_frequency_hz=parameters.controller_frequency_hz,
        planner_theta=parameters.planner_theta,
        velocity_cap_mps=cap,
        safe_time_s=safe_time_s,
        constraint_met=met,
        predicted_power_w=chosen.power_w,
        reason=f"{mode_reason}; {frequency_reason}; {cap_reason}",
    )
    # The state keeps the locality mode, not the safety override: when the override ends, it returns.
    new_state = replace(state, mode=locality_mode, enter_since_s=since, pipeline_worst_ms=pair_worst_ms)
    return decision, new_state
