"""`pnav ros2 config|record`: the ROS 2 bus without a ROS 2 installation (docs/ros.md).

pnav ros2 config --interface eth0 --peer 192.168.1.20      the Cyclone DDS configuration of a robot
pnav ros2 config --loopback                                 this computer only (ROS_LOCALHOST_ONLY)
pnav ros2 record live.mcap [--topic /scan ...] [--duration S]  live traffic into an MCAP bag
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from pnav.errors import PnavError

RECORD_POLL_S = 0.01


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "ros2",
        help="ROS 2 over DDS (cyclonedds): the Cyclone configuration, live traffic into an MCAP bag",
        description="Tools for the ROS 2 bus that need no ROS 2 installation, only `pip install "
        "'pnav[ros2]'`. The domain is ROS_DOMAIN_ID, the configuration CYCLONEDDS_URI, unless given.",
    )
    commands = parser.add_subparsers(dest="ros2_command", metavar="COMMAND", required=True)
    config = commands.add_parser(
        "config",
        help="print a Cyclone DDS configuration (for CYCLONEDDS_URI, shared with Nav2's rmw_cyclonedds)",
        description="Print the Cyclone DDS XML for a robot's network: the interface to use, the peers to "
        "discover by unicast (multicast is then off), or --loopback for this computer alone.",
    )
    config.add_argument("--loopback", action="store_true", help="127.0.0.1 only, no multicast")
    config.add_argument("--interface", metavar="NAME|ADDRESS", help="the network interface (e.g. eth0)")
    config.add_argument(
        "--peer", action="append", default=[], metavar="ADDRESS", help="a peer's address (repeatable)"
    )
    config.add_argument("--lease", type=float, metavar="S", help="how long a silent participant is kept")
    config.set_defaults(handler=run_config)
    record = commands.add_parser(
        "record",
        help="record live ROS 2 topics into an MCAP bag (as `ros2 bag record` would)",
        description="Every ROS 2 topic of a type pnav knows that appears on the bus (or those named with "
        "--topic), stored as it comes off the wire, until SIGINT/SIGTERM or --duration.",
    )
    record.add_argument("bag", type=Path, help="the new bag folder")
    record.add_argument(
        "--topic", action="append", metavar="NAME", help="record only this topic (repeatable)"
    )
    record.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds")
    record.add_argument(
        "--domain", type=int, metavar="ID", help="the ROS domain (default ROS_DOMAIN_ID or 0)"
    )
    record.add_argument(
        "--config",
        metavar="FILE|loopback",
        help="a Cyclone DDS configuration file, or loopback (default CYCLONEDDS_URI)",
    )
    record.set_defaults(handler=run_record)


def run_config(args: argparse.Namespace) -> int:
    from pnav.ros.ros2 import require_cyclonedds

    require_cyclonedds()
    from pnav.ros.ros2.dds import DdsConfig

    if args.lease is not None and args.lease <= 0:
        raise PnavError(f"--lease {args.lease} is not positive", "give seconds, e.g. 10")
    if args.loopback:
        if args.interface or args.peer:
            raise PnavError("--loopback takes no --interface or --peer", "give one or the other")
        config = DdsConfig.loopback(lease_s=args.lease)
    else:
        interfaces = (args.interface,) if args.interface else ()
        config = DdsConfig(
            interfaces=interfaces, peers=tuple(args.peer), multicast=not args.peer, lease_s=args.lease
        )
    print(config.xml())
    return 0


def run_record(args: argparse.Namespace) -> int:
    from pnav.ros.ros2 import require_cyclonedds

    require_cyclonedds()
    from pnav.ros.ros2.capture import Ros2Capture
    from pnav.ros.ros2.dds import DdsConfig, Participant

    if args.duration < 0:
        raise PnavError(f"--duration {args.duration} is negative", "give seconds, or 0 for no limit")
    participant = Participant(DdsConfig.choose(args.domain, args.config or ""))
    stop = False

    def request_stop(signum: int, frame: Any) -> None:
        nonlocal stop
        stop = True

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Ros2Capture(participant, args.bag, args.topic) as capture:
            end = time.monotonic() + args.duration if args.duration else None
            while not stop and (end is None or time.monotonic() < end):
                capture.poll()
                time.sleep(RECORD_POLL_S)
            capture.poll()
            counts = dict(capture.counts)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        participant.close()
    for topic, count in sorted(counts.items()):
        print(f"{topic}: {count} messages", file=sys.stderr)
    return 0
