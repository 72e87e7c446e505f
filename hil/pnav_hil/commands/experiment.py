"""`pnav experiment`: the paper's evaluation in the rig. The four testing cases (SP, SP+uDVFS, pNav+uDVFS,
pNav) drive the same waypoint loop on the same seed, each with `pnav agent`'s code in the loop; the
paper's tables (power per rail, task latency, loop finish time, localization error, TTC, the predictor's
accuracy) are written to DIR/report.md and report.json with PNG figures, each figure beside the paper's."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from pnav.errors import PnavError

DESCRIPTION = __doc__.split(". ", 1)[1] if __doc__ else ""
DEFAULT_SEED = 1
MAX_SECONDS = 36000.0


def _count(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None


def _seed(text: str) -> int:
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if not 0 <= seed < 2**32:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number 0 .. 2^32-1")
    return seed


def register(subparsers: Any) -> None:
    from pnav_hil.experiment.cases import DEFAULT_CASES
    from pnav_hil.experiment.faults import FAULT_NAMES

    parser = subparsers.add_parser(
        "experiment",
        help="run the paper's four testing cases in the rig and write its tables (report.md, report.json)",
        description=DESCRIPTION,
    )
    parser.add_argument(
        "--cases", default=DEFAULT_CASES, help=f"comma-separated cases (default: {DEFAULT_CASES})"
    )
    parser.add_argument("--loops", type=_count, default=5, help="loops of the waypoints per case (default 5)")
    parser.add_argument(
        "--world",
        default="turtlebot3",
        metavar="WORLD",
        help="a built-in world (turtlebot3, office, warehouse) or a ROS map YAML (default turtlebot3)",
    )
    parser.add_argument(
        "--profile",
        metavar="NAME",
        help="robot profile (default: turtlebot_waffle in turtlebot3 and maps, donkey in office/warehouse)",
    )
    parser.add_argument(
        "--waypoints",
        type=Path,
        metavar="FILE",
        help="the loop, one `x y` (m, map frame) per line; default: the world's loop, or for a map "
        "one chosen through its free space (written to the report)",
    )
    parser.add_argument(
        "--seed", type=_seed, default=DEFAULT_SEED, help=f"seed of every case (default {DEFAULT_SEED})"
    )
    parser.add_argument(
        "--fault", choices=FAULT_NAMES, metavar="NAME", help=f"inject a fault: {', '.join(FAULT_NAMES)}"
    )
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="output folder (default: pnav-experiment-WORLD)"
    )
    parser.add_argument(
        "--max-seconds",
        type=float,
        metavar="S",
        help="each case's time limit in simulated s (default: the rig's, from the loop's length)",
    )
    parser.add_argument(
        "--jobs", type=_count, default=1, help="cases run at once, each in its own process (default 1)"
    )
    parser.add_argument("--json", action="store_true", help="print report.json instead of the table")
    parser.set_defaults(handler=_run)


def options_from(args: argparse.Namespace) -> Any:
    """The checked options of a command line; PnavError for anything wrong, before any work."""
    from pnav_hil.experiment.cases import parse_cases
    from pnav_hil.experiment.faults import fault_named
    from pnav_hil.experiment.runner import ExperimentOptions, check_jobs, check_loops, prepare_out_dir
    from pnav_hil.experiment.worlds import resolve_world

    cases = parse_cases(args.cases)
    loops = check_loops(args.loops)
    jobs = check_jobs(args.jobs)
    if args.max_seconds is not None and not 0 < args.max_seconds <= MAX_SECONDS:
        raise PnavError(
            f"--max-seconds {args.max_seconds:g} is out of range", f"give 0 < S <= {MAX_SECONDS:g}"
        )
    world = resolve_world(args.world, profile=args.profile, waypoints_file=args.waypoints)
    fault = None if args.fault is None else fault_named(args.fault)
    out_dir = args.out if args.out is not None else Path(f"pnav-experiment-{world.name}")
    prepare_out_dir(out_dir, cases)
    command = "pnav experiment " + " ".join(
        shlex.quote(part)
        for part in (
            f"--cases={','.join(case.name for case in cases)}",
            f"--loops={loops}",
            f"--world={args.world}",
            *([f"--profile={args.profile}"] if args.profile else []),
            *([f"--waypoints={args.waypoints}"] if args.waypoints else []),
            f"--seed={args.seed}",
            *([f"--fault={args.fault}"] if args.fault else []),
            *([f"--max-seconds={args.max_seconds:g}"] if args.max_seconds else []),
        )
    )
    return ExperimentOptions(
        cases, loops, world, args.seed, out_dir, fault, command, max_seconds=args.max_seconds, jobs=jobs
    )


def _run(args: argparse.Namespace) -> int:
    from pnav_hil.experiment.report import json_text
    from pnav_hil.experiment.runner import run_experiment, summary

    options = options_from(args)
    result = run_experiment(options, progress=lambda line: print(line, file=sys.stderr))
    if args.json:
        print(json_text(result.report), end="")
    else:
        print(summary(result))
        print(f"\nreport: {options.out_dir / 'report.md'} (and report.json, figures/)")
    return 0


__all__ = ["PnavError", "register"]
