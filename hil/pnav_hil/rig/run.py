"""One rig run with the agent in the loop: `pnav rig`, and what the experiment calls.

    run = run_rig(RigConfig("turtlebot_waffle", "turtlebot3", "pnav", loops=1, seed=1), Path("out"))
    run.bag, run.rrd            # the agent's recording (out/agent-bag, out/agent.rrd)
    run.scans, run.loops, ...   # the rig's ground truth (out/rig.json)

Lock-step (the default): the agent is pnav.agent.runtime.Agent in this process, unchanged; only its clock
(a ClockDoor onto the RigClock) and its inputs (the robot's channel) are the rig's. It opens the board's
pty, the drives' bus (python-can `virtual` in this process, see docs/rig.md for why not the slcan pty),
the virtual Jetson's sysfs tree (virtual:ROOT) and takes the Jetson's tegrastats lines in-process.

Real time (--realtime): the agent is `pnav agent` in its own process, as on a robot: the board's pty, the
virtual slcan adapter's pty, virtual:ROOT, the tegrastats lines on a FIFO and `sim:SOCKET` inputs; the
rig steps its parts paced to the wall clock and stops the agent with SIGTERM when the loops are done.

On ROS (ros=RosBus: `pnav rig --ros1`, `--ros2`): real time, with the robot's inputs on a ROS bus instead
of the socket (pnav_hil.rig.ros_bridge: a private roscore, or a loopback DDS domain of the rig's own) and
the agent as `pnav agent --ros1` / `--ros2`; the bus's record goes to out/ros.json.

The pNav policies need the trained power predictor: without --model one is trained once per profile from
the virtual robot's profiling run (pnav_sim.profiling, pnav.agent.training) and kept under the build
folder.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from pnav.errors import PnavError
from pnav.profile import load_profile
from pnav_hil.paths import build_dir
from pnav_hil.rig.assembly import Rig, RigConfig, load_world
from pnav_hil.rig.clock import DoorKeeper
from pnav_hil.rig.result import RigRun
from pnav_hil.rig.ros_bridge import RosBus

BAG = Path("agent-bag")
RRD = Path("agent.rrd")
AGENT_LOG = Path("agent.log")
ROS_FILE = Path("ros.json")
COORDINATED = ("pnav", "pnav+udvfs")
# Real time: how long the agent may take for its safe exit after SIGTERM before it is killed.
STOP_TIMEOUT_S = 30.0
MODEL_SEED = 0


def power_model_for(profile_name: str, cache: Path | None = None) -> Path:
    """The trained power predictor of a profile: cached under build/rig/models, trained on first use from
    the virtual robot's profiling run (about 15 s for the TurtleBot)."""
    from pnav.agent.training import train
    from pnav_sim.profiling import run_profiling

    profile = load_profile(profile_name)
    digest = hashlib.sha256(profile.path.read_bytes()).hexdigest()[:12]
    folder = cache or build_dir() / "rig" / "models"
    path = folder / f"power-model-{profile.name}-{digest}-seed{MODEL_SEED}.json"
    if path.is_file():
        return path
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="pnav-rig-model-") as scratch:
        summary = run_profiling(profile, Path(scratch) / "bag", seed=MODEL_SEED)
        result = train([summary.bag], profile)
        staged = result.model.save(Path(scratch) / path.name)
        os.replace(staged, path)  # atomic: two runs training at once leave one whole file
    return path


def check_out(out: Path) -> None:
    """The run's folder: made if missing; one that holds a run already is refused (bags are never
    overwritten)."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".pnav-rig-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as error:
        raise PnavError(
            f"cannot write to --out {out} ({error.strerror})", "give a writable folder"
        ) from error
    for name in (BAG, RRD):
        if (out / name).exists():
            raise PnavError(f"{out / name} exists from an earlier run", "give a new or empty --out folder")


def collect(rig: Rig, *, bag: Path | None, rrd: Path | None, agent_error: str) -> RigRun:
    """The run's result from the rig's ground truth."""
    truth = rig.robot.truth
    board: dict[str, Any] = {}
    if rig.board is not None and rig.board.running:
        stats = rig.board.stats()
        board = {
            "resets": stats.resets,
            "rx_bytes": stats.rx_bytes,
            "tx_bytes": stats.tx_bytes,
            "rx_lost": stats.rx_lost,
            "tx_lost": stats.tx_lost,
        }
    return RigRun(
        profile=rig.profile.name,
        world=rig.config.world,
        policy=rig.config.policy,
        seed=rig.config.seed,
        loops_requested=rig.config.loops,
        realtime=rig.config.realtime,
        simavr=rig.config.simavr,
        waypoints=list(rig.robot.goals),
        bag=bag,
        rrd=rrd,
        end_s=rig.clock.now_s(),
        stop_reason=rig.stop_reason or "the agent stopped",
        agent_error=agent_error,
        scans=list(truth.scans),
        loops=list(truth.loops),
        jetson=list(truth.jetson),
        rails=list(rig.rail_truth),
        settings=list(rig.robot.channel.applied),
        faults=list(rig.faults.records),
        board=board,
    )


def run_rig(
    config: RigConfig,
    out: Path,
    *,
    power_model: Path | None = None,
    observe: Callable[[Any], None] | None = None,
    ros: RosBus | None = None,
) -> RigRun:
    """Runs the agent in the rig until the loops are done (or the time limit); writes out/rig.json.
    observe (lock-step): called with the Agent after its run, before its safe exit (a test looks at it).
    ros: the robot on that ROS bus, the agent reading it (real time; also writes out/ros.json)."""
    out = Path(out)
    if ros is not None and observe is not None:
        raise PnavError("observe needs the agent in this process (lock-step)", "leave out ros, or observe")
    load_profile(config.profile)  # a bad profile or world is one line before anything starts
    load_world(config.world, config.waypoints)
    check_out(out)
    model = power_model
    if model is None and config.policy in COORDINATED:
        model = power_model_for(config.profile)
    work = Path(tempfile.mkdtemp(prefix="pnav-rig-"))  # short: a Unix socket path has 108 bytes
    try:
        if config.realtime or ros is not None:
            run = run_realtime(config, out, work, model, ros)
        else:
            run = run_lockstep(config, out, work, model, observe)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    run.write(out)
    return run


def run_lockstep(
    config: RigConfig,
    out: Path,
    work: Path,
    model: Path | None,
    observe: Callable[[Any], None] | None = None,
) -> RigRun:
    from pnav.agent.runtime import Agent, AgentOptions

    with Rig(config, work) as rig:
        rig.start()
        keeper = DoorKeeper(rig.clock)
        door = keeper.start()
        options = AgentOptions(
            profile=rig.profile,
            board=rig.board_port or "none",
            can=rig.can_spec,
            dvfs=rig.dvfs_spec,
            policy=config.policy,
            inputs=rig.inputs,
            jetson="tegrastats-stream",
            record=out / BAG,
            rrd=out / RRD,
            quiet=True,
            power_model=model,
            lockstep=True,
        )
        agent_error = ""
        try:
            agent = Agent(options, door, attach_board=rig.agent_link.attach)

            def feed(line: str) -> None:
                if agent.jetson is not None:  # before the agent opened its source nobody reads the lines
                    agent.feed_tegrastats(line)

            rig.tegrastats_sink = feed
            with agent:
                agent.run(rig.stop.is_set)
                if observe is not None:
                    observe(agent)
        except Exception as error:  # the agent's own fault: its safe exit ran; the run says why it ended
            agent_error = f"{type(error).__name__}: {error}"
        finally:
            keeper.close()
        if keeper.error is not None and not agent_error:
            agent_error = f"the rig failed: {keeper.error}"
        return collect(rig, bag=BAG, rrd=RRD, agent_error=agent_error)


class FifoWriter:
    """Lines into a FIFO for a reader that may come and go (tegrastats's stream to the agent): lines with
    no reader, or that do not fit the pipe, are dropped and counted, never waited for."""

    def __init__(self, path: Path) -> None:
        self.path = path
        os.mkfifo(path)
        self._fd: int | None = None
        self.written = 0
        self.dropped = 0

    def write(self, line: str) -> None:
        if self._fd is None:
            try:
                self._fd = os.open(self.path, os.O_WRONLY | os.O_NONBLOCK)
            except OSError as error:
                if error.errno != errno.ENXIO:  # ENXIO: no reader yet
                    raise
                self.dropped += 1
                return
        try:
            os.write(self._fd, (line + "\n").encode("ascii"))  # under PIPE_BUF: written whole or not at all
            self.written += 1
        except BlockingIOError:
            self.dropped += 1
        except BrokenPipeError:
            self.close()
            self.dropped += 1

    def close(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.close(self._fd)
            self._fd = None


def agent_command(
    config: RigConfig, rig: Rig, work: Path, out: Path, model: Path | None, inputs: list[str]
) -> list[str]:
    argv = [sys.executable, "-m", "pnav", "agent", "--profile", str(rig.profile.path)]
    argv += ["--board", rig.board_port or "none", "--can", rig.can_spec, "--dvfs", rig.dvfs_spec]
    argv += ["--policy", config.policy, *inputs]
    argv += ["--jetson", f"tegrastats-stream:{work / 'tegrastats'}"]
    argv += ["--record", str(out / BAG), "--rrd", str(out / RRD), "--quiet"]
    if model is not None:
        argv += ["--model", str(model)]
    return argv


def run_realtime(
    config: RigConfig, out: Path, work: Path, model: Path | None, ros: RosBus | None = None
) -> RigRun:
    from pnav_hil.rig.ros_bridge import RobotOnBus, open_bridge
    from pnav_sim.robot.server import InputServer

    config = replace(config, realtime=True)
    with Rig(config, work) as rig:
        rig.start()
        fifo = FifoWriter(work / "tegrastats")
        rig.tegrastats_sink = fifo.write
        start_s = time.monotonic()  # the robot's time zero on the machine's (and the agent's) clock
        feed: InputServer | RobotOnBus
        if ros is None:
            feed = InputServer(rig.robot.channel, work / "inputs.sock", rig.clock.now_s, offset_s=start_s)
            inputs = ["--inputs", f"sim:{work / 'inputs.sock'}"]
            env: dict[str, str] | None = None
        else:
            feed = open_bridge(ros, rig.robot.channel, rig.clock.now_s, offset_s=start_s, work=work)
        agent_error = ""
        try:
            feed.start()
            if isinstance(feed, RobotOnBus):
                inputs, env = feed.agent_inputs(), feed.agent_environment()
                print(f"pnav rig: the robot is on {feed.where()}", file=sys.stderr, flush=True)
            with (out / AGENT_LOG).open("w") as log:
                agent = subprocess.Popen(
                    agent_command(config, rig, work, out, model, inputs),
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                )
                try:
                    stop_deadline: float | None = None
                    while agent.poll() is None:
                        if rig.stop.is_set() and stop_deadline is None:
                            agent.send_signal(signal.SIGTERM)  # its safe exit needs the rig going on
                            stop_deadline = time.monotonic() + STOP_TIMEOUT_S
                        if stop_deadline is not None and time.monotonic() > stop_deadline:
                            agent.kill()
                            agent_error = f"the agent did not stop within {STOP_TIMEOUT_S:g} s of SIGTERM"
                            break
                        delay_s = start_s + (rig.clock.steps + 1) * rig.clock.step_s - time.monotonic()
                        if delay_s > 0:
                            time.sleep(delay_s)
                        rig.clock.step()
                finally:
                    if agent.poll() is None:
                        agent.kill()
                    agent.wait()
        finally:
            feed.close()
            fifo.close()
            if isinstance(feed, RobotOnBus):
                (out / ROS_FILE).write_text(json.dumps(feed.report(), indent=1, sort_keys=True) + "\n")
        code = agent.returncode
        if not agent_error and (code != 0 or not rig.stop.is_set()):
            lines = (out / AGENT_LOG).read_text().strip().splitlines()
            agent_error = f"pnav agent exited with {code}: {lines[-1] if lines else 'no message'}"
        if feed.error is not None and not agent_error:
            what = "the inputs server" if ros is None else f"the robot on {ros.generation}"
            agent_error = f"{what} failed: {feed.error}"
        return collect(rig, bag=BAG, rrd=RRD, agent_error=agent_error)
