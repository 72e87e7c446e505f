"""A virtual CiA 402 velocity drive on a canopen LocalNode, stepped by simulated time.

The drive serves pnav.motors.od402's dictionary: the 402 state machine driven by the controlword, profile
velocity mode with the profile acceleration/deceleration (0x6083/0x6084) and quick-stop ramp (0x6085), TPDOs
sent every event-timer period and a heartbeat every 0x1017 ms, both in simulated time (never on threads of
their own, so a lock-step run is deterministic).

The drive watches its master as CiA 301/402 drives do. Heartbeat consumer (0x1016): monitoring of a
producer starts with its first heartbeat; when none arrives within the consumer time, or the drive is put in
NMT STOPPED, the drive sends EMCY 0x8130, records it in 0x603F and its error history, does what the abort
connection option code (0x6007) says (1 fault, 2 disable voltage, 3 quick stop) and changes its NMT state as
the error behaviour (0x1029:1) says. RPDO deadline monitoring (0x1400:5, optional: a drive built with
rpdo_event_timer=False lacks it) faults the drive with EMCY 0x8250 when the host's RPDOs stop. An injected
fault or an overcurrent (0x2310) goes through FAULT REACTION ACTIVE to FAULT and sends an EMCY with the
code; a fault reset (controlword bit 7 rising) clears it. A muted drive is a lost node: it sends nothing and
hears nothing (no RPDOs, no heartbeats). A power cycle loses the settings the master wrote and boots the
drive again.
"""

from __future__ import annotations

import struct
import threading
from dataclasses import dataclass
from typing import Any

import canopen
from canopen.nmt import NMT_STATES

from pnav.motors import od402

SW_NOT_READY = 0x0000
SW_SWITCH_ON_DISABLED = 0x0040
SW_READY_TO_SWITCH_ON = 0x0021
SW_SWITCHED_ON = 0x0023
SW_OPERATION_ENABLED = 0x0027
SW_QUICK_STOP_ACTIVE = 0x0007
SW_FAULT_REACTION_ACTIVE = 0x000F
SW_FAULT = 0x0008
SW_VOLTAGE_ENABLED = 0x0010
SW_REMOTE = 0x0200
SW_TARGET_REACHED = 0x0400

NMT_CODE = {name: code for code, name in NMT_STATES.items()}
ERROR_REGISTER_GENERIC = 0x01
ERROR_REGISTER_COMMUNICATION = 0x10
ENABLED_STATES = (SW_OPERATION_ENABLED, SW_QUICK_STOP_ACTIVE)


@dataclass
class HostLoss:
    """The last time this drive lost a heartbeat it consumes: when it last heard the producer, when it
    noticed, and when its motor was at rest afterwards (None while still turning), in its own time."""

    producer_node_id: int
    last_heard_s: float
    detected_s: float
    stopped_s: float | None = None


class VirtualDrive:
    """One drive: its object dictionary, state machine, velocity loop and CAN timing."""

    def __init__(
        self,
        node_id: int,
        network: canopen.Network,
        *,
        max_motor_rpm: float,
        rated_current_ma: int = 5000,
        overcurrent_factor: float = 3.0,
        rpdo_event_timer: bool = True,
    ) -> None:
        self.node_id = node_id
        self.max_motor_rpm = max_motor_rpm
        self.rated_current_ma = rated_current_ma
        self.overcurrent_ma = overcurrent_factor * rated_current_ma
        self.node = canopen.LocalNode(
            node_id,
            od402.build_od(node_id, rated_current_ma=rated_current_ma, rpdo_event_timer=rpdo_event_timer),
        )
        # The heartbeat is produced in simulated time by step(), not by canopen's real-time thread.
        self.node.nmt.start_heartbeat = self._set_heartbeat_period  # type: ignore[method-assign]
        self.node.nmt.stop_heartbeat = lambda: self._set_heartbeat_period(0)  # type: ignore[method-assign]
        network.add_node(self.node)
        self.node.add_write_callback(self._on_write)  # type: ignore[no-untyped-call]
        self.node.add_read_callback(self._on_read)  # type: ignore[no-untyped-call]
        self._lock = threading.RLock()
        self.statusword = SW_NOT_READY
        self.error_code = 0
        self.velocity_rpm = 0.0
        self.accel_rpm_per_s = 0.0
        self.current_ma = 0.0
        self.muted = False
        # The power stage's DC bus (the board's motors relay): without it the drive talks on but produces
        # no torque; its motor coasts to rest and the statusword clears "voltage enabled".
        self.power_stage_on = True
        self.last_heartbeat_s: float | None = None
        self._controlword = 0
        self._booted = False
        self._heartbeat_period_s = 0.0
        self._next_heartbeat_s = 0.0
        self._tpdo_due_s: dict[int, float] = {}
        self._last_rpdo_s: float | None = None
        self._now_s = 0.0
        self._pdo_dirty = True
        self._rx_callbacks: set[int] = set()
        # Heartbeat consumer: 0x1016 entries by sub-index, and per producer node id its consumer time,
        # when it was last heard (None: not yet, so not yet watched) and whether it is lost.
        self._consumer_entries: dict[int, int] = {}
        self._consumer_time_s: dict[int, float] = {}
        self._producer_heard_s: dict[int, float | None] = {}
        self._producer_lost: set[int] = set()
        self._subscribed_heartbeats: set[int] = set()
        self._nmt_state = "INITIALISING"
        self.host_loss: HostLoss | None = None
        self.host_losses = 0
        self.error_history: list[int] = []  # every error this drive raised, oldest first (as 0x1003 holds)

    # -- object dictionary ----------------------------------------------------------------------------

    def _set_heartbeat_period(self, heartbeat_time_ms: int) -> None:
        self._heartbeat_period_s = heartbeat_time_ms / 1000.0

    @property
    def heartbeat_period_s(self) -> float:
        """The producer heartbeat time the master wrote to 0x1017 (0: none)."""
        return self._heartbeat_period_s

    def _unsigned32(self, index: int) -> int:
        value: int = struct.unpack("<L", self.node.get_data(index, 0))[0]
        return value

    def _signed16(self, index: int) -> int:
        value: int = struct.unpack("<h", self.node.get_data(index, 0))[0]
        return value

    def _unsigned8(self, index: int, subindex: int) -> int:
        value: int = self.node.get_data(index, subindex)[0]
        return value

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self._lock:
            if index == od402.STATUSWORD:
                return self._statusword_now()
            if index == od402.VELOCITY_ACTUAL:
                return round(self.velocity_rpm * od402.VELOCITY_UNITS_PER_RPM)
            if index == od402.CURRENT_ACTUAL:
                return max(-32768, min(32767, round(self.current_ma * 1000.0 / self.rated_current_ma)))
            if index == od402.ERROR_CODE:
                return self.error_code
            if index == od402.ERROR_REGISTER:
                return self._error_register()
            if index == od402.MODES_DISPLAY:
                return self._mode()
        return None

    def _mode(self) -> int:
        data = self.node.data_store.get(od402.MODES_OF_OPERATION, {}).get(0)
        return struct.unpack("b", data)[0] if data else 0

    def _error_register(self) -> int:
        if not self.error_code:
            return 0
        if self.error_code in od402.COMMUNICATION_ERROR_CODES:
            return ERROR_REGISTER_GENERIC | ERROR_REGISTER_COMMUNICATION
        return ERROR_REGISTER_GENERIC

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if index == od402.CONTROLWORD:
            (value,) = struct.unpack("<H", data)
            with self._lock:
                self._apply_controlword(value)
        elif index == od402.CONSUMER_HEARTBEAT_TIME and subindex > 0:
            (entry,) = struct.unpack("<L", data)
            with self._lock:
                self._consumer_entries[subindex] = entry
                self._reload_consumers()
        elif 0x1400 <= index <= 0x1BFF:
            self._pdo_dirty = True

    # -- heartbeat consumer (0x1016) ------------------------------------------------------------------

    def _reload_consumers(self) -> None:
        times_s: dict[int, float] = {}
        for entry in self._consumer_entries.values():
            producer, time_ms = (entry >> 16) & 0xFF, entry & 0xFFFF
            if 1 <= producer <= 127 and time_ms:
                times_s[producer] = time_ms / 1000.0
        for producer in list(self._producer_heard_s):
            if producer not in times_s:
                del self._producer_heard_s[producer]
                self._producer_lost.discard(producer)
        self._consumer_time_s = times_s
        network = self.node.network
        for producer in times_s:
            self._producer_heard_s.setdefault(producer, None)
            if producer not in self._subscribed_heartbeats:
                self._subscribed_heartbeats.add(producer)
                network.subscribe(od402.NMT_HEARTBEAT_BASE + producer, self._on_consumed_heartbeat)

    @property
    def consumer_times_s(self) -> dict[int, float]:
        """The consumer time of each heartbeat producer this drive watches (0x1016), by node id."""
        with self._lock:
            return dict(self._consumer_time_s)

    def _on_consumed_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        producer = can_id - od402.NMT_HEARTBEAT_BASE
        with self._lock:
            if self.muted or producer not in self._consumer_time_s:
                return
            self._producer_heard_s[producer] = self._now_s
            self._producer_lost.discard(producer)

    def _watch_producers(self, now_s: float) -> None:
        for producer, time_s in self._consumer_time_s.items():
            heard_s = self._producer_heard_s.get(producer)
            if heard_s is None or producer in self._producer_lost or now_s - heard_s <= time_s:
                continue
            self._producer_lost.add(producer)
            self.host_loss = HostLoss(producer, heard_s, now_s)
            self.host_losses += 1
            self._communication_error()

    def _communication_error(self) -> None:
        """A consumed heartbeat timed out, or NMT STOPPED was entered: EMCY 0x8130, then 0x6007, 0x1029."""
        action = self._signed16(od402.ABORT_CONNECTION_OPTION)
        if action == od402.ABORT_FAULT and self.statusword not in (SW_FAULT, SW_FAULT_REACTION_ACTIVE):
            self._fault(od402.EMCY_HEARTBEAT)
        else:
            self._raise_error(od402.EMCY_HEARTBEAT)
        if action == od402.ABORT_DISABLE_VOLTAGE and self.statusword in (
            SW_READY_TO_SWITCH_ON,
            SW_SWITCHED_ON,
            SW_OPERATION_ENABLED,
            SW_QUICK_STOP_ACTIVE,
        ):
            self.statusword = SW_SWITCH_ON_DISABLED
        elif action == od402.ABORT_QUICK_STOP:
            if self.statusword == SW_OPERATION_ENABLED:
                self.statusword = SW_QUICK_STOP_ACTIVE
            elif self.statusword in (SW_READY_TO_SWITCH_ON, SW_SWITCHED_ON):
                self.statusword = SW_SWITCH_ON_DISABLED
        behaviour = self._unsigned8(od402.ERROR_BEHAVIOUR, od402.ERROR_BEHAVIOUR_COMMUNICATION)
        if self.node.nmt.state == "OPERATIONAL":
            if behaviour == od402.ERROR_BEHAVIOUR_PRE_OPERATIONAL:
                self.node.nmt.state = "PRE-OPERATIONAL"
            elif behaviour == od402.ERROR_BEHAVIOUR_STOPPED:
                self.node.nmt.state = "STOPPED"

    def _statusword_now(self) -> int:
        word = self.statusword
        if word not in (SW_NOT_READY, SW_FAULT, SW_FAULT_REACTION_ACTIVE) and self.power_stage_on:
            word |= SW_VOLTAGE_ENABLED
        if (
            word == SW_OPERATION_ENABLED | SW_VOLTAGE_ENABLED
            and abs(self.velocity_rpm - self.target_rpm()) < 1.0
        ):
            word |= SW_TARGET_REACHED
        return word | SW_REMOTE

    def target_rpm(self) -> float:
        data = self.node.data_store.get(od402.TARGET_VELOCITY, {}).get(0)
        units = struct.unpack("<l", data)[0] if data else 0
        return max(-self.max_motor_rpm, min(self.max_motor_rpm, units / od402.VELOCITY_UNITS_PER_RPM))

    # -- state machine ----------------------------------------------------------------------------------

    @property
    def state(self) -> str:
        return od402.state_from_statusword(self._statusword_now())

    def _apply_controlword(self, word: int) -> None:
        rising_reset = word & 0x80 and not self._controlword & 0x80
        self._controlword = word
        state = self.statusword
        if state == SW_FAULT:
            if rising_reset:
                self.statusword = SW_SWITCH_ON_DISABLED
                self.error_code = 0
                if not self.muted:
                    self.node.emcy.reset()
            return
        if rising_reset and self.error_code:
            # A reset also clears an error that did not fault the drive (a heartbeat loss it stopped on).
            self.error_code = 0
            if not self.muted:
                self.node.emcy.reset()
        if state in (SW_FAULT_REACTION_ACTIVE, SW_NOT_READY):
            return
        if word & 0x80:
            return
        if not word & 0x02:  # disable voltage
            self.statusword = SW_SWITCH_ON_DISABLED
        elif not word & 0x04:  # quick stop
            if state == SW_OPERATION_ENABLED:
                self.statusword = SW_QUICK_STOP_ACTIVE
            elif state != SW_QUICK_STOP_ACTIVE:
                self.statusword = SW_SWITCH_ON_DISABLED
        elif word & 0x0F == 0x06:  # shutdown
            if state in (SW_SWITCH_ON_DISABLED, SW_SWITCHED_ON, SW_OPERATION_ENABLED):
                self.statusword = SW_READY_TO_SWITCH_ON
        elif word & 0x0F == 0x07:  # switch on / disable operation
            if state in (SW_READY_TO_SWITCH_ON, SW_OPERATION_ENABLED):
                self.statusword = SW_SWITCHED_ON
        elif word & 0x0F == 0x0F and state in (SW_READY_TO_SWITCH_ON, SW_SWITCHED_ON, SW_QUICK_STOP_ACTIVE):
            self.statusword = SW_OPERATION_ENABLED
            self._last_rpdo_s = self._now_s

    def power_cycle(self) -> None:
        """Lose power and come back: the dictionary returns to its defaults (nothing was stored), the motor
        stops, and at the next step the drive boots again (boot-up message, PRE-OPERATIONAL)."""
        with self._lock:
            self.node.data_store.clear()
            self.statusword = SW_NOT_READY
            self.error_code = 0
            self.velocity_rpm = self.accel_rpm_per_s = self.current_ma = 0.0
            self._controlword = 0
            self._booted = False
            self._heartbeat_period_s = 0.0
            self.last_heartbeat_s = None
            self._last_rpdo_s = None
            self._pdo_dirty = True
            self._consumer_entries.clear()
            self._reload_consumers()
            self._nmt_state = "INITIALISING"

    def inject_fault(self, error_code: int) -> None:
        """Fault the drive as its own protection would, with this CiA 301/402 error code."""
        with self._lock:
            self._fault(error_code)

    def _fault(self, error_code: int) -> None:
        if self.statusword in (SW_FAULT, SW_FAULT_REACTION_ACTIVE):
            return
        self.statusword = SW_FAULT_REACTION_ACTIVE
        self.error_code = error_code
        self._raise_error(error_code)

    def _raise_error(self, error_code: int) -> None:
        """Record an error (0x603F, error register, history) and announce it by EMCY. In FAULT, 0x603F keeps
        the code of the fault: a later communication error must not hide why the drive faulted."""
        if self.statusword not in (SW_FAULT, SW_FAULT_REACTION_ACTIVE) or not self.error_code:
            self.error_code = error_code
        self.error_history.append(error_code)
        if not self.muted:
            self.node.emcy.send(error_code, self._error_register())

    # -- PDOs -----------------------------------------------------------------------------------------

    def _reload_pdos(self) -> None:
        self._pdo_dirty = False
        self.node.tpdo.read()  # type: ignore[no-untyped-call]
        self.node.rpdo.read()  # type: ignore[no-untyped-call]
        for rpdo in self.node.rpdo.values():
            if rpdo.enabled and id(rpdo) not in self._rx_callbacks:
                rpdo.add_callback(self._on_rpdo)
                self._rx_callbacks.add(id(rpdo))
        self._tpdo_due_s = {}

    def _on_rpdo(self, pdo_map: Any) -> None:
        if self.muted or self.node.nmt.state != "OPERATIONAL":
            return
        with self._lock:
            self._last_rpdo_s = self._now_s
            for variable in pdo_map:
                self.node.set_data(variable.index, variable.subindex, variable.get_data())

    def _rpdo_deadline_s(self) -> float:
        timer_ms = 0
        for rpdo in self.node.rpdo.values():
            if rpdo.enabled and rpdo.event_timer:
                timer_ms = max(timer_ms, int(rpdo.event_timer))
        return timer_ms / 1000.0

    # -- simulated time -------------------------------------------------------------------------------

    def step_motion(self, dt_s: float) -> None:
        """Advance the velocity loop by dt_s."""
        with self._lock:
            if self.statusword == SW_FAULT_REACTION_ACTIVE:
                self.statusword = SW_FAULT
            units_per_rpm = od402.VELOCITY_UNITS_PER_RPM
            if (
                self.statusword == SW_OPERATION_ENABLED
                and self._mode() == od402.PROFILE_VELOCITY_MODE
                and self.power_stage_on
            ):
                target_rpm = self.target_rpm()
                speeding_up = abs(target_rpm) > abs(self.velocity_rpm)
                ramp_index = od402.PROFILE_ACCELERATION if speeding_up else od402.PROFILE_DECELERATION
                ramp_rpm_per_s = self._unsigned32(ramp_index) / units_per_rpm
            else:
                target_rpm = 0.0
                ramp_rpm_per_s = self._unsigned32(od402.QUICK_STOP_DECELERATION) / units_per_rpm
            previous_rpm = self.velocity_rpm
            change = max(-ramp_rpm_per_s * dt_s, min(ramp_rpm_per_s * dt_s, target_rpm - previous_rpm))
            self.velocity_rpm = previous_rpm + change
            self.accel_rpm_per_s = change / dt_s if dt_s > 0 else 0.0

    def set_current_ma(self, current_ma: float) -> None:
        with self._lock:
            self.current_ma = current_ma
            if abs(current_ma) > self.overcurrent_ma:
                self._fault(od402.EMCY_OVERCURRENT)

    def step_comms(self, now_s: float) -> None:
        """Boot-up, heartbeat, RPDO deadline and TPDOs due at now_s."""
        self._now_s = now_s
        network = self.node.network
        if not self._booted:
            self._booted = True
            self.node.nmt.state = "PRE-OPERATIONAL"
            self.statusword = SW_SWITCH_ON_DISABLED
            if not self.muted:
                network.send_message(0x700 + self.node_id, bytes([0]))
        if self.node.nmt.state == "INITIALISING":
            self._booted = False
            return
        if self._pdo_dirty:
            self._reload_pdos()
        with self._lock:
            nmt_state = self.node.nmt.state
            entered_stopped = nmt_state == "STOPPED" and self._nmt_state != "STOPPED"
            if entered_stopped:
                self._communication_error()
            self._watch_producers(now_s)
            # 0x1029 may just have changed the NMT state.
            self._nmt_state = self.node.nmt.state
            operational = self._nmt_state == "OPERATIONAL"
            loss = self.host_loss
            if loss is not None and loss.stopped_s is None and self.velocity_rpm == 0.0:
                loss.stopped_s = now_s
            deadline_s = self._rpdo_deadline_s()
            if (
                operational
                and deadline_s > 0
                and self.statusword in ENABLED_STATES
                and self._last_rpdo_s is not None
                and now_s - self._last_rpdo_s > deadline_s
            ):
                self._fault(od402.EMCY_RPDO_TIMEOUT)
        if self.muted:
            return
        if self._heartbeat_period_s > 0 and now_s >= self._next_heartbeat_s:
            self._next_heartbeat_s = now_s + self._heartbeat_period_s
            self.last_heartbeat_s = now_s
            network.send_message(0x700 + self.node_id, bytes([NMT_CODE.get(self.node.nmt.state, 0)]))
        if not operational:
            return
        for number, tpdo in self.node.tpdo.items():
            if not tpdo.enabled or not tpdo.event_timer:
                continue
            due_s = self._tpdo_due_s.get(number, now_s)
            if now_s + 1e-9 < due_s:
                continue
            self._tpdo_due_s[number] = max(due_s + tpdo.event_timer / 1000.0, now_s)
            with self._lock:
                for variable in tpdo:
                    variable.set_data(self.node.get_data(variable.index, variable.subindex))
            tpdo.transmit()
