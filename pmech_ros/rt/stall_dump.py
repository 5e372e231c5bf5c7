"""A diagnosis for a process whose executor stops (``PMECH_DUMP_STALL=1``): every thread's
Python stack goes to stderr (the node's log) when the executor has not run for
``STALL_S``, and again every ``STALL_S`` while it stays stuck. faulthandler's own thread
writes it, needing no GIL, so a thread stuck in C++ with the GIL held is caught too.

It is re-armed from a timer of the executor (every ``REARM_S``), not per step: re-arming
starts a new watchdog thread, ~0.1 ms a time, which at 1 kHz slowed the loop it watched."""

from __future__ import annotations

import faulthandler
import os
import sys

ENV = "PMECH_DUMP_STALL"
STALL_S = 0.1
REARM_S = 0.05


def wanted() -> bool:
    return bool(os.environ.get(ENV))


def rearm() -> None:
    faulthandler.dump_traceback_later(STALL_S, repeat=True, file=sys.stderr, exit=False)


def cancel() -> None:
    faulthandler.cancel_dump_traceback_later()
