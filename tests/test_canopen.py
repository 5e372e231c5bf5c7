"""CANopen drives (drivers/canopen_drives.py) on python-can's virtual bus against four
simulated CiA 402 drives (drivers/canopen_sim.py), and the bus-load rule (core/canbus.py).

Runs on the virtual bus judge no wall time: the loop's clock is virtual, the master waits
for each cycle's TPDOs however long they take, and the drives' SYNC watchdog is lengthened,
so a loaded host changes nothing the tests assert. The stops that wall time drives (a cut
heartbeat) are judged by what follows, waited for, not by when."""

import itertools
import json
import subprocess
import sys
import time

import numpy as np
import pytest

from pmech_ros.core import canbus
from pmech_ros.core import cia402 as c4
from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from pmech_ros.drivers.canopen_drives import CanopenDrives
from pmech_ros.drivers.host import LoopHost
from pmech_ros.rt.periodic import PeriodClock
from tests.conftest import PAPER, ROOT
from tests.test_host import VirtualClock

COL = {name: i for i, name in enumerate(sim.COLUMNS)}
CHANNELS = itertools.count()


# -- the bus's load ----------------------------------------------------------------------------
def bits_by_fields(n):
    """A CAN 2.0A data frame counted field by field: SOF 1, identifier 11, RTR 1, IDE 1, r0 1,
    DLC 4, data 8n, CRC 15 (the stuffed part), then CRC delimiter 1, ACK 2, EOF 7 and the
    interframe space 3; at worst one stuff bit per 4 after the first of the stuffed part."""
    stuffed = 1 + 11 + 1 + 1 + 1 + 4 + 8 * n + 15
    return stuffed + 1 + 2 + 7 + 3 + (stuffed - 1) // 4


@pytest.mark.parametrize("n", range(9))
def test_a_frame_takes_its_fields_and_worst_case_stuffing(n):
    assert canbus.frame_bits(n) == bits_by_fields(n)


def test_an_eight_byte_frame_is_0_135_ms_at_1_mbit_and_nine_bytes_are_no_frame():
    assert canbus.frame_bits(8) / 1e6 == pytest.approx(0.135e-3)
    with pytest.raises(ValueError, match="0 to 8"):
        canbus.frame_bits(9)


def test_four_cst_drives_need_1355_bits_a_cycle_so_1_mbit_carries_500_hz_not_1_khz():
    cycle = canbus.cia402_cycle(4, heartbeat_s=0.02)
    assert cycle.bits == canbus.frame_bits(0) + 4 * canbus.frame_bits(4) + \
        4 * (canbus.frame_bits(8) + canbus.frame_bits(4)) == 1355
    hb = 5 * canbus.frame_bits(1) / 0.02
    assert cycle.load(500.0, 1e6) == pytest.approx((1355 * 500 + hb) / 1e6)
    assert cycle.max_rate_hz(1e6, 0.8) == pytest.approx((0.8e6 - hb) / 1355)
    assert canbus.choose_rate(cycle, 1e6, 500.0, asked=True) == (500.0, None)
    rate, note = canbus.choose_rate(cycle, 1e6, 1000.0, asked=False)
    assert rate == 500.0 and "not 1000" in note and "137 %" in note
    with pytest.raises(canbus.BusLoadError, match=r"--rate 1000: 13 frames.*137 %.*at most 578 Hz"):
        canbus.choose_rate(cycle, 1e6, 1000.0, asked=True)
    # a slower bus: the rate it carries, or none at all
    assert canbus.choose_rate(cycle, 250e3, 1000.0, asked=False)[0] == 100.0
    with pytest.raises(canbus.BusLoadError):
        canbus.choose_rate(cycle, 10e3, 1000.0, asked=False)


# -- the drives on the virtual bus ---------------------------------------------------------------
def can_params(rate_hz=500.0, **changes):
    return P.override(P.load_file(PAPER), **{
        "simulation.rate_hz": rate_hz, "can.channel": f"pmech-test-{next(CHANNELS)}",
        "can.heartbeat_misses": 100, **changes})


def patient(hw):
    """No wall-time judgement of the cycle: the master waits for the TPDOs however long, the
    drives for the SYNC, and the master for the drives' heartbeats (a host that stalls the
    process for more than 60 ms, a CPU quota's throttling, would else lose a drive). What
    is left on the wall clock is the drives' consumer of the master's heartbeat, which the
    tests that cut it set short."""
    hw.read_wait_s = 30.0
    hw.sim.sync_timeout_s = 30.0
    hw.sim.rpdo_deadline_s = [30.0] * 4
    hw.hb_limit_s = 30.0
    return hw


def loop_run(params, hw):
    """A run with the drives in the loop's thread on a virtual clock; the bus left after."""
    try:
        vc = VirtualClock()
        host = LoopHost(params, hw, PeriodClock(round(1e9 / params.simulation.rate_hz),
                                                vc.now, vc.sleep_until), point=hw.point)
        return host.run()
    finally:
        hw.close()


@pytest.fixture()
def drives():
    hw = patient(CanopenDrives(can_params()))
    yield hw
    hw.close()


def test_bring_up_writes_the_mapping_and_mode_and_enables_every_drive(drives):
    assert drives.states == [c4.State.OPERATION_ENABLED] * 4
    for node in drives.sim.nodes:
        assert node.sdo[c4.MODES_OF_OPERATION].raw == c4.CST
        # what the master wrote by SDO, in the drive's own object dictionary
        assert [v.index for v in node.tpdo[1]] == [c4.STATUSWORD, c4.TORQUE_ACTUAL,
                                                   c4.POSITION_ACTUAL]
        assert [v.index for v in node.tpdo[2]] == [c4.VELOCITY_ACTUAL]
        assert [v.index for v in node.rpdo[1]] == [c4.CONTROLWORD, c4.TARGET_TORQUE]
        assert node.tpdo[1].trans_type == 1 and node.rpdo[1].trans_type == 255
        assert node.sdo[0x1016][1].raw == (127 << 16) | 2000  # 100 misses of 20 ms
        assert node.sdo[0x1006].raw == 2000  # the 2 ms cycle, us
        assert node.rpdo[1].event_timer == 70  # the stale limit: watchdog 50 ms + 20 ms
    # 0x6072: the supervisor's limits in per mille of the 20 N m rated torque
    assert [n.sdo[0x6072].raw for n in drives.sim.nodes] == [3000, 3000, 1000, 1000]


def test_a_read_is_the_mechanism_quantised_by_the_encoders(drives):
    enc = drives.read()
    truth = drives.sim.mechanism.read()
    step = 2 * np.pi / 2 ** 23
    for got, want in ((enc.q, truth.q), (enc.phi, truth.phi), (enc.q_dot, truth.q_dot)):
        assert np.allclose(got, want, atol=step / 2 + 1e-15)
    assert drives.missed_total == 0 and drives.fault() is None and drives.stopping() is None


def test_a_target_torque_acts_as_the_drive_rounds_it_and_clamps_to_its_max_torque(drives):
    drives.read()
    drives.write((0.01234, -100.0, 5.0, 25.0))
    drives.read()
    # per mille of 20 N m: 0.01234 -> 1 (0.02 N m); -100 -> the 60 N m max; 25 -> the 20 N m
    assert drives.sim.applied == pytest.approx((0.02, -60.0, 5.0, 20.0))


def test_a_closed_loop_run_tracks_within_twice_the_lockstep_run_at_the_bus_rate():
    params = can_params(**{"simulation.duration_s": 1.6})  # the first crossing, 0.775 s
    hw = patient(CanopenDrives(params))
    summary, _ = loop_run(params, hw)
    offline, _ = sim.simulate(params)
    assert hw.missed_total == 0 and summary.get("stop") == offline.get("stop")
    # the handover at the first crossing, at the offline run's steps
    assert len(summary["handovers"]) == len(offline["handovers"]) == 1
    for got, want in zip(summary["handovers"], offline["handovers"], strict=True):
        assert got["t_on"] == pytest.approx(want["t_on"], abs=0.011)
        assert got["t_off"] == pytest.approx(want["t_off"], abs=0.011)
    err, ref = summary["max_tracking_error_m"], offline["max_tracking_error_m"]
    assert err <= 2 * ref, (err, ref)


def test_a_cut_heartbeat_makes_the_drives_quick_stop_brake_to_rest_and_hold():
    hw = patient(CanopenDrives(can_params(**{"can.heartbeat_misses": 3})))
    try:
        for _ in range(5):
            hw.write((0.0,) * 4)
            hw.read()
        hw.cut_heartbeat()
        deadline = time.monotonic() + 60.0
        while hw.stopping() is None and time.monotonic() < deadline:
            hw.write((1.0,) * 4)  # the master goes on commanding: the drives ignore it
            hw.read()
        why = hw.stopping()
        assert why is not None and "EMCY 0x8130" in why, why
        assert hw.fault() is None
        assert all(d.state is c4.State.QUICK_STOP_ACTIVE for d in hw.sim.drives)
        for _ in range(1000):  # 2 s of the drives' brake
            hw.write((1.0,) * 4)
            enc = hw.read()
        assert max(map(abs, (*enc.q_dot, *enc.phi_dot))) < 1e-3  # at rest
        held = hw.sim.point()
        for _ in range(100):
            hw.write((1.0,) * 4)
            hw.read()
        assert np.hypot(*np.subtract(hw.sim.point(), held)) < 1e-4  # held (0x605A = 6)
        assert hw.sim.drives[0].transitions[-1] == 11  # quick stop, and no resume (16)
    finally:
        hw.close()


def test_commands_that_stop_coming_make_the_drives_quick_stop_on_their_rpdo_deadline(drives):
    """The master goes on with SYNC but sends no RPDO (a loop thread that reads and never
    writes): each drive's RPDO event timer runs out, and they stop by themselves."""
    drives.read()
    drives.write((0.0,) * 4)  # the mechanism's time begins
    drives.sim.rpdo_deadline_s = [0.07] * 4  # as the master set it (the patient fixture's 30)
    deadline = time.monotonic() + 60.0
    while drives.stopping() is None and time.monotonic() < deadline:
        drives.read()
    assert "EMCY 0x8250" in drives.stopping() and drives.fault() is None
    assert "no RPDO for" in drives.sim.lost


def test_a_drive_fault_names_the_drive_and_its_emcy(drives):
    drives.read()
    drives.sim.fault(1)  # q2: over-current
    deadline = time.monotonic() + 60.0
    while drives.fault() is None and time.monotonic() < deadline:
        drives.write((0.0,) * 4)
        drives.read()
    # the first thing seen: a cycle of fault reaction, named with the drive's EMCY; latched
    assert drives.fault() == "node 2 (q2): fault reaction active, EMCY 0x2310 Current"
    for _ in range(3):
        drives.write((1.0,) * 4)
        drives.read()
    assert drives.fault() == "node 2 (q2): fault reaction active, EMCY 0x2310 Current"
    # the faulted drive torque-free, the others in their own quick stop (the master's command)
    assert drives.sim.drives[1].state is c4.State.FAULT and drives.sim.applied[1] == 0.0
    assert [d.state for i, d in enumerate(drives.sim.drives) if i != 1] == \
        [c4.State.QUICK_STOP_ACTIVE] * 3


def test_a_drive_whose_heartbeat_stops_is_lost():
    hw = patient(CanopenDrives(can_params(**{"can.heartbeat_misses": 3})))
    try:
        hw.hb_limit_s = 1.0  # the master's consumer of the drives' heartbeats, as judged here
        hw.sim.nodes[3].nmt.stop_heartbeat()
        deadline = time.monotonic() + 60.0
        while hw.fault() is None and time.monotonic() < deadline:
            hw.write((0.0,) * 4)
            hw.read()
        assert hw.fault().startswith("node 4 (phi2): no heartbeat for ")
    finally:
        hw.close()


def test_bring_up_names_a_bus_or_a_file_it_cannot_use():
    with pytest.raises(ValueError, match="can.eds = 'nosuch.eds': no such file"):
        CanopenDrives(can_params(**{"can.eds": "nosuch.eds"}))
    with pytest.raises(ValueError, match="can.interface 'nosuchbus'"):
        CanopenDrives(can_params(**{"can.interface": "nosuchbus"}))
    with pytest.raises(P.ConfigError, match="can.node_ids"):
        can_params(**{"can.node_ids": [1, 2, 3, 3]})


# -- pmech run --driver canopen ------------------------------------------------------------------
def test_pmech_run_on_canopen_runs_at_the_rate_the_bus_carries(tmp_path):
    """Wall clock: the run tracks or stops for a named reason; the rate is the bus's."""
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                        str(PAPER), "--driver", "canopen", "--duration", "0.3", "--out",
                        str(out), "--quiet", "--set",
                        f"can.channel=pmech-run-{time.monotonic_ns()}"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode in (0, 3), r.stderr
    assert "loop rate 500 Hz, not 1000" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cell"]["loop"]["rate_hz"] == 500.0 and summary["cell"]["driver"] == "canopen"
    if r.returncode == 3:  # a loaded host: a named stop, at rest
        assert summary["stop"] is not None and summary["stops"], summary
    refused = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                              str(PAPER), "--driver", "canopen", "--rate", "1000", "--out",
                              str(tmp_path / "no"), "--quiet"],
                             cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "--rate 1000: 13 frames" in refused.stderr \
        and "at most 578 Hz" in refused.stderr


def test_in_the_loop_thread_the_drives_own_stop_ends_the_run_at_rest_with_its_record():
    """The cut heartbeat inside a loop run (virtual clock): the drives' quick stop is the
    run's stop (policy: deadline, carried by the drives), followed to rest, then the end."""
    params = can_params(**{"can.heartbeat_misses": 3})
    hw = patient(CanopenDrives(params))
    read = hw.read
    n = iter(range(10 ** 9))

    def cut_at_100():
        if next(n) == 100:
            hw.cut_heartbeat()
        return read()
    hw.read = cut_at_100
    summary, series = loop_run(params, hw)
    (stop,) = [s for s in summary["stops"] if s["node"] == "drives"]
    assert stop["cause"] == "deadline" and stop["stop"] == "joint brake"
    # (a host stalled past the 60 ms consumer time before the cut gives the same stop sooner)
    assert "quick stop active" in stop["reason"] and "EMCY 0x8130" in stop["reason"]
    assert stop["at_rest"] and summary["result"].startswith("stopped: drives:")
    assert len(series) == stop["at_rest_step"] + 1  # the run ended at rest
