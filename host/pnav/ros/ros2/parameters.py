"""ROS 2 parameters over DDS: rcl_interfaces' SetParameters and GetParameters services as rmw_cyclonedds
calls them, a client that retries until a node confirms, and a server that serves a node's parameters.

On the wire (rmw_cyclonedds_cpp rmw_node.cpp): the client writes `rq/<node>/set_parametersRequest` and
reads `rr/<node>/set_parametersReply`, both reliable, volatile, keep last 10; each sample starts with the
request header (the client's 64-bit id, the request's sequence number) which the reply repeats, so a client
takes only the replies to its own requests. Client and server put `clientid=...;` / `serviceid=...;` in the
USER_DATA of both their endpoints: a client calls the service available once its request writer meets a
request reader and its reply reader a reply writer of the same service id, and a server answers once its
reply writer has met the reader of the client that asked (else the reply would be lost).

The client never takes a value as set before the node says so: a call that is refused (the node's reason
is reported) or unanswered (no reply within `timeout_s`, or no server at all) is reported and sent again,
`retry_s` after the first failure, doubling up to `max_retry_s`, until the node confirms. A service not on
the bus is waited for (discovery takes a moment) and reported once it has not appeared for `timeout_s`.
"""

from __future__ import annotations

import enum
import itertools
import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from pnav.errors import PnavError
from pnav.ros.ros2 import msgs
from pnav.ros.ros2.dds import (
    SERVICES,
    Participant,
    Reader,
    Writer,
    reply_topic,
    request_topic,
    user_data_value,
    wait_until,
)

ParameterScalar = bool | int | float | str
DEFAULT_TIMEOUT_S = 1.0
DEFAULT_RETRY_S = 0.5
DEFAULT_MAX_RETRY_S = 8.0
REPLY_WAIT_S = 1.0  # how long a server keeps a reply for a client whose reply reader it has not met yet
TYPE_NAMES = {
    msgs.ParameterType.PARAMETER_NOT_SET: "not set",
    msgs.ParameterType.PARAMETER_BOOL: "bool",
    msgs.ParameterType.PARAMETER_INTEGER: "integer",
    msgs.ParameterType.PARAMETER_DOUBLE: "double",
    msgs.ParameterType.PARAMETER_STRING: "string",
}


def to_parameter_value(value: ParameterScalar) -> msgs.ParameterValue:
    if isinstance(value, bool):
        return msgs.ParameterValue(type=msgs.ParameterType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int):
        return msgs.ParameterValue(type=msgs.ParameterType.PARAMETER_INTEGER, integer_value=value)
    if isinstance(value, float):
        return msgs.ParameterValue(type=msgs.ParameterType.PARAMETER_DOUBLE, double_value=value)
    return msgs.ParameterValue(type=msgs.ParameterType.PARAMETER_STRING, string_value=value)


def from_parameter_value(value: msgs.ParameterValue) -> ParameterScalar | None:
    """The value of a scalar parameter (None: not set, or an array type this module does not use)."""
    kind = value.type
    if kind == msgs.ParameterType.PARAMETER_BOOL:
        return bool(value.bool_value)
    if kind == msgs.ParameterType.PARAMETER_INTEGER:
        return int(value.integer_value)
    if kind == msgs.ParameterType.PARAMETER_DOUBLE:
        return float(value.double_value)
    if kind == msgs.ParameterType.PARAMETER_STRING:
        return str(value.string_value)
    return None


def type_name(value: ParameterScalar) -> str:
    return TYPE_NAMES[to_parameter_value(value).type]


def endpoint_id() -> str:
    """A client or service id in rmw_cyclonedds' form (16 bytes, hex, dotted)."""
    return ".".join(f"{byte:x}" for byte in os.urandom(16))


def service_name(node: str, service: str) -> str:
    return f"{node.rstrip('/')}/{service}"


class Outcome(str, enum.Enum):
    SET = "set"  # the node confirmed the value
    REFUSED = "refused"  # the node answered that it did not take it
    UNANSWERED = "unanswered"  # no reply in time
    UNAVAILABLE = "unavailable"  # no server of the service on the bus


@dataclass(frozen=True)
class ParameterReport:
    """What became of a parameter the client wanted set."""

    stamp_s: float
    node: str
    name: str
    value: ParameterScalar
    outcome: Outcome
    reason: str = ""
    attempt: int = 1

    def line(self) -> str:
        text = f"{self.node} {self.name}={self.value!r}: {self.outcome.value}"
        if self.reason:
            text += f" ({self.reason})"
        if self.outcome is not Outcome.SET:
            text += f"; attempt {self.attempt}, will retry"
        return text


@dataclass
class ParameterStatus:
    """One parameter as the client knows it: the value wanted, the last value the node confirmed."""

    name: str
    wanted: ParameterScalar
    confirmed: ParameterScalar | None = None
    failures: int = 0
    last_report: ParameterReport | None = None

    @property
    def done(self) -> bool:
        return (
            self.confirmed is not None
            and type(self.confirmed) is type(self.wanted)
            and self.confirmed == self.wanted
        )


@dataclass
class _Outstanding:
    seq: int
    sent_s: float
    values: dict[str, ParameterScalar]


class SetParametersClient:
    """Sets parameters of one ROS 2 node (its `<node>/set_parameters` service), retrying until confirmed.

    `want(values)` states the values; `service(now_s)` (non-blocking, called from the owner's loop) reads
    replies, sends what is still unconfirmed and returns a report per parameter whose state changed.
    """

    def __init__(
        self,
        participant: Participant,
        node: str,
        *,
        timeout_s: float = DEFAULT_TIMEOUT_S,
        retry_s: float = DEFAULT_RETRY_S,
        max_retry_s: float = DEFAULT_MAX_RETRY_S,
    ) -> None:
        self.node = node
        self.service_name = service_name(node, "set_parameters")
        self.timeout_s = timeout_s
        self.retry_s = retry_s
        self.max_retry_s = max_retry_s
        self.client_id = endpoint_id()
        user_data = f"clientid={self.client_id};"
        self._requests: Writer[msgs.SetParametersRequest] = participant.writer(
            request_topic(self.service_name), msgs.SetParametersRequest, SERVICES, user_data
        )
        self._replies: Reader[msgs.SetParametersResponse] = participant.reader(
            reply_topic(self.service_name), msgs.SetParametersResponse, SERVICES, user_data
        )
        self._guid = self._requests.instance_handle()
        self._seq = itertools.count(1)
        self.parameters: dict[str, ParameterStatus] = {}
        self._outstanding: _Outstanding | None = None
        self._next_send_s = -float("inf")
        self._unavailable_reported = False
        self._unavailable_since_s: float | None = None
        self.requests_sent = 0

    def want(self, values: Mapping[str, ParameterScalar]) -> None:
        for name, value in values.items():
            status = self.parameters.get(name)
            if status is None:
                self.parameters[name] = ParameterStatus(name, value)
            elif status.wanted != value or type(status.wanted) is not type(value):
                status.wanted = value
                status.failures = 0
                self._next_send_s = -float("inf")

    def pending(self) -> dict[str, ParameterScalar]:
        """The wanted values the node has not confirmed."""
        return {name: status.wanted for name, status in self.parameters.items() if not status.done}

    def available(self) -> bool:
        """rmw_cyclonedds' test: a request reader and a reply writer of the same service are matched."""
        readers = self._requests.matched_readers()
        writers = self._replies.matched_writers()
        if not readers or not writers:
            return False
        service_ids = {user_data_value(reader, "serviceid") for reader in readers} - {None}
        if not service_ids:
            return True  # servers that announce no id: matched endpoints are all one can check
        return any(user_data_value(writer, "serviceid") in service_ids for writer in writers)

    def service(self, now_s: float) -> list[ParameterReport]:
        reports = self._take_replies(now_s)
        outstanding = self._outstanding
        if outstanding is not None and now_s - outstanding.sent_s >= self.timeout_s:
            self._outstanding = None
            reports += self._fail(
                now_s, outstanding.values, Outcome.UNANSWERED, f"no reply within {self.timeout_s:g} s"
            )
        pending = self.pending()
        if self._outstanding is None and pending and now_s >= self._next_send_s:
            if not self.available():
                # Discovery takes a moment: a server not found within timeout_s is reported (once).
                if self._unavailable_since_s is None:
                    self._unavailable_since_s = now_s
                waited_s = now_s - self._unavailable_since_s
                if not self._unavailable_reported and waited_s >= self.timeout_s:
                    self._unavailable_reported = True
                    reason = f"no {self.service_name} server on the bus after {waited_s:.1f} s"
                    reports += self._fail(now_s, pending, Outcome.UNAVAILABLE, reason)
            else:
                self._unavailable_since_s = None
                self._send(now_s, pending)
        return reports

    def _send(self, now_s: float, values: dict[str, ParameterScalar]) -> None:
        seq = next(self._seq)
        request = msgs.SetParametersRequest(
            header=msgs.RequestHeader(guid=self._guid, seq=seq),
            parameters=[
                msgs.Parameter(name=name, value=to_parameter_value(value)) for name, value in values.items()
            ],
        )
        self._requests.write(request)
        self.requests_sent += 1
        self._outstanding = _Outstanding(seq, now_s, dict(values))

    def _take_replies(self, now_s: float) -> list[ParameterReport]:
        reports: list[ParameterReport] = []
        for reply, _ in self._replies.take():
            outstanding = self._outstanding
            if reply.header.guid != self._guid or outstanding is None or reply.header.seq != outstanding.seq:
                continue  # another client's reply, or one to a request already given up on
            self._outstanding = None
            self._unavailable_reported = False
            names = list(outstanding.values)
            if len(reply.results) != len(names):
                reports += self._fail(
                    now_s,
                    outstanding.values,
                    Outcome.REFUSED,
                    f"the reply has {len(reply.results)} results for {len(names)} parameters",
                )
                continue
            refused: dict[str, ParameterScalar] = {}
            reasons: dict[str, str] = {}
            for name, result in zip(names, reply.results, strict=True):
                status = self.parameters[name]
                value = outstanding.values[name]
                if result.successful:
                    status.confirmed = value
                    status.failures = 0
                    report = ParameterReport(now_s, self.node, name, value, Outcome.SET, result.reason)
                    status.last_report = report
                    reports.append(report)
                else:
                    refused[name] = value
                    reasons[name] = result.reason or "the node gave no reason"
            for name, value in refused.items():
                reports += self._fail(now_s, {name: value}, Outcome.REFUSED, reasons[name])
        return reports

    def _fail(
        self, now_s: float, values: Mapping[str, ParameterScalar], outcome: Outcome, reason: str
    ) -> list[ParameterReport]:
        reports = []
        for name, value in values.items():
            status = self.parameters[name]
            status.failures += 1
            report = ParameterReport(now_s, self.node, name, value, outcome, reason, status.failures)
            status.last_report = report
            reports.append(report)
        self._next_send_s = now_s + self._backoff_s(values)
        return reports

    def _backoff_s(self, values: Mapping[str, ParameterScalar]) -> float:
        failures = max((self.parameters[name].failures for name in values), default=1)
        return min(self.retry_s * 2.0 ** max(failures - 1, 0), self.max_retry_s)

    def close(self) -> None:
        self._requests.close()
        self._replies.close()


# the server side ---------------------------------------------------------------------------------------

SetHook = Callable[[str, ParameterScalar], str | None]


@dataclass
class _PendingReply:
    client_id: str | None
    deadline_s: float
    reply: msgs.SetParametersResponse | msgs.GetParametersResponse


@dataclass
class ParameterServer:
    """A ROS 2 node's parameters, served over DDS as rclcpp serves them: declared names with a fixed type
    (setting an integer parameter to a double is refused, as rclcpp refuses it), an `on_set` hook that
    may refuse a value by returning the reason (a node's parameter callback) and is told each value taken.

    `answer=False` makes a server that takes requests and never replies (a hung node)."""

    participant: Participant
    node: str
    values: dict[str, ParameterScalar]
    on_set: SetHook | None = None
    answer: bool = True
    clock: Callable[[], float] | None = None
    requests_seen: int = 0
    service_id: str = field(default_factory=endpoint_id)

    def __post_init__(self) -> None:
        user_data = f"serviceid={self.service_id};"
        set_name = service_name(self.node, "set_parameters")
        get_name = service_name(self.node, "get_parameters")
        participant = self.participant
        self._set_requests = participant.reader(
            request_topic(set_name), msgs.SetParametersRequest, SERVICES, user_data
        )
        self._set_replies = participant.writer(
            reply_topic(set_name), msgs.SetParametersResponse, SERVICES, user_data
        )
        self._get_requests = participant.reader(
            request_topic(get_name), msgs.GetParametersRequest, SERVICES, user_data
        )
        self._get_replies = participant.writer(
            reply_topic(get_name), msgs.GetParametersResponse, SERVICES, user_data
        )
        self._pending: list[
            tuple[Writer[msgs.SetParametersResponse] | Writer[msgs.GetParametersResponse], _PendingReply]
        ] = []

    def _now_s(self) -> float:
        return self.clock() if self.clock is not None else time.monotonic()

    @staticmethod
    def _client_of(
        reader: Reader[msgs.SetParametersRequest] | Reader[msgs.GetParametersRequest], handle: int
    ) -> str | None:
        endpoint = reader.matched_writer(handle)
        return None if endpoint is None else user_data_value(endpoint, "clientid")

    def service(self) -> list[tuple[str, ParameterScalar]]:
        """Answers the requests waiting; returns the (name, value) pairs it took, in order."""
        taken: list[tuple[str, ParameterScalar]] = []
        now_s = self._now_s()
        for request, raw in self._set_requests.take():
            self.requests_seen += 1
            if not self.answer:
                continue
            results = []
            for parameter in request.parameters:
                reason = self._set_one(parameter)
                if reason is None:
                    value = from_parameter_value(parameter.value)
                    assert value is not None
                    taken.append((parameter.name, value))
                results.append(msgs.SetParametersResult(successful=reason is None, reason=reason or ""))
            reply = msgs.SetParametersResponse(header=request.header, results=results)
            client = self._client_of(self._set_requests, raw.publication_handle)
            self._pending.append((self._set_replies, _PendingReply(client, now_s + REPLY_WAIT_S, reply)))
        for get_request, raw in self._get_requests.take():
            self.requests_seen += 1
            if not self.answer:
                continue
            values = [
                to_parameter_value(self.values[name]) if name in self.values else msgs.ParameterValue()
                for name in get_request.names
            ]
            get_reply = msgs.GetParametersResponse(header=get_request.header, values=values)
            client = self._client_of(self._get_requests, raw.publication_handle)
            self._pending.append((self._get_replies, _PendingReply(client, now_s + REPLY_WAIT_S, get_reply)))
        self._send_replies(now_s)
        return taken

    def _set_one(self, parameter: msgs.Parameter) -> str | None:
        name = parameter.name
        value = from_parameter_value(parameter.value)
        if name not in self.values:
            return f"parameter '{name}' is not declared by {self.node}"
        if value is None:
            return f"parameter '{name}': value of type {parameter.value.type} is not a scalar"
        current = self.values[name]
        if type(current) is not type(value):
            return (
                f"Wrong parameter type, parameter {{{name}}} is of type {{{type_name(current)}}}, "
                f"setting it to {{{type_name(value)}}} is not allowed."
            )
        if self.on_set is not None:
            refusal = self.on_set(name, value)
            if refusal is not None:
                return refusal
        self.values[name] = value
        return None

    def _send_replies(self, now_s: float) -> None:
        still: list[
            tuple[Writer[msgs.SetParametersResponse] | Writer[msgs.GetParametersResponse], _PendingReply]
        ] = []
        for writer, pending in self._pending:
            met = pending.client_id is None or any(
                user_data_value(reader, "clientid") == pending.client_id
                for reader in writer.matched_readers()
            )
            if met:
                writer.write(pending.reply)  # type: ignore[arg-type]
            elif now_s < pending.deadline_s:
                still.append((writer, pending))
        self._pending = still

    def close(self) -> None:
        for entity in (self._set_requests, self._set_replies, self._get_requests, self._get_replies):
            entity.close()


def get_parameters(
    participant: Participant, node: str, names: list[str], timeout_s: float = 5.0
) -> dict[str, ParameterScalar | None]:
    """Reads parameters of a node through its `get_parameters` service (blocking up to timeout_s): what
    the node holds, asked independently of any set reply."""
    service = service_name(node, "get_parameters")
    client_id = endpoint_id()
    user_data = f"clientid={client_id};"
    requests = participant.writer(request_topic(service), msgs.GetParametersRequest, SERVICES, user_data)
    replies = participant.reader(reply_topic(service), msgs.GetParametersResponse, SERVICES, user_data)
    try:
        if not wait_until(lambda: requests.matched_count() > 0 and replies.matched_count() > 0, timeout_s):
            raise PnavError(f"no {service} server answered within {timeout_s:g} s", "is the node running?")
        guid = requests.instance_handle()
        requests.write(msgs.GetParametersRequest(header=msgs.RequestHeader(guid=guid, seq=1), names=names))
        found: list[msgs.GetParametersResponse] = []

        def replied() -> bool:
            found.extend(reply for reply, _ in replies.take() if reply.header.guid == guid)
            return bool(found)

        if not wait_until(replied, timeout_s):
            raise PnavError(f"{service} did not reply within {timeout_s:g} s", "is the node running?")
        return {
            name: from_parameter_value(value) for name, value in zip(names, found[0].values, strict=False)
        }
    finally:
        requests.close()
        replies.close()
