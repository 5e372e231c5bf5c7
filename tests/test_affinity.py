"""rt/affinity.py: where a cell's processes run (the loop's on CPUs of its own)."""

import os

import pytest

from pmech_ros.rt.affinity import Placement, parse_cpus, placement

CPUS = frozenset({0, 1, 2, 3})


def test_cpu_lists_read_as_taskset_writes_them():
    assert parse_cpus("1") == {1}
    assert parse_cpus("0,2") == {0, 2}
    assert parse_cpus("2-3,0") == {0, 2, 3}
    for bad in ("", "a", "3-1", "1,,2", "-1"):
        with pytest.raises(ValueError):
            parse_cpus(bad)


def test_auto_puts_the_loop_on_the_last_cpu_where_it_is_asked_to():
    assert placement(None, True, CPUS) == Placement(frozenset({3}), frozenset({0, 1, 2}))
    assert placement("auto", True, CPUS) == placement(None, True, CPUS)
    assert placement(None, False, CPUS) is None  # (pmech run: unless a FIFO driver's cell)
    assert placement(None, True, frozenset({0})) is None  # one CPU: nothing to share out
    assert placement("none", True, CPUS) is None


def test_a_chosen_list_is_checked_against_the_cpus_there_are():
    assert placement("1-2", False, CPUS) == Placement(frozenset({1, 2}), frozenset({0, 3}))
    with pytest.raises(ValueError, match="CPU 7 is not one this process may use"):
        placement("3,7", True, CPUS)
    with pytest.raises(ValueError, match="no CPU left"):
        placement("0-3", True, CPUS)


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="needs Linux")
def test_pmech_run_refuses_a_bad_cpu_list_before_it_starts(tmp_path):
    from tests.rosutil import new_domain, pmech
    r = pmech(new_domain(), "run", "--config", "config/paper.yaml", "--out",
              str(tmp_path / "x"), "--loop-cpus", "999")
    assert r.returncode == 2 and "--loop-cpus '999': CPU 999 is not one" in r.stderr
    assert not (tmp_path / "x").exists()  # nothing started, nothing written


def test_pmech_run_pins_by_default_only_a_fifo_loop_against_a_drive_driver():
    import argparse

    from pmech_ros.cli.run import placement_of

    def where(**kw):
        args = argparse.Namespace(**{"driver": "external", "processes": "composed",
                                     "realtime_priority": 50, "loop_cpus": None, **kw})
        return placement_of(args)
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else set()
    if len(cpus) < 2:
        pytest.skip("one CPU: nothing to place")
    assert where().loop == {max(cpus)}
    assert where(realtime_priority=None) is None  # normal scheduling: a hog could share it
    assert where(processes="separate") is None and where(driver="sim") is None
    assert where(realtime_priority=None, loop_cpus=str(min(cpus))).loop == {min(cpus)}
