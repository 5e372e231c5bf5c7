"""Run the whole suite N times on a fresh clone of the landed tree, optionally beside a CPU hog.

    python tests/repeat.py --runs 10 [--hog] [--source .] [--keep DIR]

The clone is made once (``git clone`` of HEAD of --source), set up once (``make setup``), and
each run is ``make test`` in it; the hog is one busy process per core, started and ended by
this script by PID. Prints one line per run and the counts; exit code 1 if any run failed.
Every ROS process stays on loopback (the Makefile and the tests set the discovery range).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def hog() -> list[subprocess.Popen[bytes]]:
    """One busy process per core."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(os.cpu_count() or 1)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10, help="how many full runs (>= 1)")
    ap.add_argument("--hog", action="store_true", help="one busy process per core meanwhile")
    ap.add_argument("--source", default=str(Path(__file__).resolve().parents[1]),
                    help="the repository to clone (its HEAD: what has landed)")
    ap.add_argument("--keep", help="clone into this directory and keep it (default: a temp dir)")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error(f"--runs {args.runs}: must be >= 1")
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="pmech-repeat-"))
    clone = workdir / "pmech_ros"
    subprocess.run(["git", "clone", "-q", args.source, str(clone)], check=True)
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=os.environ.get(
        "ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"))
    subprocess.run(["make", "-s", "setup"], cwd=clone, check=True, env=env)
    hogs = hog() if args.hog else []
    results = []
    try:
        for i in range(args.runs):
            t0 = time.monotonic()
            log = workdir / f"run{i + 1}.log"
            with open(log, "wb") as out:
                code = subprocess.run(["make", "-s", "test"], cwd=clone, env=env, stdout=out,
                                      stderr=subprocess.STDOUT).returncode
            tail = log.read_text(errors="replace").strip().splitlines()[-1:]
            results.append(code == 0)
            print(f"run {i + 1}/{args.runs}{' (hog)' if hogs else ''}: "
                  f"{'green' if code == 0 else 'RED'} in {time.monotonic() - t0:.0f} s: "
                  f"{tail[0] if tail else ''} ({log})", flush=True)
    finally:
        for p in hogs:
            p.kill()
            p.wait()
    print(f"{sum(results)} of {len(results)} green"
          f"{' with a CPU hog' if hogs else ''} on a fresh clone of {args.source}")
    return 0 if all(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
