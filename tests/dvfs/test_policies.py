"""DVFS policies on the virtual Jetson: default leaves the governors, udvfs steps one level per period by
utilisation (the paper's 80 % / 30 %), pnav applies the coordinator's choice."""

from __future__ import annotations

import itertools
import math

from pnav.agent.coordinator import Coordinator, CoordinatorInputs, PlannerStatus
from pnav.dvfs import DvfsConfig, backend_from_profile, create_policy, policy_names
from pnav.dvfs.interface import DvfsBackend
from pnav.profile import load_profile
from pnav_sim.jetson import TaskSet, VirtualJetson
from pnav_sim.jetson.export import ModelPowerPredictor

DONKEY = load_profile("donkey")
CONFIG = DvfsConfig.from_profile(DONKEY)


def virtual(jetson: VirtualJetson) -> DvfsBackend:
    return backend_from_profile(DONKEY, "virtual", root=jetson.sysfs_root, watchdog_s=None)


def test_policy_names() -> None:
    """GIVEN the registry THEN the paper's three cases are there by name."""
    assert policy_names() == ["default", "pnav", "udvfs"]


def test_default_leaves_the_governors(jetson: VirtualJetson) -> None:
    """GIVEN the default policy WHEN it steps beside a loaded Jetson THEN schedutil and nvhost_podgov keep
    choosing (the CPU at the top under the pipeline), nothing is held; a clock held before is released."""
    with virtual(jetson) as backend:
        policy = create_policy("default", backend, CONFIG)
        for index in range(10):
            jetson.step(0.1)
            assert policy.step(index * 0.1) is None
        assert backend.requested == (None, None) and jetson.cpu_mhz == 2265.6
        assert backend.state().cpu_governors == ("schedutil",) * 4
        backend.set_frequencies(1190.4, 420.75)
        policy.step(1.0)
        jetson.step(0.1)
        assert backend.requested == (None, None) and jetson.cpu_mhz == 2265.6


def _run_udvfs(jetson: VirtualJetson, tasks: TaskSet, steps: int) -> list[tuple[float, float]]:
    clocks = []
    with virtual(jetson) as backend:
        policy = create_policy("udvfs", backend, CONFIG)
        for index in range(steps):
            jetson.step(0.1, tasks)
            policy.step(index * 0.1)
            clocks.append((jetson.cpu_mhz, jetson.gpu_mhz))
        levels = (backend.cpu_levels_mhz, backend.gpu_levels_mhz)
    return [(levels[0].index(cpu), levels[1].index(gpu)) for cpu, gpu in clocks]


def _steps(indices: list[int]) -> set[int]:
    return {b - a for a, b in itertools.pairwise(indices)}


def test_udvfs_steps_down_when_idle(jetson: VirtualJetson) -> None:
    """GIVEN a nearly idle Jetson (no detector, 0.2 background cores: 15 % CPU at the top clock, GPU idle)
    WHEN udvfs runs 40 periods of 100 ms
    THEN the clocks fall one level per period; the GPU to the bottom, the CPU until the same work is 30 % or
    more of the slower cores, where it stays (inside the 30..80 % band)."""
    indices = _run_udvfs(jetson, TaskSet(detector_rate_hz=0.0, background_cores=0.2), 40)
    cpu, gpu = [i for i, _ in indices], [g for _, g in indices]
    assert _steps(cpu) <= {0, -1} and _steps(gpu) <= {0, -1}
    assert gpu[-1] == 0 and cpu[-1] < cpu[0] - 10
    assert cpu[-10:] == [cpu[-1]] * 10
    assert 0.3 <= jetson.load.core_utilisation <= 0.8


def test_udvfs_steps_up_when_busy(jetson: VirtualJetson) -> None:
    """GIVEN a Jetson held at its lowest clocks, then loaded beyond 80 % (7 background cores, YOLO at 6 Hz)
    WHEN udvfs runs THEN the clocks climb one level per period while the utilisation stays above 80 %."""
    jetson.sysfs.pin_frequencies(115200, 114750000)  # the start state, set as a user would before the agent
    jetson.step(0.1)
    assert (jetson.cpu_mhz, jetson.gpu_mhz) == (115.2, 114.75)
    indices = _run_udvfs(jetson, TaskSet(background_cores=7.0), 30)
    cpu, gpu = [i for i, _ in indices], [g for _, g in indices]
    assert _steps(cpu) <= {0, 1} and _steps(gpu) <= {0, 1}
    assert cpu[-1] > cpu[0] + 5 and gpu[-1] > gpu[0] + 5
    # Closing the backend gives back the limits it found: the user's pin.
    jetson.step(0.1)
    assert (jetson.cpu_mhz, jetson.gpu_mhz) == (115.2, 114.75)


def test_pnav_applies_the_coordinators_choice(jetson: VirtualJetson) -> None:
    """GIVEN the coordinator's decisions (P_ES from the virtual Jetson's model) for a clear path and then a
    near obstacle WHEN the pnav policy steps with them THEN the Jetson runs each decision's pair, written
    only when it changes."""
    coordinator = Coordinator.from_profile(DONKEY, ModelPowerPredictor())
    with virtual(jetson) as backend:
        policy = create_policy("pnav", backend, CONFIG)
        writes = 0
        pairs: list[tuple[float, float]] = []
        for index in range(30):
            ttc_s = math.inf if index < 20 else 1.5
            decision = coordinator.decide(
                CoordinatorInputs(
                    index * 0.2, 0.95, 80.0, True, False, PlannerStatus.RUNNING, ttc_s, 5.0, 0.4
                )
            )
            writes += policy.step(index * 0.2, decision) is not None
            jetson.step(0.1)
            assert (jetson.cpu_mhz, jetson.gpu_mhz) == (decision.cpu_mhz, decision.gpu_mhz)
            pairs.append((decision.cpu_mhz, decision.gpu_mhz))
        assert policy.step(6.0) is None  # no decision: nothing written, the watchdog fed
    changes = 1 + sum(1 for a, b in itertools.pairwise(pairs) if a != b)
    cheapest = coordinator.cheapest_allowed
    assert writes == changes >= 3 and (cheapest.cpu_mhz, cheapest.gpu_mhz) in pairs
    assert pairs[-1] == (2265.6, 1377.0)
