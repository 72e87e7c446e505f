"""SetParameters over DDS: the client retries until the node confirms and reports every refusal and
silence; the server refuses what rclcpp refuses. Client and server are separate DDS participants on the
test's own loopback domain."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator

import pytest

pytest.importorskip("cyclonedds")

from pnav.ros.ros2.dds import DdsConfig, Participant
from pnav.ros.ros2.parameters import (
    Outcome,
    ParameterReport,
    ParameterServer,
    SetParametersClient,
    get_parameters,
)

SPIN_TIMEOUT_S = 20.0


@pytest.fixture
def agent_side(dds_config: DdsConfig) -> Iterator[Participant]:
    participant = Participant(dds_config)
    yield participant
    participant.close()


@pytest.fixture
def robot_side(dds_config: DdsConfig) -> Iterator[Participant]:
    participant = Participant(dds_config)
    yield participant
    participant.close()


def spin(
    client: SetParametersClient,
    servers: list[ParameterServer],
    until: Callable[[list[ParameterReport]], bool],
    timeout_s: float = SPIN_TIMEOUT_S,
) -> list[ParameterReport]:
    """Runs the client's and the servers' loops until `until(reports)` holds (bounded in time)."""
    reports: list[ParameterReport] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        reports += client.service(time.monotonic())
        for server in servers:
            server.service()
        if until(reports):
            return reports
        time.sleep(0.002)
    raise AssertionError(f"condition not met within {timeout_s} s; reports: {[r.line() for r in reports]}")


def amcl(participant: Participant, **kwargs: object) -> ParameterServer:
    return ParameterServer(participant, "/amcl", {"max_particles": 2000, "max_beams": 60}, **kwargs)  # type: ignore[arg-type]


def test_set_is_confirmed_and_read_back(agent_side: Participant, robot_side: Participant) -> None:
    """GIVEN a node /amcl serving max_particles=2000 and max_beams=60 WHEN the client wants 500 and 30
    THEN the node holds both, the client reports each as set only after the reply, and GetParameters (a
    second path) reads back 500 and 30."""
    server = amcl(robot_side)
    client = SetParametersClient(agent_side, "/amcl")
    client.want({"max_particles": 500, "max_beams": 30})
    assert client.pending() == {"max_particles": 500, "max_beams": 30}
    reports = spin(client, [server], lambda r: sum(x.outcome is Outcome.SET for x in r) == 2)
    assert {(r.name, r.value) for r in reports if r.outcome is Outcome.SET} == {
        ("max_particles", 500),
        ("max_beams", 30),
    }
    assert server.values == {"max_particles": 500, "max_beams": 30}
    assert client.pending() == {} and all(status.done for status in client.parameters.values())
    with serving([server]):
        answers = get_parameters(agent_side, "/amcl", ["max_particles", "max_beams", "nope"])
    assert answers == {"max_particles": 500, "max_beams": 30, "nope": None}


@contextlib.contextmanager
def serving(servers: list[ParameterServer]) -> Iterator[None]:
    """The servers' loops in a thread while the body runs (a node spinning beside a blocking caller)."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.is_set():
            for server in servers:
                server.service()
            stop.wait(0.002)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5.0)


def test_wrong_type_is_refused_reported_and_retried(agent_side: Participant, robot_side: Participant) -> None:
    """GIVEN /amcl whose max_particles is an integer WHEN the client wants 500.0 (a double) THEN the node
    refuses with rclcpp's reason, the client reports the refusal, sends again with growing intervals and
    never calls it set; WHEN it then wants the integer 500 THEN it is set."""
    server = amcl(robot_side)
    client = SetParametersClient(agent_side, "/amcl", retry_s=0.05, max_retry_s=0.2)
    client.want({"max_particles": 500.0})
    reports = spin(client, [server], lambda r: sum(x.outcome is Outcome.REFUSED for x in r) >= 3)
    refused = [r for r in reports if r.outcome is Outcome.REFUSED]
    assert "is of type {integer}, setting it to {double} is not allowed" in refused[0].reason
    assert [r.attempt for r in refused[:3]] == [1, 2, 3]
    assert "refused" in refused[0].line() and "will retry" in refused[0].line()
    assert server.values["max_particles"] == 2000 and client.pending() == {"max_particles": 500.0}
    assert server.requests_seen >= 3
    client.want({"max_particles": 500})
    spin(client, [server], lambda r: any(x.outcome is Outcome.SET for x in r))
    assert server.values["max_particles"] == 500


def test_a_refusing_hook_is_reported(agent_side: Participant, robot_side: Participant) -> None:
    """GIVEN a node whose parameter callback refuses values below its min_particles WHEN the client wants
    too few particles THEN the node's reason reaches the report and the node keeps its value."""
    server = ParameterServer(
        robot_side,
        "/amcl",
        {"max_particles": 2000, "min_particles": 500},
        on_set=lambda name, value: (
            "max_particles below min_particles" if name == "max_particles" and value < 500 else None  # type: ignore[operator]
        ),
    )
    client = SetParametersClient(agent_side, "/amcl")
    client.want({"max_particles": 100})
    reports = spin(client, [server], lambda r: any(x.outcome is Outcome.REFUSED for x in r))
    assert reports[-1].reason == "max_particles below min_particles"
    assert server.values["max_particles"] == 2000


def test_a_silent_node_is_reported_unanswered_and_retried(
    agent_side: Participant, robot_side: Participant
) -> None:
    """GIVEN a node whose service takes requests and never replies WHEN the client sets a parameter THEN
    each call is reported unanswered after the timeout and sent again (the node sees several requests),
    nothing is called set; WHEN the node starts answering THEN the value is set."""
    silent = amcl(robot_side, answer=False)
    client = SetParametersClient(agent_side, "/amcl", timeout_s=0.2, retry_s=0.05, max_retry_s=0.1)
    client.want({"max_particles": 800})
    reports = spin(client, [silent], lambda r: sum(x.outcome is Outcome.UNANSWERED for x in r) >= 3)
    assert all(r.outcome is Outcome.UNANSWERED for r in reports)
    assert "no reply within 0.2 s" in reports[0].reason
    assert silent.requests_seen >= 3 and client.pending() == {"max_particles": 800}
    silent.answer = True
    spin(client, [silent], lambda r: any(x.outcome is Outcome.SET for x in r))
    assert silent.values["max_particles"] == 800


def test_no_server_is_reported_once_and_set_when_it_appears(
    agent_side: Participant, robot_side: Participant
) -> None:
    """GIVEN no controller_server on the bus WHEN the client sets controller_frequency THEN it waits for
    discovery, reports the service unavailable once it has not appeared for the timeout, sends nothing;
    WHEN the node appears THEN the value is set."""
    client = SetParametersClient(agent_side, "/controller_server", timeout_s=0.3, retry_s=0.05)
    client.want({"controller_frequency": 10.0})
    start = time.monotonic()
    assert client.service(start) == []  # not yet: discovery may still find it
    reports = spin(client, [], lambda r: bool(r))
    assert [r.outcome for r in reports] == [Outcome.UNAVAILABLE]
    assert time.monotonic() - start >= 0.3
    assert "no /controller_server/set_parameters server on the bus after" in reports[0].reason
    for _ in range(20):
        assert client.service(time.monotonic()) == []
    assert client.requests_sent == 0
    server = ParameterServer(robot_side, "/controller_server", {"controller_frequency": 20.0})
    spin(client, [server], lambda r: any(x.outcome is Outcome.SET for x in r))
    assert server.values["controller_frequency"] == 10.0
