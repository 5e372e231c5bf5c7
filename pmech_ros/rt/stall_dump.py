"""A diagnosis for a process whose executor stops (``PMECH_DUMP_STALL=1``): every thread's
Python stack goes to stderr (the node's log) once the executor has not run for ``STALL_S``.
faulthandler's own thread writes it, needing no GIL, so a thread stuck in C++ with the GIL
held is caught too. For diagnosis only: reading a thread's frames while it runs Python is
a race (faulthandler's caveat), and a lockstep cell's loop process crashed (SIGSEGV) so
when its stacks were dumped every 0.1 s; once per stall of 0.25 s it has not.

It is re-armed from a timer of the executor (every ``REARM_S``), not per step: re-arming
starts a new watchdog thread, ~56 us a time (measured), which at 1 kHz slowed the loop it
watched."""

from __future__ import annotations

import faulthandler
import os
import sys

ENV = "PMECH_DUMP_STALL"
STALL_S = 0.25
REARM_S = 0.05


def wanted() -> bool:
    return bool(os.environ.get(ENV))


def rearm() -> None:
    faulthandler.dump_traceback_later(STALL_S, file=sys.stderr, exit=False)


def cancel() -> None:
    faulthandler.cancel_dump_traceback_later()
