"""Virtual world figures: world steps per second (no agent, 4 people), LiDAR scans per second at 360 beams
(numpy caster and Box2D's per-beam RayCast), the waypoint loop with the LiDAR at 5 and 20 Hz and with MCL
and the virtual Jetson (how much faster than real time `pnav sim run` is), and the MCL update time at 500
and 3000 particles."""

from __future__ import annotations

import time
from typing import Any

from pnav.profile import Profile, load_profile
from pnav_sim.world import World, load_layout
from pnav_sim.world.loop import mcl_for, run_loop


def _rate(work: Any, repeats: int) -> float:
    work()
    started = time.perf_counter()
    for _ in range(repeats):
        work()
    return repeats / (time.perf_counter() - started)


def run() -> list[dict[str, Any]]:
    results: list[dict[str, Any]] = []
    waffle = load_profile("turtlebot_waffle")
    donkey = load_profile("donkey")
    for name, profile in (("turtlebot3", waffle), ("office", donkey), ("warehouse", donkey)):
        world = World(load_layout(name), profile, seed=1, people=4)
        speeds = [3.0] * world.kinematics.wheel_count

        def step(world: World = world, speeds: list[float] = speeds) -> None:
            world.set_wheel_speeds(speeds)
            world.step()

        steps_per_s = _rate(step, 5000)
        results.append(
            {
                "name": f"world steps/s, {name}, 4 people",
                "value": steps_per_s,
                "unit": "steps/s",
                "note": f"{steps_per_s * world.step_s:.0f}x real time at {world.step_s * 1000:g} ms steps",
            }
        )
        results.append(
            {
                "name": f"world speed, {name}, 4 people",
                "value": steps_per_s * world.step_s,
                "unit": "x real time",
                "target": ">= 50",
            }
        )
        results.append(
            {
                "name": f"scans/s, 360 beams, numpy, {name}",
                "value": _rate(lambda world=world: world.scan(beams=360), 500),
                "unit": "scans/s",
                "target": ">= 1000",
                "note": f"{len(world.layout.segments)} wall segments + 4 people",
            }
        )
        results.append(
            {
                "name": f"scans/s, 360 beams, Box2D RayCast per beam, {name}",
                "value": _rate(lambda world=world: world.scan(beams=360, caster="box2d"), 50),
                "unit": "scans/s",
                "note": "the reference caster",
            }
        )
    turtlebot3 = load_layout("turtlebot3")
    for rate_hz in (5.0, 20.0):
        profile = Profile(waffle.path, {**waffle.raw, "lidar": {**waffle.raw["lidar"], "rate_hz": rate_hz}})
        started = time.perf_counter()
        result = run_loop(turtlebot3, profile, seconds=20.0, seed=1, localize=False)
        elapsed_s = time.perf_counter() - started
        results.append(
            {
                "name": f"world + 360-beam LiDAR at {rate_hz:g} Hz + controller, turtlebot3, 4 people",
                "value": 20.0 / elapsed_s,
                "unit": "x real time",
                "note": f"{result.summary['lidar']['scans']} scans in 20 simulated s",
            }
        )
    for particles in (500, 3000):
        started = time.perf_counter()
        run_loop(turtlebot3, waffle, seconds=20.0, seed=1, max_particles=particles, beams=60)
        results.append(
            {
                "name": f"closed loop: world + LiDAR 5 Hz + MCL {particles} particles + virtual Jetson",
                "value": 20.0 / (time.perf_counter() - started),
                "unit": "x real time",
                "note": "pnav sim run, lock-step",
            }
        )
    world = World(turtlebot3, waffle, seed=1, people=4)
    world.step(100)
    scan = world.scan()
    for particles in (500, 3000):
        for beams in (60, 180):
            mcl = mcl_for(world, max_particles=particles, beams=beams, seed=1)
            mcl.initialise_gaussian(world.true_pose, 0.2, 0.1)
            rate = _rate(lambda mcl=mcl: mcl.update(world.odometry.pose, scan, force=True), 40)
            results.append(
                {
                    "name": f"MCL update, {particles} particles, {beams} beams",
                    "value": 1000.0 / rate,
                    "unit": "ms",
                    "note": "motion + likelihood field + resampling",
                }
            )
    return results
