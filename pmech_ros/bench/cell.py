"""`pmech bench cell`: lockstep steps/s of the cell against raw rclpy baselines measured in
the same run (``bench_raw``: the cell's own topology computing nothing, and a bare 3-hop
chain); realtime latency at 500 Hz and 1 kHz; bag and soak figures.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ..rt.env import ros_env
from . import raw as bench_raw
from ..rt.fifo_guard import fifo_allowed


def _runs(values: list[float]) -> str:
    return ", ".join(f"{v:.0f}" for v in values)


def run_cell(env: dict[str, str], *args: str, timeout: float = 600, failed_ok: bool = False,
             keep: Path | None = None) -> dict[str, Any]:
    """One `pmech run`'s summary. ``failed_ok``: a run that ended otherwise than planned
    (exit 3: its summary says why) is a result too, not an error of the benchmark; its
    folder (logs, bag, summary) is copied to ``keep`` if given (then ``summary["kept"]``)."""
    with tempfile.TemporaryDirectory() as d:
        r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "run", "--config",
                            "config/paper.yaml", "--out", d, "--quiet", *args], env=env,
                           capture_output=True, text=True, timeout=timeout)
        if r.returncode != 0 and not (failed_ok and r.returncode == 3):
            raise RuntimeError(r.stderr)
        summary = dict(json.loads((Path(d) / "summary.json").read_text()))
        if keep is not None and r.returncode != 0:
            shutil.copytree(d, keep)
            (keep / "stderr.txt").write_text(r.stderr)
            summary["kept"] = str(keep)
        return summary


def _latency_row(rate: str, label: str, r: dict[str, Any], cpu: float) -> str:
    lat = r["latency_ms"]
    return (f"| {rate} | {label} | {lat['p50']:.2f} | {lat['p99']:.2f} | {lat['max']:.2f} | "
            f"{r['late_fraction']:.3f} | {r['missed_fraction']:.3f} | {cpu:.0f} |")


def bench_cell() -> list[str]:
    env = ros_env()
    env.setdefault("ROS_DOMAIN_ID", "91")
    lines = ["## cell (real rclpy over Fast DDS, loopback)"]
    chain = bench_raw.run("chain", 3000, env)["steps_per_s"]
    fifo = fifo_allowed()
    lines += [f"- SCHED_FIFO: {'permitted' if fifo else 'not permitted (rows run normally)'}",
              "- bare raw chain, 3 JointState hops, 3 processes, normal scheduling: "
              f"{chain:.0f} steps/s", "",
              "| lockstep, 5 processes | mirror, rclpy messages | mirror, cdr.py codec | "
              "cell | cell / rclpy mirror | cell / codec mirror | CPU s per node (best cell "
              "run, 3000 steps) |",
              "|---|---|---|---|---|---|---|"]
    for label, priority in (("normal scheduling (default)", 0),
                            ("--realtime-priority 50", 50)):
        plain, codec, cells, best = [], [], [], None
        for _ in range(3):  # interleaved, best of 3 each: the machine's noise is +-10 %
            plain.append(bench_raw.run("mirror", 3000, env, priority)["steps_per_s"])
            codec.append(bench_raw.run("mirror", 3000, env, priority, codec=True)["steps_per_s"])
            cell = run_cell(env, "--duration", "3.0", "--processes", "separate",
                            "--realtime-priority", str(priority))
            cells.append(cell["cell"]["plant"]["steps_per_s"])
            if cells[-1] == max(cells):
                best = cell
        m, mc, c = max(plain), max(codec), max(cells)
        assert best is not None
        cpu = ", ".join(f"{k.removesuffix('_node')} {v:.2f}"
                        for k, v in best["cell"]["cpu_s"].items())
        lines.append(f"| {label} | {m:.0f} ({_runs(plain)}) | {mc:.0f} ({_runs(codec)}) | "
                     f"{c:.0f} ({_runs(cells)}) | {c / m:.2f} | {c / mc:.2f} | {cpu} |")
    single = run_cell(env, "--duration", "3.0", "--single-process")
    lines += ["",
              "targets: cell / mirror >= 0.8 and >= 1000 steps/s (a lockstep run at least as "
              "fast as real time at 1 kHz). A mirror is the cell's topology computing nothing "
              "(`bench_raw.py`), with the same scheduling: with rclpy messages (the plain "
              "rclpy baseline), or with the cell's own JointState codec (what is left is the "
              "cell's computation and its per-step extras).",
              f"- cell lockstep, single process: "
              f"{single['cell']['plant']['steps_per_s']:.0f} steps/s",
              "",
              "| realtime | processes | latency p50 ms | p99 ms | max ms | late | missed | "
              "CPU % |",
              "|---|---|---|---|---|---|---|---|"]
    for rate in (500, 1000):
        for label, priority, single in (("5", 0, False), ("5, FIFO 50", 50, False),
                                        ("1", 0, True)):
            extra = ["--single-process"] if single else \
                ["--processes", "separate", "--realtime-priority", str(priority)]
            if not single:  # the transport alone, same run, same scheduling
                m = bench_raw.run("mirror", int(rate * 3), env, priority, codec=True,
                                  rate=rate)
                lines.append(_latency_row(f"{rate} Hz", f"{label}: mirror (codec)", m,
                                          m["cpu_percent"]))
            r = run_cell(env, "--mode", "realtime", "--rate", str(rate), "--duration", "3.0",
                         *extra)
            cpu = 100.0 * sum(r["cell"]["cpu_s"].values()) / max(r["cell"]["wall_s"], 1e-9)
            lines.append(_latency_row(f"{rate} Hz", f"{label}: cell", r["cell"]["plant"], cpu))
    lines.append("")
    lines.append("latency: plant publishes the state of step k -> receives the command for k. "
                 "late: applied one period late (zero-order hold); missed: never arrived. "
                 "mirror: the cell's 5 processes and topics computing nothing, its plant on "
                 "the same wall timer (what the transport and the machine allow). "
                 "CPU %: all processes over the run's wall time (200 % = both cores; the "
                 "cell's includes its start-up, the mirror's only its loop).")
    return lines


def bench_bag() -> list[str]:
    """Replay and recorder throughput against the plain mcap reader/writer, same run."""
    import shutil

    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    from ..bag.reader import iter_raw
    from ..bag.writer import BagWriter
    bag = Path("bags/paper_sample")
    msgs = list(iter_raw(bag))
    n = len(msgs)
    t0 = time.perf_counter()
    for f in bag.glob("*.mcap"):
        with open(f, "rb") as fh:
            plain = sum(1 for _ in make_reader(fh).iter_messages(log_time_order=True))
    t_plain_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    ours = sum(1 for _ in iter_raw(bag))
    t_read = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        w = BagWriter(Path(d) / "b")
        for topic, msgtype, t, data in msgs:
            if topic not in w.topics:
                w.add_topic(topic, msgtype)
            w.write(topic, data, t)
        w.close()
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        with open(Path(d) / "plain.mcap", "wb") as fh:
            pw = Writer(fh, compression=CompressionType.ZSTD)
            pw.start(profile="ros2", library="plain")
            sid = pw.register_schema("s", "ros2msg", b"")
            chans: dict[str, int] = {}
            for i, (topic, _, t, data) in enumerate(msgs):
                if topic not in chans:
                    chans[topic] = pw.register_channel(topic, "cdr", sid)
                pw.add_message(chans[topic], t, data, t, i)
            pw.finish()
        t_plain_write = time.perf_counter() - t0
        shutil.rmtree(d, ignore_errors=True)
    env = ros_env()
    env.setdefault("ROS_DOMAIN_ID", "92")
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "replay", str(bag), "--rate",
                        "1e9"], env=env, capture_output=True, text=True, timeout=300)
    assert plain == ours == n and r.returncode == 0, r.stderr
    t_replay = float(r.stderr.rsplit(" in ", 1)[1].split(" s")[0])  # its own publish time
    return [
        f"## bag (sample bag: paper scenario, {n} messages)",
        f"- read: pmech {n / t_read:,.0f} msg/s vs plain mcap reader {n / t_plain_read:,.0f} msg/s"
        f" (ratio {t_plain_read / t_read:.2f})",
        f"- write (recorder's BagWriter): {n / t_write:,.0f} msg/s vs plain mcap writer "
        f"{n / t_plain_write:,.0f} msg/s (ratio {t_plain_write / t_write:.2f})",
        f"- replay as fast as possible (`--rate 1e9`, raw CDR publish over DDS, no subscriber): "
        f"{n / max(t_replay, 1e-9):,.0f} msg/s vs reading alone {n / t_read:,.0f} msg/s",
    ]


def bench_soak(duration: float) -> list[str]:
    """Realtime 1 kHz cell for ``duration`` s: timing, memory per process, bag completeness."""
    env = ros_env()
    env.setdefault("ROS_DOMAIN_ID", "93")
    lines = [f"## soak: realtime cell, {duration:g} s"]
    for label, extra in (("5 processes", []), ("single process", ["--single-process"])):
        r = run_cell(env, "--mode", "realtime", "--duration", str(duration), *extra,
                     timeout=duration + 300)
        c = r["cell"]
        pl = c["plant"]
        rss = c.get("rss_mb", {})
        growth = {k: v[1] - v[0] for k, v in rss.items()}
        lines += [f"- {label}: latency p50 {pl['latency_ms']['p50']:.2f} ms, p99 "
                  f"{pl['latency_ms']['p99']:.2f} ms, max {pl['latency_ms']['max']:.2f} ms; late "
                  f"{pl['late_fraction']:.3f}, missed {pl['missed_fraction']:.4f}; steps "
                  f"{pl['steps']}, recorded {c['steps_recorded']} of {c['steps_expected']}; "
                  f"supervisor FAULTs {len(c.get('supervisor_faults', []))}"
                  + "".join(f" ({f['t_s']:.0f} s: {f['reason']})"
                            for f in c.get("supervisor_faults", [])[:3]),
                  "  - RSS MB start -> end: " + ", ".join(
                      f"{k} {v[0]:.0f} -> {v[1]:.0f}" for k, v in rss.items())
                  + (f"; largest growth {max(growth.values()):.1f} MB" if growth else "")]
    return lines


def _floor(env: dict[str, str], steps: int) -> dict[str, Any]:
    """The raw four-nodes-in-one-process floor (bench_raw.floor_in_process), in a fresh
    process."""
    r = subprocess.run([sys.executable, "-m", "pmech_ros.bench.raw", "floor", str(steps)],
                       env=env, capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    return dict(json.loads(r.stdout.strip().splitlines()[-1]))


def _spread(values: list[float], unit: str = "", scale: float = 1.0, digits: int = 2) -> str:
    v = sorted(x * scale for x in values)
    median = v[len(v) // 2] if len(v) % 2 else 0.5 * (v[len(v) // 2 - 1] + v[len(v) // 2])
    return f"{median:.{digits}f} ({v[0]:.{digits}f}-{v[-1]:.{digits}f}){unit}"


def bench_layouts(runs: int = 10, duration: float = 3.0) -> list[str]:
    """Issue 12's layout benchmark: realtime 1 kHz, ``runs`` runs of each, interleaved, on a
    quiet machine and beside a CPU hog (one busy process): the default composed cell, the
    single-process cell and the raw four-nodes-in-one-process floor; tracking and handovers
    against the lockstep run of the same tree."""
    env = ros_env()
    env.setdefault("ROS_DOMAIN_ID", "94")
    lock = run_cell(env, "--duration", str(duration))
    lock_err, lock_hand = lock["max_tracking_error_m"], len(lock["handovers"])
    lines = [f"## layouts: realtime 1 kHz, {duration:g} s runs, {runs} of each, interleaved",
             f"- lockstep (composed) reference: max tracking error {lock_err * 1e6:.2f} um, "
             f"{lock_hand} handovers", "",
             "| machine | layout | p99 ms, median (min-max) | p50 ms | worst max ms | late, "
             "median (min-max) | missed (max) | tracking um, median (min-max) | lockstep's "
             "handovers | result ok |", "|---|---|---|---|---|---|---|---|---|---|"]
    ratios: dict[str, list[float]] = {}
    for machine in ("quiet", "CPU hog"):
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"]) \
            if machine == "CPU hog" else None
        try:
            got: dict[str, list[dict[str, Any]]] = {"composed": [], "single": [], "floor": []}
            for _ in range(runs):
                got["composed"].append(run_cell(env, "--mode", "realtime", "--duration",
                                                str(duration), failed_ok=True))
                got["single"].append(run_cell(env, "--mode", "realtime", "--duration",
                                              str(duration), "--processes", "single",
                                              failed_ok=True))
                got["floor"].append(_floor(env, int(duration * 1000)))
        finally:
            if hog is not None:
                hog.kill()
                hog.wait()
        for layout, results in got.items():
            plant = [r["cell"]["plant"] if "cell" in r else r for r in results]
            p99 = [p["latency_ms"]["p99"] for p in plant]
            late = [p["late_fraction"] for p in plant]
            row = (f"| {machine} | {layout if layout != 'floor' else 'raw floor, 4 nodes 1 '}"
                   f"{'process' if layout == 'floor' else ''} | {_spread(p99)} | "
                   f"{_spread([p['latency_ms']['p50'] for p in plant])} | "
                   f"{max(p['latency_ms']['max'] for p in plant):.1f} | "
                   f"{_spread(late, digits=3)} | "
                   f"{max(p['missed_fraction'] for p in plant):.4f} |")
            if layout == "floor":
                row += " - | - | - |"
            else:
                err = [r["max_tracking_error_m"] for r in results]
                hand = sum(len(r["handovers"]) == lock_hand for r in results)
                ok = sum(r["result"] == "ok" for r in results)
                row += (f" {_spread(err, scale=1e6)} | {hand}/{len(results)} | "
                        f"{ok}/{len(results)} |")
            lines.append(row)
        floor = sorted(p["latency_ms"]["p99"] for p in got["floor"])[runs // 2]
        single = sorted(r["cell"]["plant"]["latency_ms"]["p99"] for r in got["single"])[
            runs // 2]
        ratios[machine] = [single / floor]
    lines += ["", "single-process p99 / raw floor p99 (medians, same run): " + ", ".join(
        f"{m} {v[0]:.2f}" for m, v in ratios.items()) + "; targets: composed p99 <= 1 ms "
        "quiet and <= 2 ms beside the hog, nothing missed, tracking within 2x lockstep, the "
        "lockstep's handovers; single-process within 1.5x the floor."]
    return lines
