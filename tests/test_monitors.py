"""Loss of control is a fault (core/monitors.py): the following-error window and the
deadline monitor, step by step, without rclpy."""

import math

from pmech_ros.core.monitors import DeadlineMonitor, FollowingErrorWindow
from pmech_ros.core.simulation import result_of


def test_the_window_trips_once_when_the_error_leaves_it():
    w = FollowingErrorWindow(1e-4, arm_steps=10)
    assert [w.check(k, 2e-6) for k in range(5)] == [None] * 5
    assert w.check(5, 1e-4) is None  # on the edge is inside
    why = w.check(6, 2.5e-4)
    assert why == "following error 0.25 mm > 0.1 mm at step 6"
    assert w.check(7, 1.0) is None and w.reason == why  # latched: the first one counts
    assert w.max_m == 1e-4  # the largest error while inside


def test_a_start_off_the_path_may_converge_but_not_for_ever():
    w = FollowingErrorWindow(1e-4, arm_steps=10)
    assert all(w.check(k, 0.01 * 0.5 ** k) is None for k in range(9))  # converging
    assert w.armed
    never = FollowingErrorWindow(1e-4, arm_steps=10)
    assert all(never.check(k, 0.01) is None for k in range(9))
    assert never.check(9, 0.01) == ("following error 10 mm: never within 0.1 mm in the "
                                    "first 10 steps")


def test_a_nan_error_trips_at_once():
    w = FollowingErrorWindow(1e-4, arm_steps=10)
    assert w.check(0, math.nan) is not None


def test_the_deadline_monitor_judges_full_sliding_windows():
    d = DeadlineMonitor(window=10, max_fraction=0.3)
    # 3 late of 10 is allowed, and a full window within the limit arms it
    assert [d.step(k, k >= 3) for k in range(10)] == [None] * 10
    assert d.misses == 3 and d.armed
    assert all(d.step(k, True) is None for k in range(10, 20))  # the late ones slide out
    assert d.misses == 0
    out = [d.step(k, k % 2 == 0) for k in range(20, 30)]  # every other one late: 50 %
    assert out[:7] == [None] * 7 and out[7] is not None  # the 4th miss in the window trips
    assert out[7] == ("deadline: 4 of the last 10 steps without their command in time "
                      "(40% > 30%) at step 27")
    assert d.step(30, False) is None  # latched


def test_a_late_start_up_is_forgiven_but_not_for_ever():
    d = DeadlineMonitor(window=10, max_fraction=0.3, arm_steps=30)
    assert all(d.step(k, k >= 12) is None for k in range(25))  # late start, then on time
    assert d.armed
    never = DeadlineMonitor(window=10, max_fraction=0.3, arm_steps=30)
    out = [never.step(k, False) for k in range(30)]
    assert out[:29] == [None] * 29
    assert out[29] == ("deadline: 10 of the last 10 steps without their command in time "
                       "(100% > 30%) at step 29, never within it in 30 steps")


def test_a_run_outside_the_window_is_not_a_normal_result():
    assert result_of(2e-6, 1e-4) == "ok"
    assert result_of(0.3, 1e-4).startswith("lost control: tracking error 300 mm")
    assert result_of(math.nan, 1e-4) != "ok"


def test_the_command_inbox_counts_late_and_keeps_the_newest():
    """The drive side's receipt (plant_node, drive_driver): a command after its step began is
    late (applied a period late), a repeat or a stranger is not taken, the newest one wins."""
    from pmech_ros.rt.inbox import CommandInbox
    box = CommandInbox()
    for k in range(3):
        box.state_sent(k, 10.0 + k * 1e-3)
    assert box.take(0, (1.0,), current_k=0, t=10.0003)  # in its own step
    assert box.take(2, (3.0,), current_k=2, t=10.0024)
    assert box.take(1, (2.0,), current_k=2, t=10.0025)  # after step 2 began: late, older
    assert not box.take(1, (2.0,), current_k=2, t=10.0026)  # a repeat
    assert not box.take(7, (9.0,), current_k=2, t=10.0027)  # never sent
    assert (box.received, box.late, box.newest) == (3, 1, (2, (3.0,)))
    assert box.latencies.quantile_ms(0.5) > 0


def test_the_command_inbox_names_the_runs_of_missed_steps():
    """Which steps never got a command, as runs: a start-up gap and a stall look different.
    A step still within the window counts once it is older than ``before`` (its command may
    still come); an evicted one (KEEP steps old) counts for good, also after ``clear``."""
    from pmech_ros.rt.inbox import CommandInbox
    box = CommandInbox()
    box.KEEP = 10
    answered = set(range(3, 20)) - {8, 9, 10, 12, 15}
    for k in [k for k in range(25) if k != 12]:  # 12: a period the driver skipped
        box.state_sent(k, k * 1e-3)
        if k in answered:
            assert box.take(k, (0.0,), current_k=k, t=k * 1e-3 + 2e-4)
    assert box.missed_runs(before=20) == [[0, 2], [8, 10], [15, 15]]
    assert box.missed_runs(before=16) == [[0, 2], [8, 10], [15, 15]]
    assert box.missed_runs(before=12) == [[0, 2], [8, 10]]  # 0-14 evicted: counted anyway
    box.clear()  # the run ends: 20-23 never answered, 24 (the newest) may still be
    assert box.missed_runs(before=0) == [[0, 2], [8, 10], [15, 15], [20, 23]]
    assert box.received == len(answered)
