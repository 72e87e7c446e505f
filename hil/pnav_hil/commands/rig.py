"""`pnav rig`: the agent in the closed loop of the virtual robot (docs/rig.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

DESCRIPTION = """Runs the agent (pnav agent's code) in the closed loop of the virtual robot: the Box2D world
and body, its LiDAR, odometry, MCL as AMCL, camera, detector and virtual Jetson; the real PDMS firmware in
simavr behind its pty; the virtual CiA 402 drives. Lock-step by default (deterministic: the same seed gives
the same rig.json byte for byte); --realtime runs `pnav agent` as its own process on the ptys, paced to
the wall clock. --ros1 / --ros2 put the robot on a ROS bus as a robot would be (scan, odometry, tf,
particles, map, waypoints, camera frames, people; amcl's, move_base's or Nav2's parameters served) and run
the agent as `pnav agent --ros1` / `--ros2` in its own process, in real time; ros.json records the bus.

Writes to --out: rig.json (the rig's ground truth: true pose and MCL's estimate per scan, loops, the
Jetson's clocks and latencies, true TTC, rail powers, faults), agent-bag/ and agent.rrd (the agent's own
recording). Prints a one-line summary (or --json).

Faults (--fault, repeatable): NAME@SECONDS[+DURATION][,node_id=N][,distance_m=M] with NAME one of
board-reset, serial-unplug, drive-heartbeat, can-vanish, dvfs-refused, person-ahead."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 0")
    return value


def register(subparsers: Any) -> None:
    from pnav_hil.rig.assembly import POLICIES

    parser = subparsers.add_parser(
        "rig",
        help="run the agent in the closed loop of the virtual robot (real firmware in simavr)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--profile", default="turtlebot_waffle", help="robot profile (name or .toml path)")
    parser.add_argument("--world", default="turtlebot3", help="built-in world or a ROS map .yaml")
    parser.add_argument("--policy", default="pnav", choices=POLICIES, help="the agent's policy")
    parser.add_argument("--loops", type=_positive_int, default=1, help="loops of the waypoints to drive")
    parser.add_argument("--seed", type=_seed, default=0, help="seed of every random part (>= 0)")
    parser.add_argument("--realtime", action="store_true", help="pnav agent as its own process, wall clock")
    bus = parser.add_mutually_exclusive_group()
    bus.add_argument(
        "--ros1",
        nargs="?",
        const="",
        metavar="MASTER_URI",
        help="the robot on a ROS 1 graph (a private roscore on a free loopback port, or MASTER_URI's), the "
        "agent as pnav agent --ros1; implies --realtime",
    )
    bus.add_argument(
        "--ros2",
        nargs="?",
        const="",
        metavar="DOMAIN",
        help="the robot on a ROS 2 domain over DDS (loopback, multicast off; a free domain id, or DOMAIN), "
        "the agent as pnav agent --ros2; implies --realtime",
    )
    parser.add_argument("--out", type=Path, default=Path("rig-run"), help="folder for rig.json and the bag")
    parser.add_argument(
        "--waypoints",
        type=Path,
        metavar="FILE",
        help="the loop: one `x y` in metres per line, map frame (default: the world's)",
    )
    parser.add_argument("--people", type=int, metavar="N", help="people in the world (default: the world's)")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC", help="a fault to inject")
    parser.add_argument("--max-seconds", type=float, metavar="S", help="stop after S simulated seconds")
    parser.add_argument("--model", type=Path, metavar="FILE", help="the agent's power model (pnav policies)")
    parser.add_argument("--no-simavr", action="store_true", help="no board in the loop (the rig's speed)")
    parser.add_argument("--json", action="store_true", help="print the run's summary as JSON")
    parser.set_defaults(handler=run)


def summary(run: Any) -> dict[str, Any]:
    return {
        "profile": run.profile,
        "world": run.world,
        "policy": run.policy,
        "seed": run.seed,
        "loops": run.loops_requested,
        "loops_completed": run.loops_completed,
        "finish_times_s": [round(value, 3) for value in run.finish_times_s()],
        "end_s": round(run.end_s, 3),
        "stop_reason": run.stop_reason,
        "agent_error": run.agent_error,
        "faults": [record.name for record in run.faults],
    }


def run(args: argparse.Namespace) -> int:
    from pnav_hil.rig.assembly import RigConfig
    from pnav_hil.rig.faults import FaultSpec
    from pnav_hil.rig.ros_bridge import RosBus
    from pnav_hil.rig.run import run_rig
    from pnav_hil.rig.waypoints import read_waypoints

    ros = None
    for generation in ("ros1", "ros2"):
        argument = getattr(args, generation)
        if argument is not None:
            ros = RosBus.parse(generation, argument)
    config = RigConfig(
        profile=args.profile,
        world=args.world,
        policy=args.policy,
        loops=args.loops,
        seed=args.seed,
        realtime=args.realtime or ros is not None,
        waypoints=read_waypoints(args.waypoints) if args.waypoints is not None else None,
        people=args.people,
        simavr=not args.no_simavr,
        max_seconds=args.max_seconds,
        faults=tuple(FaultSpec.parse(text) for text in args.fault),
    )
    result = run_rig(config, args.out, power_model=args.model, ros=ros)
    info = summary(result)
    if args.json:
        print(json.dumps(info, sort_keys=True))
    else:
        loops = f"{result.loops_completed}/{result.loops_requested} loops"
        times = ", ".join(f"{value:.1f} s" for value in result.finish_times_s()) or "none finished"
        where = f"{result.policy} on {result.world}"
        print(f"pnav rig: {where}: {loops} ({times}); {result.stop_reason}; {args.out}")
    if result.agent_error:
        print(f"pnav rig: the agent stopped: {result.agent_error}", file=sys.stderr)
        return 1
    return 0
