"""The CiA 402 drive profile (core/cia402.py), table by table: every statusword pattern,
every controlword command, every transition of the standard's state machine, the master's
way to operation enabled from every state, the reactions to a fault and to a lost command
stream, and cyclic synchronous torque mode's scaling."""

import math

import pytest

from pmech_ros.core import cia402 as C
from pmech_ros.core.cia402 import Command, State

S = State


@pytest.mark.parametrize("word, state", [
    (0x0000, S.NOT_READY_TO_SWITCH_ON), (0x0020, S.NOT_READY_TO_SWITCH_ON),
    (0x0040, S.SWITCH_ON_DISABLED), (0x0060, S.SWITCH_ON_DISABLED),
    (0x0021, S.READY_TO_SWITCH_ON), (0x0031, S.READY_TO_SWITCH_ON),
    (0x0023, S.SWITCHED_ON), (0x0233, S.SWITCHED_ON),
    (0x0027, S.OPERATION_ENABLED), (0x0637, S.OPERATION_ENABLED),
    (0x0007, S.QUICK_STOP_ACTIVE), (0x0017, S.QUICK_STOP_ACTIVE),
    (0x000F, S.FAULT_REACTION_ACTIVE), (0x002F, S.FAULT_REACTION_ACTIVE),
    (0x0008, S.FAULT), (0x0028, S.FAULT), (0x0218, S.FAULT),
])
def test_statuswords_decode_to_their_state(word, state):
    assert C.state_of(word) is state
    assert C.state_of(C.statusword(state)) is state  # and a drive reports what it decodes to


def test_a_statusword_of_no_state_is_refused():
    with pytest.raises(C.Cia402Error, match="0x0001 is no CiA 402 state"):
        C.state_of(0x0001)


@pytest.mark.parametrize("word, previous, command", [
    (0x06, 0, Command.SHUTDOWN), (0x0E, 0, Command.SHUTDOWN),
    (0x07, 0, Command.SWITCH_ON), (0x0F, 0, Command.ENABLE_OPERATION),
    (0x00, 0, Command.DISABLE_VOLTAGE), (0x0D, 0, Command.DISABLE_VOLTAGE),
    (0x02, 0, Command.QUICK_STOP), (0x0B, 0, Command.QUICK_STOP),
    (0x80, 0x00, Command.FAULT_RESET), (0x86, 0x06, Command.FAULT_RESET),
    (0x80, 0x80, Command.DISABLE_VOLTAGE),  # bit 7 held: no second reset
])
def test_controlwords_give_their_command(word, previous, command):
    assert C.command_of(word, previous) is command


def drive_in(state):
    """A drive brought to ``state`` the standard's way."""
    d = C.Drive()
    d.initialised()
    path = {S.SWITCH_ON_DISABLED: [], S.READY_TO_SWITCH_ON: [0x06],
            S.SWITCHED_ON: [0x06, 0x07], S.OPERATION_ENABLED: [0x06, 0x07, 0x0F],
            S.QUICK_STOP_ACTIVE: [0x06, 0x07, 0x0F, 0x02]}
    if state in path:
        for word in path[state]:
            d.controlword(word)
    elif state is S.FAULT:
        d.fault(0x2310)
        d.reaction_done()
    assert d.state is state
    return d


@pytest.mark.parametrize("start, word, end, number", [
    (S.SWITCH_ON_DISABLED, 0x06, S.READY_TO_SWITCH_ON, 2),
    (S.READY_TO_SWITCH_ON, 0x07, S.SWITCHED_ON, 3),
    (S.SWITCHED_ON, 0x0F, S.OPERATION_ENABLED, 4),
    (S.OPERATION_ENABLED, 0x07, S.SWITCHED_ON, 5),
    (S.SWITCHED_ON, 0x06, S.READY_TO_SWITCH_ON, 6),
    (S.READY_TO_SWITCH_ON, 0x00, S.SWITCH_ON_DISABLED, 7),
    (S.READY_TO_SWITCH_ON, 0x02, S.SWITCH_ON_DISABLED, 7),
    (S.OPERATION_ENABLED, 0x06, S.READY_TO_SWITCH_ON, 8),
    (S.OPERATION_ENABLED, 0x00, S.SWITCH_ON_DISABLED, 9),
    (S.SWITCHED_ON, 0x00, S.SWITCH_ON_DISABLED, 10),
    (S.SWITCHED_ON, 0x02, S.SWITCH_ON_DISABLED, 10),
    (S.OPERATION_ENABLED, 0x02, S.QUICK_STOP_ACTIVE, 11),
    (S.QUICK_STOP_ACTIVE, 0x00, S.SWITCH_ON_DISABLED, 12),
    (S.FAULT, 0x80, S.SWITCH_ON_DISABLED, 15),
    (S.QUICK_STOP_ACTIVE, 0x0F, S.OPERATION_ENABLED, 16),
])
def test_every_transition_of_the_state_machine(start, word, end, number):
    d = drive_in(start)
    assert d.controlword(word) == number
    assert d.state is end and d.transitions[-1] == number


@pytest.mark.parametrize("state", [s for s in S if s is not S.FAULT_REACTION_ACTIVE
                                   and s is not S.NOT_READY_TO_SWITCH_ON])
@pytest.mark.parametrize("word", [0x00, 0x02, 0x06, 0x07, 0x0F, 0x80])
def test_a_command_without_a_transition_changes_nothing(state, word):
    d = drive_in(state)
    before = d.state
    made = d.controlword(word)
    if made is None:
        assert d.state is before
    else:
        assert (before, C.command_of(word)) in C.TRANSITIONS or (
            before is S.READY_TO_SWITCH_ON and word == 0x0F)
    assert C.torque_allowed(d.state) == (d.state is S.OPERATION_ENABLED)


@pytest.mark.parametrize("state", [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON,
                                   S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE, S.FAULT])
def test_the_master_reaches_operation_enabled_from_every_state(state):
    d = drive_in(state)
    previous = 0
    for _ in range(8):
        command = C.next_command(C.state_of(d.statusword))
        if command is None:
            break
        word = command.value
        if command is Command.FAULT_RESET and previous & 0x80:
            d.controlword(0x00)  # bit 7 down first: the reset is its rising edge
        d.controlword(word)
        previous = word
    assert d.state is S.OPERATION_ENABLED, d.transitions


def test_a_fault_reacts_then_latches_until_reset():
    d = drive_in(S.OPERATION_ENABLED)
    d.fault(0x7500)
    assert d.state is S.FAULT_REACTION_ACTIVE and d.error_code == 0x7500
    assert d.controlword(0x0F) is None  # nothing obeyed during the reaction
    d.reaction_done()
    assert d.state is S.FAULT and d.transitions[-2:] == [13, 14]
    assert d.controlword(0x0F) is None and d.controlword(0x8F) == 15 and d.error_code == 0


@pytest.mark.parametrize("option, then", [(3, S.QUICK_STOP_ACTIVE),
                                          (2, S.SWITCH_ON_DISABLED),
                                          (1, S.FAULT_REACTION_ACTIVE),
                                          (0, S.OPERATION_ENABLED)])
def test_a_lost_command_stream_stops_as_the_abort_option_says(option, then):
    d = C.Drive(abort_option=option)
    d.initialised()
    for word in (0x06, 0x07, 0x0F):
        d.controlword(word)
    d.communication_lost()
    assert d.state is then
    if then is S.QUICK_STOP_ACTIVE:  # braked on its own: torque off once at rest
        d.at_rest()
        assert d.state is S.SWITCH_ON_DISABLED and d.transitions[-2:] == [11, 12]
    with pytest.raises(C.Cia402Error):
        C.Drive(abort_option=4)


def test_cst_scaling_rounds_clamps_and_round_trips():
    s = C.Scaling.from_objects(60_000, 2 ** 23)  # 60 N m rated, 23-bit encoder
    assert s.rated_torque_nm == 60.0
    assert s.target_torque(30.0) == 500 and s.target_torque(-0.03) == -0
    assert s.torque_nm(s.target_torque(12.345)) == pytest.approx(12.36)
    assert s.target_torque(1e9) == 32767 and s.target_torque(-1e9) == -32768  # no wrap
    assert s.angle_rad(2 ** 23) == pytest.approx(2 * math.pi)
    assert s.counts(s.angle_rad(123456)) == 123456
    assert abs(s.angle_rad(s.counts(1.0)) - 1.0) <= math.pi / 2 ** 23
    with pytest.raises(C.Cia402Error):
        C.Scaling(0.0, 1000)


def test_a_drive_that_stopped_by_itself_is_not_resumed_by_the_enable_it_was_already_given():
    """The master sent enable operation every cycle; the drive quick-stops on a lost stream;
    the next cycle's enable (sent before the master saw the stop) must not resume it (16 is
    the command's edge). Quick stop, then enable operation, does."""
    d = C.Drive(abort_option=3, quick_stop_option=6)
    d.initialised()
    for word in (0x06, 0x07, 0x0F, 0x0F, 0x0F):
        d.controlword(word)
    d.communication_lost()
    assert d.controlword(0x0F) is None and d.state is S.QUICK_STOP_ACTIVE
    d.at_rest()  # option 6: holds in quick stop active
    assert d.state is S.QUICK_STOP_ACTIVE and d.holding
    assert d.controlword(0x02) is None  # quick stop in quick stop: no transition
    assert d.controlword(0x0F) == 16 and d.state is S.OPERATION_ENABLED
