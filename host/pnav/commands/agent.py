"""`pnav agent --profile NAME [--board PORT] [--can I:C] [--dvfs BACKEND] [--policy P]
[--inputs SPEC | --ros1 [OPTIONS] | --ros2 [OPTIONS]] [--jetson SOURCE] [--record BAG] [--rrd FILE]
[--quiet]`: pNav on the robot, in real time (docs/agent.md).

It runs until SIGTERM or SIGINT (or --duration), then leaves the robot safe: drives quick-stopped,
frequencies restored, motor relay off, recording closed. A part that is missing or unreachable at the start
is one line naming the part and the fix, exit 2; a fault of the agent's own later is one line, exit 1,
after the same safe exit."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

POLICY_CHOICES = ("default", "udvfs", "pnav", "pnav+udvfs")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "agent",
        help="run pNav on the robot: board, Jetson, CAN drives, DVFS and the robot's inputs, in real time",
        description="The deployment entry: the board link (rail power), the Jetson's power (tegrastats, "
        "INA3221 or a tegrastats stream), the CAN drives (velocity commands out, feedback in), the DVFS "
        "backend and policy, and the robot's inputs, following the robot profile ([agent] gives the "
        "defaults and the parts that may be missing). Stops safely on SIGTERM/SIGINT.",
    )
    parser.add_argument("--profile", default="donkey", help="robot profile: a shipped name or a .toml path")
    parser.add_argument(
        "--board", metavar="PORT", help="the board's serial port ([agent] board_port; none: no board)"
    )
    parser.add_argument(
        "--can",
        metavar="INTERFACE:CHANNEL",
        help="the drives' CAN bus, e.g. socketcan:can0 or slcan:/dev/ttyACM1 (default: the profile's [can]; "
        "none: no drives)",
    )
    parser.add_argument(
        "--dvfs",
        metavar="BACKEND",
        help="jetson-sysfs, virtual:ROOT or none (default: [coordinator.dvfs] backend)",
    )
    parser.add_argument(
        "--policy", choices=POLICY_CHOICES, help="who sets the clocks and knobs (default: [coordinator.dvfs])"
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--inputs",
        metavar="SPEC",
        help="the robot's inputs: bag:PATH, sim:SOCKET (pnav-sim), ros1, ros2, none ([agent] inputs)",
    )
    source.add_argument(
        "--ros1",
        nargs="?",
        const="",
        metavar="OPTIONS",
        help="the robot's inputs from a ROS 1 graph (ROS_MASTER_URI): --inputs ros1[:OPTIONS] (docs/ros.md)",
    )
    source.add_argument(
        "--ros2",
        nargs="?",
        const="",
        metavar="OPTIONS",
        help="the robot's inputs from a ROS 2 domain over DDS (ROS_DOMAIN_ID, CYCLONEDDS_URI): "
        "--inputs ros2[:OPTIONS] (docs/ros.md)",
    )
    parser.add_argument(
        "--jetson",
        metavar="SOURCE",
        help="the Jetson's power: tegrastats, ina3221, tegrastats-stream:PATH, auto, none "
        "(default: [agent] jetson_source)",
    )
    parser.add_argument("--model", metavar="FILE", help="power model file ([power_model] model_path)")
    record = parser.add_mutually_exclusive_group()
    record.add_argument("--record", metavar="BAG", help="record a rosbag2 (MCAP) to this new folder")
    record.add_argument(
        "--record-dir",
        metavar="DIR",
        help="record to a new bag in DIR named agent-YYYYmmdd-HHMMSS (UTC) after the start (the service)",
    )
    parser.add_argument("--rrd", metavar="FILE", help="also record a rerun .rrd")
    parser.add_argument("--quiet", action="store_true", help="no status line, no warnings on stderr")
    parser.add_argument(
        "--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: run until stopped)"
    )
    parser.add_argument(
        "--connect-timeout", type=float, default=5.0, metavar="S", help="seconds to wait for the board"
    )
    parser.set_defaults(handler=run)


def _inputs_spec(args: argparse.Namespace) -> str | None:
    """--ros1 [OPTIONS] and --ros2 [OPTIONS] are --inputs ros1[:OPTIONS] and --inputs ros2[:OPTIONS]."""
    for kind in ("ros1", "ros2"):
        options = getattr(args, kind)
        if options is not None:
            return f"{kind}:{options}" if options else kind
    return args.inputs  # type: ignore[no-any-return]


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pnav.agent.runtime import Agent, AgentOptions
    from pnav.clock import MonotonicClock
    from pnav.commands.record import stop_on_signals
    from pnav.errors import PnavError

    if args.duration < 0:
        raise PnavError(f"--duration {args.duration} is negative", "give seconds, or 0 for no limit")
    if args.connect_timeout <= 0:
        raise PnavError(f"--connect-timeout {args.connect_timeout} is not positive", "give seconds, e.g. 5")
    record = None if args.record is None else Path(args.record)
    if args.record_dir is not None:
        from pnav.commands.record import new_bag_path

        record = new_bag_path(Path(args.record_dir), "agent", "--record-dir")
    clock = MonotonicClock()
    options = AgentOptions(
        profile=args.profile,
        board=args.board,
        can=args.can,
        dvfs=args.dvfs,
        policy=args.policy,
        inputs=_inputs_spec(args),
        jetson=args.jetson,
        record=record,
        rrd=None if args.rrd is None else Path(args.rrd),
        quiet=args.quiet,
        power_model=args.model,
        # Bags carry UTC stamps: the Unix time at the monotonic clock's zero.
        stamp_epoch_s=time.time() - clock.now_s(),
        connect_timeout_s=args.connect_timeout,
    )
    # A signal ends the step in progress, then the safe exit runs.
    with stop_on_signals() as stopped:
        agent = Agent(options, clock)
        try:
            with agent:
                agent.run(stopped, duration_s=args.duration or None)
        except PnavError:
            raise
        except Exception as error:  # a fault of the agent's own: the safe exit ran (with), say it in one line
            print(f"pnav agent: error: {type(error).__name__}: {error}", file=sys.stderr, flush=True)
            return 1
    if not args.quiet:
        print(f"pnav agent: stopped after {agent.status.steps} steps; {agent.status.line()}", file=sys.stderr)
    return 0
