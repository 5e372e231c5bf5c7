"""The CiA 402 drive profile (IEC 61800-7-201), pure: the power drive system's state machine
(controlword in, statusword out), cyclic synchronous torque mode's objects and their scaling.

Both sides use it: a master (a CANopen or EtherCAT CoE ``DriveHardware``) decodes the
statusword and chooses the next controlword on the way to *operation enabled*; a simulated
drive runs ``Drive`` on the controlwords it receives. Transition numbers are the standard's
(its figure of the state machine), so a log line can say "transition 11 (quick stop)".

Quick stop on a lost command stream: the drive reacts to a communication error (a missed
SYNC or RPDO, a lost heartbeat) as object 0x6007 (abort connection option code) says; the
default here is 3, quick stop, then switch on disabled (quick stop option code 0x605A = 2:
the drive brakes on its own and then removes the torque at rest; 6, which the simulated
drives' EDS sets, holds at rest instead, as the cell's stop policy asks of the drives' own
stop: core/cell.py POLICY, deadline).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

# object dictionary entries of cyclic synchronous torque mode
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064  # increments
VELOCITY_ACTUAL = 0x606C  # increments per second
TARGET_TORQUE = 0x6071  # per thousand of the rated torque, int16
TORQUE_ACTUAL = 0x6077  # per thousand of the rated torque, int16
RATED_TORQUE = 0x6076  # mN m, uint32
ABORT_CONNECTION_OPTION = 0x6007
QUICK_STOP_OPTION = 0x605A
ERROR_CODE = 0x603F
CST = 10  # 0x6060: cyclic synchronous torque mode


class State(enum.Enum):
    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


# statusword bits 0-3, 5, 6 (ready to switch on, switched on, operation enabled, fault,
# quick stop, switch on disabled): (mask, value) per state
_STATUS = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    State.SWITCH_ON_DISABLED: (0x4F, 0x40),
    State.READY_TO_SWITCH_ON: (0x6F, 0x21),
    State.SWITCHED_ON: (0x6F, 0x23),
    State.OPERATION_ENABLED: (0x6F, 0x27),
    State.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    State.FAULT: (0x4F, 0x08),
}
VOLTAGE_ENABLED = 0x10  # statusword bit 4
WARNING = 0x80  # bit 7
REMOTE = 0x200  # bit 9: the controlword is obeyed
TARGET_REACHED = 0x400  # bit 10


class Cia402Error(ValueError):
    """A statusword that is no state, or a value outside its object's range."""


def state_of(statusword: int) -> State:
    """The drive's state from its statusword (CiA 402's table of bit patterns)."""
    for state, (mask, value) in _STATUS.items():
        if statusword & mask == value:
            return state
    raise Cia402Error(f"statusword 0x{statusword:04X} is no CiA 402 state")


def statusword(state: State, voltage: bool = True, remote: bool = True) -> int:
    """The statusword a drive in ``state`` reports: the state's bits (bit 5, quick stop,
    active low), bit 4 voltage enabled, bit 9 remote."""
    return _STATUS[state][1] | (VOLTAGE_ENABLED if voltage else 0) | (REMOTE if remote else 0)


class Command(enum.Enum):
    """The device control commands (controlword bits 0-3 and 7)."""

    SHUTDOWN = 0x06
    SWITCH_ON = 0x07  # also "disable operation" from operation enabled
    ENABLE_OPERATION = 0x0F
    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    FAULT_RESET = 0x80  # the rising edge of bit 7


def command_of(controlword: int, previous: int = 0) -> Command | None:
    """The command a controlword gives (after ``previous``: fault reset is bit 7's rising
    edge). None: bits that are no command (e.g. 0x0B, 0x0E)."""
    if controlword & 0x80 and not previous & 0x80:
        return Command.FAULT_RESET
    low = controlword & 0x0F
    if not low & 0x02:  # bit 1 (enable voltage) 0: disable voltage, whatever else
        return Command.DISABLE_VOLTAGE
    if not low & 0x04:  # bit 2 (quick stop, active low) 0, voltage on: quick stop
        return Command.QUICK_STOP
    if low & 0x07 == 0x06:
        return Command.SHUTDOWN
    if low == 0x07:
        return Command.SWITCH_ON
    if low == 0x0F:
        return Command.ENABLE_OPERATION
    return None


# (state, command) -> (next state, transition number)
TRANSITIONS: dict[tuple[State, Command], tuple[State, int]] = {
    (State.SWITCH_ON_DISABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 2),
    (State.READY_TO_SWITCH_ON, Command.SWITCH_ON): (State.SWITCHED_ON, 3),
    (State.SWITCHED_ON, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, 4),
    (State.OPERATION_ENABLED, Command.SWITCH_ON): (State.SWITCHED_ON, 5),  # disable operation
    (State.SWITCHED_ON, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 6),
    (State.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 7),
    (State.READY_TO_SWITCH_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, 7),
    (State.OPERATION_ENABLED, Command.SHUTDOWN): (State.READY_TO_SWITCH_ON, 8),
    (State.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 9),
    (State.SWITCHED_ON, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 10),
    (State.SWITCHED_ON, Command.QUICK_STOP): (State.SWITCH_ON_DISABLED, 10),
    (State.OPERATION_ENABLED, Command.QUICK_STOP): (State.QUICK_STOP_ACTIVE, 11),
    (State.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): (State.SWITCH_ON_DISABLED, 12),
    (State.FAULT, Command.FAULT_RESET): (State.SWITCH_ON_DISABLED, 15),
    (State.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): (State.OPERATION_ENABLED, 16),
}


def torque_allowed(state: State) -> bool:
    """Only in operation enabled does a target torque act (quick stop: the drive's own)."""
    return state is State.OPERATION_ENABLED


def next_command(state: State) -> Command | None:
    """The master's next command on the way to operation enabled (None: there)."""
    return {
        State.NOT_READY_TO_SWITCH_ON: None,  # the drive initialises by itself (transition 1)
        State.SWITCH_ON_DISABLED: Command.SHUTDOWN,
        State.READY_TO_SWITCH_ON: Command.SWITCH_ON,
        State.SWITCHED_ON: Command.ENABLE_OPERATION,
        State.OPERATION_ENABLED: None,
        State.QUICK_STOP_ACTIVE: Command.DISABLE_VOLTAGE,  # a stop is finished, not resumed
        State.FAULT_REACTION_ACTIVE: None,  # the drive's own reaction runs to fault
        State.FAULT: Command.FAULT_RESET,
    }[state]


class Drive:
    """A CiA 402 drive's state machine, as a simulated drive runs it.

    ``controlword(word)`` obeys the master; ``fault(code)`` (an internal error, EMCY)
    enters fault reaction active (13), which ``reaction_done()`` completes (14);
    ``communication_lost()`` reacts as the abort connection option code says (1: fault,
    2: disable voltage, 3: quick stop); a quick stop ends with ``at_rest()`` (quick stop
    option 2: then switch on disabled, 12)."""

    def __init__(self, abort_option: int = 3, quick_stop_option: int = 2):
        if abort_option not in (0, 1, 2, 3):
            raise Cia402Error(f"0x6007 abort connection option {abort_option}: 0 to 3")
        if quick_stop_option not in (1, 2, 5, 6):
            raise Cia402Error(f"0x605A quick stop option {quick_stop_option}: 1, 2 (then "
                              "switch on disabled), 5 or 6 (then hold in quick stop active)")
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.abort_option = abort_option
        self.quick_stop_option = quick_stop_option
        self.previous = 0
        self.error_code = 0
        self.transitions: list[int] = [0]

    def initialised(self) -> None:
        if self.state is State.NOT_READY_TO_SWITCH_ON:
            self._go(State.SWITCH_ON_DISABLED, 1)

    def _go(self, state: State, number: int) -> None:
        self.state = state
        self.transitions.append(number)

    def controlword(self, word: int) -> int | None:
        """Obey a controlword; the transition it made (None: none)."""
        command = command_of(word, self.previous)
        held = command_of(self.previous) if self.previous else None
        self.previous = word
        if command is None:
            return None
        if self.state is State.QUICK_STOP_ACTIVE and command is Command.ENABLE_OPERATION \
                and held is Command.ENABLE_OPERATION:
            # transition 16 on the command's edge: a master that merely goes on sending
            # enable operation (it has not seen the stop yet) does not resume a drive that
            # stopped by itself; it must command something else first, as it does on seeing
            # the stop (quick stop, 0x02)
            return None
        nxt = TRANSITIONS.get((self.state, command))
        if nxt is None and command is Command.ENABLE_OPERATION and \
                self.state is State.READY_TO_SWITCH_ON:
            nxt = (State.SWITCHED_ON, 3)  # 0x0F from ready: switch on first (3, then 4)
        if nxt is None:
            return None
        if nxt[1] == 15:
            self.error_code = 0
        self._go(*nxt)
        return nxt[1]

    def fault(self, code: int) -> None:
        if self.state not in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            self.error_code = code
            self._go(State.FAULT_REACTION_ACTIVE, 13)

    def reaction_done(self) -> None:
        if self.state is State.FAULT_REACTION_ACTIVE:
            self._go(State.FAULT, 14)

    def communication_lost(self) -> None:
        if self.abort_option == 1:
            self.fault(0x8130)  # CANopen: life guard / heartbeat error
        elif self.state is State.OPERATION_ENABLED and self.abort_option == 2:
            self._go(State.SWITCH_ON_DISABLED, 9)
        elif self.state is State.OPERATION_ENABLED and self.abort_option == 3:
            self._go(State.QUICK_STOP_ACTIVE, 11)

    def at_rest(self) -> None:
        """The quick stop reached rest: options 1, 2 remove the torque (12); 5, 6 hold."""
        if self.state is State.QUICK_STOP_ACTIVE and self.quick_stop_option in (1, 2):
            self._go(State.SWITCH_ON_DISABLED, 12)

    @property
    def holding(self) -> bool:
        """In quick stop active: the drive brakes, or holds at rest, on its own."""
        return self.state is State.QUICK_STOP_ACTIVE

    @property
    def statusword(self) -> int:
        return statusword(self.state)


@dataclass(frozen=True)
class Scaling:
    """Cyclic synchronous torque mode's units: torques in per thousand of the rated torque
    (0x6076, mN m), positions in encoder increments per revolution."""

    rated_torque_nm: float
    counts_per_rev: int

    def __post_init__(self) -> None:
        if not self.rated_torque_nm > 0 or self.counts_per_rev < 1:
            raise Cia402Error(f"rated torque {self.rated_torque_nm} N m and "
                              f"{self.counts_per_rev} counts/rev: both must be > 0")

    @classmethod
    def from_objects(cls, rated_torque_mnm: int, counts_per_rev: int) -> Scaling:
        return cls(rated_torque_mnm / 1000.0, counts_per_rev)

    def target_torque(self, torque_nm: float) -> int:
        """0x6071 for a torque (rounded, clamped to int16: a saturated request, never a
        wrapped one)."""
        v = round(torque_nm / self.rated_torque_nm * 1000.0)
        return max(-32768, min(32767, v))

    def torque_nm(self, per_mille: int) -> float:
        return per_mille * self.rated_torque_nm / 1000.0

    def angle_rad(self, counts: int) -> float:
        return counts * 2.0 * math.pi / self.counts_per_rev

    def counts(self, angle_rad: float) -> int:
        return round(angle_rad * self.counts_per_rev / (2.0 * math.pi))

    def velocity_rad_s(self, counts_per_s: int) -> float:
        return self.angle_rad(counts_per_s)
