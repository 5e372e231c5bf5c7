"""Drives in the loop's own thread (drivers/host.py) and its clock (rt/periodic.py), on a
virtual clock: absolute deadlines, overruns counted and their periods skipped with the
drives holding, and a run that equals the offline loop bit for bit when nothing overran."""

import numpy as np
import pytest

from pmech_ros.core import params as P
from pmech_ros.core import simulation as sim
from pmech_ros.drivers.host import LoopHost, RecordWriter
from pmech_ros.drivers.simulated import SimulatedDrives
from pmech_ros.rt.periodic import PeriodClock
from tests.conftest import PAPER

MS = 1_000_000
COL = {name: i for i, name in enumerate(sim.COLUMNS)}


class VirtualClock:
    """Time moves only when the loop sleeps, or when ``spend`` says a period's work took it."""

    def __init__(self):
        self.t = 5 * MS

    def now(self):
        return self.t

    def sleep_until(self, deadline):
        self.t = max(self.t, deadline)

    def spend(self, ns):
        self.t += ns


def test_deadlines_are_absolute_lateness_does_not_add_up():
    vc = VirtualClock()
    clock = PeriodClock(MS, vc.now, vc.sleep_until)
    assert clock.wait().k == 0
    for k in range(1, 50):
        vc.spend(MS * 3 // 10)  # every period's work: 0.3 ms
        w = clock.wait()
        assert (w.k, w.late_ns, list(w.skipped)) == (k, 0, [])
    assert clock.deadline_ns(49) == 5 * MS + 49 * MS  # t0 + k * period, exactly
    assert clock.overruns == clock.skipped == 0


def test_a_wake_up_later_than_a_period_is_an_overrun_and_skips_what_it_covered():
    vc = VirtualClock()
    clock = PeriodClock(MS, vc.now, vc.sleep_until)
    clock.wait()  # period 0 at t0
    vc.spend(MS // 2)
    assert clock.wait().k == 1
    vc.spend(MS * 27 // 10)  # period 1's work took 2.7 periods: to 0.7 ms into period 3
    w = clock.wait()
    assert (w.k, list(w.skipped), w.late_ns) == (3, [2], MS * 7 // 10)
    assert (clock.overruns, clock.skipped) == (1, 1)
    vc.spend(MS // 10)
    w = clock.wait()
    assert (w.k, w.late_ns) == (4, 0)  # back on the grid
    assert clock.jitter.max_ms() == pytest.approx(0.7, abs=0.011)


def test_a_period_must_be_positive():
    with pytest.raises(ValueError, match="must be > 0"):
        PeriodClock(0)


@pytest.fixture(scope="module")
def short():
    return P.override(P.load_file(PAPER), **{"simulation.duration_s": 1.2})


def host_run(params, spend=None):
    vc = VirtualClock()
    drives = SimulatedDrives(params)
    seen = []
    writer = RecordWriter(lambda k, js: seen.append(k))

    class Timed(SimulatedDrives.__bases__[0]):  # the hardware, its reads taking time
        def read(self):
            k = round(drives.plant.t / params.dt)
            if spend is not None:
                vc.spend(spend(k))
            return drives.read()

        def write(self, torques):
            drives.write(torques)
    host = LoopHost(params, Timed(), PeriodClock(round(params.dt * 1e9), vc.now,
                                                 vc.sleep_until), writer.put, drives.point)
    summary, series = host.run()
    writer.close()
    return host, summary, series, seen


def test_nothing_overran_the_run_is_the_offline_loop_bit_for_bit(short):
    host, summary, series, seen = host_run(short)
    offline, rows = sim.simulate(short)
    assert np.array_equal(series, rows)
    assert summary["result"] == offline["result"] == "ok"
    assert summary["handovers"] == offline["handovers"]
    loop = summary["cell"]["loop"]
    assert (loop["periods"], loop["overruns"], loop["skipped_periods"]) == (
        len(rows), 0, 0)
    assert seen == list(range(len(rows)))  # the record has every period, in order


def test_an_overrun_skips_periods_the_drives_hold_through_and_the_run_goes_on(short):
    period = round(short.dt * 1e9)
    # period 300's read takes 3.5 periods (a stall of the loop thread): 301 and 302 skipped,
    # 303 runs half a period late
    host, summary, series, _ = host_run(short, lambda k: 7 * period // 2 if k == 300 else 0)
    loop = summary["cell"]["loop"]
    assert (loop["overruns"], loop["skipped_periods"]) == (1, 2)
    torques = series[:, [COL["m1"], COL["m2"], COL["m1_aux"], COL["m2_aux"]]]
    # the skipped periods applied period 300's command (zero-order hold)
    assert np.array_equal(torques[301], torques[300]) and np.array_equal(torques[302],
                                                                         torques[300])
    assert summary["result"] == "ok", summary["result"]  # two held periods are ridden through
    assert len(series) == len(sim.simulate(short)[1])  # every period is in the record


def test_pmech_run_with_the_drives_in_the_loop_thread(tmp_path):
    """`pmech run --processes loop` on the wall clock: whatever the host's speed the run
    either tracks (the paper's figures: two handovers) or stops with a named reason; the
    summary has the loop's figures and the record every period's joint state."""
    import json
    import subprocess
    import sys

    from pmech_ros.bag.reader import joint_states_from_bag
    from tests.conftest import ROOT
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                        str(PAPER), "--out", str(out), "--processes", "loop", "--duration",
                        "1.2", "--quiet"], cwd=ROOT, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode in (0, 3) and "Traceback" not in r.stderr, r.stderr
    s = json.loads((out / "summary.json").read_text())
    loop = s["cell"]["loop"]
    assert set(loop) >= {"rate_hz", "periods", "overruns", "jitter_p99_ms", "compute_p99_ms"}
    assert loop["rate_hz"] == 1000.0 and loop["periods"] == s["steps"] + 1
    if r.returncode == 0:
        assert s["result"] == "ok" and len(s["handovers"]) == 1  # 1.2 s: the first crossing
    else:
        assert s["result"].startswith(("stopped: ", "lost control: ")), s["result"]
    states = joint_states_from_bag(out / "bag")
    assert len(states["t"]) == loop["periods"]
    bad = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                          str(PAPER), "--out", str(tmp_path / "x"), "--processes", "loop",
                          "--driver", "topic", "--mode", "realtime"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--processes loop hosts the drives" in bad.stderr
    unknown = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                              str(PAPER), "--out", str(tmp_path / "y"), "--driver", "nosuch"],
                             cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert unknown.returncode == 2 and "--driver nosuch: not sim, topic" in unknown.stderr
    assert "Traceback" not in unknown.stderr


class HeldDrives(SimulatedDrives):
    """A vendor's in-process drives (as `--driver tests.test_host:HeldDrives` names them)."""


@pytest.mark.parametrize("spec, why", [
    ("nosuch", "not topic, a registered name"),
    ("os:path", "is not a DriveHardware"),
    ("no_such_module_here:Drives", "cannot import no_such_module_here"),
    ("tests.test_host:Nothing", "has no Nothing"),
])
def test_a_bad_in_process_driver_is_refused_naming_why(short, spec, why):
    from pmech_ros.drivers import registry
    with pytest.raises(ValueError, match=why):
        registry.load(spec, short)


def test_in_process_drivers_by_name_or_by_class(short):
    from pmech_ros.drivers import registry
    assert isinstance(registry.load("sim", short), SimulatedDrives)  # built in
    assert registry.registered()["sim"] == "pmech_ros.drivers.simulated:SimulatedDrives"
    held = registry.load("tests.test_host:HeldDrives", short)  # (pytest has its own copy)
    assert type(held).__name__ == "HeldDrives" and isinstance(held, SimulatedDrives)
    assert registry.is_hardware_spec("tests.test_host:HeldDrives")
    assert not registry.is_hardware_spec("external")
