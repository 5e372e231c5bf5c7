"""Laser jobs offline (core/planner.py, core/job.py, `pmech job`): blends within the path
tolerance, the acceleration limit in the blends too, the laser's rules and interlock, and the
sample jobs' quality targets on the ideal plant."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pmech_ros.core import gcode
from pmech_ros.core import job as J
from pmech_ros.core import params as P
from pmech_ros.core.planner import JobPlan, distance_to_path, pieces_of
from pmech_ros.core.supervisor import AUX, FAULT, HOLD, MAIN, STOP
from tests.conftest import PAPER, ROOT

JOBS = ROOT / "config" / "jobs"


def pmech(*a: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", *a], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


ZIGZAG = "G21 G1 X10 Y0 F6000\nG1 X0 Y1\nG1 X10 Y2\nG1 X0 Y3\nG1 X10 Y4\n"


@pytest.mark.parametrize("tolerance", [1e-6, 1e-5, 1e-4])
def test_blends_stay_within_the_tolerance_and_the_acceleration_limit(tolerance):
    """A zigzag of 1 mm pitch (LinuxCNC's small-arc case, where its blends overshoot the
    acceleration limit 1.9-8.1x): every blend passes within the tolerance of its corner and
    the sampled acceleration never exceeds the limit by more than the grid's 1 %."""
    moves = gcode.parse(ZIGZAG)
    pieces = pieces_of(moves, tolerance, 0.2)
    blends = [p for p in pieces if p.blend]
    assert len(blends) == 4
    for b, corner in zip(blends, [m.end for m in moves[:-1]], strict=True):
        mid = b.at(b.length / 2)[0]
        assert math.dist(mid, corner) == pytest.approx(tolerance, rel=1e-6, abs=1e-12)
    plan = JobPlan(pieces, 2.0)
    t = np.arange(0.0, plan.duration, 2e-4)
    x, v, a = plan.sample(t)
    assert np.max(np.linalg.norm(a, axis=1)) <= 2.0 * 1.01
    assert np.max(np.linalg.norm(v, axis=1)) <= 0.1 + 1e-9  # never above F6000
    assert np.all(distance_to_path(moves, x) <= tolerance * 1.001)


@pytest.mark.parametrize("program", ["lettering.nc", "bracket.nc"])
def test_the_jerk_limit_holds_and_the_cut_stays_on_its_path(program):
    """job.max_jerk_m_s3: the tangential jerk, sampled every 0.1 ms, stays within the limit;
    the speed never above the programmed feed of the piece the point is on, the total
    acceleration within its limit, the point on the path, at rest at every stop and at the
    end; and the cut costs a few tenths of a second (lettering 2.09 -> 2.67 s at 200 m/s^3)."""
    jerk = 200.0
    p = P.override(P.load_files([PAPER, JOBS / "bracket.yaml"]),
                   **{"job.max_jerk_m_s3": jerk})
    moves = J.load_moves(p, str(JOBS / program))
    plan, plain = J.plan(p, moves), J.plan(P.load_files([PAPER, JOBS / "bracket.yaml"]), moves)
    h = 1e-4
    t = np.arange(0.0, plan.duration + h, h)
    state = np.array([plan.state(x) for x in t])
    s, v, a_t = state[:, 0], state[:, 1], state[:, 2]
    assert np.max(np.abs(np.diff(a_t))) / h <= jerk * (1 + 1e-6)
    assert np.max(np.abs(np.diff(a_t))) / h > 0.9 * jerk  # the limit is what shapes it
    feed = np.array([plan.piece_at(x)[0].feed for x in s])
    assert np.all(v <= feed + 1e-9)
    assert J.path_accel_peak(plan) <= float(p.job.max_accel_m_s2) * (1 + 1e-9)
    x, _, _ = plan.sample(t[::10])
    cutting = np.array([plan.piece_at(z)[0].laser != "off" for z in s[::10]])
    assert cutting.sum() > 100
    assert np.all(distance_to_path(moves, x[cutting]) <= float(p.job.path_tolerance_m) * 1.001)
    assert s[-1] == pytest.approx(plan.s[-1]) and v[-1] == 0.0
    # the plain plan's jerk is the acceleration's steps over a sample: far above the limit
    plain_a = np.array([plain.state(x)[2] for x in np.arange(0.0, plain.duration, h)])
    assert np.max(np.abs(np.diff(plain_a))) / h > 100 * jerk
    assert plain.duration < plan.duration < 1.35 * plain.duration


def test_a_corner_that_cannot_be_blended_is_passed_at_rest():
    """Line into arc with a kink (no blend of that kind): the speed there is zero."""
    moves = gcode.parse("G21 G1 X10 Y0 F6000\nG3 X10 Y10 I-5 J5\n")
    plan = JobPlan(pieces_of(moves, 1e-5, 0.2), 2.0)
    k = int(np.searchsorted(plan.s, moves[0].length_m))
    assert plan.v[k] == 0.0 and plan.v.max() > 0.05


@pytest.mark.parametrize("authority", [MAIN, AUX, FAULT, STOP, HOLD])
def test_the_laser_rules_and_its_interlock(authority):
    on = authority in (MAIN, AUX)
    assert J.laser_power("constant", 0.8, 0.1, 0.02, authority) == (0.8 if on else 0.0)
    assert J.laser_power("dynamic", 0.8, 0.1, 0.05, authority) == pytest.approx(
        0.4 if on else 0.0)
    assert J.laser_power("dynamic", 0.8, 0.1, 0.5, authority) == (0.8 if on else 0.0)
    assert J.laser_power("off", 0.8, 0.1, 0.05, authority) == 0.0


@pytest.mark.parametrize("program", ["bracket.nc", "lettering.nc"])
def test_the_sample_jobs_meet_their_targets_on_the_ideal_plant(tmp_path, program):
    """100 and 80 mm/s programmed: contour error <= 10 um (0.38 and 2.7 um measured),
    energy per length within +-2 % outside blends (0.07, 0.08 %), the acceleration limit
    kept, no handover off type II, laser off on rapids."""
    r = pmech("job", str(JOBS / program), "--config", str(PAPER), "--config",
              str(JOBS / "bracket.yaml"), "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s == json.loads((tmp_path / "summary.json").read_text())
    assert set(s) >= {"contour_error_max_m", "contour_error_rms_m", "cycle_time_s",
                      "programmed_time_s", "energy_per_length_spread", "laser_on_fraction",
                      "faults"}
    assert s["contour_error_max_m"] <= 10e-6 and s["energy_per_length_spread"] <= 0.02
    # the step's mean acceleration as feed-forward (planner.JobPlan.hold_s): without it the
    # bracket's point lagged 8 um behind each start from rest
    assert s["contour_error_max_m"] <= (2e-6 if program == "bracket.nc" else 5e-6)
    assert s["max_path_accel_m_s2"] <= 5.0 * 1.001  # job.max_accel_m_s2 (or less: torque)
    assert s["handovers"] == [] and s["faults"] == [] and s["result"] == "ok"
    assert s["programmed_time_s"] < s["cycle_time_s"] < 1.5 * s["programmed_time_s"]
    rows = np.loadtxt(tmp_path / "job.csv", delimiter=",", skiprows=1)
    cols = open(tmp_path / "job.csv").readline().strip().split(",")
    c = {n: rows[:, i] for i, n in enumerate(cols)}
    assert np.all(c["laser_power"][c["cutting"] == 0] == 0.0)  # off on every rapid
    assert 0.5 < s["laser_on_fraction"] < 0.95


def test_a_job_across_type_ii_is_carried_by_the_auxiliary_drives():
    p = P.load_files([PAPER, JOBS / "crossing.yaml"])
    s = J.run(p, J.load_moves(p, str(JOBS / "crossing.nc"))).summary
    assert len(s["singular_crossings"]) == 2 and len(s["handovers"]) >= 1
    assert s["contour_error_max_m"] <= 10e-6 and s["result"] == "ok"
    assert max(s["peak_aux_torque_nm"]) <= 20.0


def test_a_point_out_of_reach_names_its_line(tmp_path):
    from pmech_ros.core.planner import PlanError
    program = tmp_path / "far.nc"
    program.write_text("G21\nG1 X0 Y0 F600\nG1 X0 Y900\n")
    p = P.override(P.load_file(PAPER), **{"job.origin": [0.0, 0.6]})
    with pytest.raises(PlanError, match="line 3: point .* outside the workspace"):
        J.plan(p, J.load_moves(p, str(program)))
    bad = tmp_path / "bad.nc"
    bad.write_text("G21\nG1 X1 F600\nG5 X2\n")
    r = pmech("job", str(bad), "--config", str(PAPER), "--out", str(tmp_path / "o2"))
    assert r.returncode == 2 and "line 3: G5 is not supported" in r.stderr
    r = pmech("job", str(tmp_path / "part.dxf"), "--config", str(PAPER), "--out",
              str(tmp_path / "o3"))
    assert r.returncode == 2 and "No such file" in r.stderr and "Traceback" not in r.stderr
    r = pmech("job", str(tmp_path / "part.svg"), "--config", str(PAPER), "--out",
              str(tmp_path / "o4"))
    assert r.returncode == 2 and "expected a G-code" in r.stderr


def test_a_job_is_placed_by_its_origin_and_rotation():
    p = P.override(P.load_file(PAPER), **{"job.origin": [0.01, 0.6], "job.rotation": 0.5})
    m = gcode.parse("G21 G1 X10 Y0 F600\n", placement=J.placement_of(p))[0]
    assert m.end == pytest.approx((0.01 + 0.01 * math.cos(0.5), 0.6 + 0.01 * math.sin(0.5)))


@pytest.mark.cell
def test_a_job_through_the_ros_cell_cuts_what_the_offline_loop_cuts(tmp_path):
    """`pmech job --cell`: every node plans the file alike (trajectory.kind job), the
    lockstep cell runs it, and the job's figures from the bag equal the offline ones."""
    from tests.rosutil import new_domain
    from tests.rosutil import pmech as ros_pmech
    p = P.load_files([PAPER, JOBS / "bracket.yaml"])
    offline = J.run(p, J.load_moves(p, str(JOBS / "lettering.nc")))
    cell = ros_pmech(new_domain(), "job", str(JOBS / "lettering.nc"), "--config", str(PAPER),
                     "--config", str(JOBS / "bracket.yaml"), "--json", "--cell", "--out",
                     str(tmp_path / "cell"))
    assert cell.returncode == 0, cell.stderr
    a = offline.summary
    b = json.loads(cell.stdout)  # the cell run's own summary went to stderr
    for key in ("contour_error_max_m", "contour_error_rms_m", "cycle_time_s",
                "energy_per_length_spread", "laser_on_fraction", "max_tracking_error_m"):
        assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-12), key
    assert b["cell"]["steps_recorded"] == b["cell"]["steps_expected"]
    assert (tmp_path / "cell" / "cell" / "bag" / "metadata.yaml").exists()
    # the beam the supervisor published on `laser`, step by step, is the offline rule's
    from pmech_ros.bag.reader import laser_from_bag
    sent = laser_from_bag(tmp_path / "cell" / "cell" / "bag", 1000.0)
    rows = offline.series
    assert len(sent) == len(rows)
    assert np.array_equal([sent[k] for k in range(len(rows))], rows[:, 4])
    # and `pmech plot` draws it
    r = pmech("plot", str(tmp_path / "cell" / "cell" / "bag"), "-o", str(tmp_path / "p.png"),
              "--json")
    assert r.returncode == 0, r.stderr
    ranges = json.loads(r.stdout.splitlines()[-1])["ranges"]
    assert ranges["laser power (0..1)"] == pytest.approx([-0.05, 1.05])


@pytest.mark.cell
def test_a_node_given_a_bad_job_file_stops_at_start_naming_it(tmp_path):
    from tests.rosutil import new_domain, ros_env
    bad = tmp_path / "bad.nc"
    bad.write_text("G21\nG1 X1 F600\nG7\n")
    for job_file, words in ((tmp_path / "none.nc", "No such file"),
                            (bad, "line 3: G7 is not supported")):
        r = subprocess.run([sys.executable, "-m", "pmech_ros.nodes.trajectory_node",
                            "--ros-args", "--params-file", str(PAPER), "-p",
                            "trajectory.kind:=job", "-p", f"trajectory.job_file:={job_file}"],
                           cwd=ROOT, env=ros_env(new_domain()), capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


@pytest.mark.cell
def test_the_beam_goes_off_in_the_step_the_cell_stops(tmp_path):
    """A following-error window of 0.4 um (the job tracks within 0.56 um) trips mid-cut, at
    step 345: the supervisor stops and holds, and from that very step the `laser` it sends is 0
    (the interlock), while it was on before. Lockstep, so the place repeats."""
    from pmech_ros.bag.reader import laser_from_bag, series_from_bag, bag_params
    from pmech_ros.core.simulation import AUTHORITY_CODE
    from tests.rosutil import new_domain
    from tests.rosutil import pmech as ros_pmech
    r = ros_pmech(new_domain(), "job", str(JOBS / "lettering.nc"), "--config", str(PAPER),
                  "--config", str(JOBS / "bracket.yaml"), "--set",
                  "supervisor.following_error_m=4e-7", "--cell", "--out", str(tmp_path),
                  "--json")
    assert r.returncode == 3, r.stderr  # the figures are written, and the exit says why
    s = json.loads(r.stdout)
    assert s["result"].startswith("stopped: controller_node: following error"), s["result"]
    bag = tmp_path / "cell" / "bag"
    params = bag_params(bag)
    series, _ = series_from_bag(bag, params)
    sent = laser_from_bag(bag, 1000.0)
    following = {AUTHORITY_CODE[a] for a in J.FOLLOWING}
    authority = {int(round(row[0] * 1000)): int(row[21]) for row in series}
    stopped = [k for k, a in authority.items() if a not in following]
    assert stopped and any(p > 0 for k, p in sent.items() if k < min(stopped))
    assert all(sent.get(k, 0.0) == 0.0 for k in stopped)


STYLES = [("bracket_grbl.gcode", "bracket.yaml", 0.30), ("plate_linuxcnc.ngc",
          "plate_linuxcnc.yaml", 0.20), ("strokes_inkscape.gcode", "strokes_inkscape.yaml", 0.25),
          ("plate_kerf.ngc", "plate_kerf.yaml", 0.10)]


@pytest.mark.parametrize("program, placement, dwells", STYLES, ids=[s[0] for s in STYLES])
def test_programs_as_laser_senders_linuxcnc_posts_and_plugins_write_them(tmp_path, program,
                                                                        placement, dwells):
    """Each style runs unchanged on the paper's mechanism: preamble, compact words, work
    offsets, exact stop and path tolerance, absolute arc centres, Z words dropped, pierce
    dwells counted in the cycle time, assist gas; every step of job.csv says its program
    line and move, and the summary where the largest contour error was."""
    r = pmech("job", str(JOBS / program), "--config", str(PAPER), "--config",
              str(JOBS / placement), "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} in the summary"))
    assert s["result"] == "ok" and s["faults"] == []
    assert s["contour_error_max_m"] <= 10e-6, s["contour_error_max_m"]
    assert s["dwell_time_s"] == pytest.approx(dwells)
    assert s["programmed_time_s"] >= dwells and s["cycle_time_s"] >= s["programmed_time_s"]
    csv = np.genfromtxt(tmp_path / "job.csv", delimiter=",", names=True)
    lines = (JOBS / program).read_text().splitlines()
    at = s["contour_error_max_at"]
    assert lines[at["line"] - 1].lstrip().upper().startswith(("G1", "G2", "G3")), at
    k = int(np.argmin(np.abs(csv["t"] - at["t"])))
    assert csv["line"][k] == at["line"] and csv["contour_error"][k] == pytest.approx(
        s["contour_error_max_m"])
    # the dwells: at rest, on their own line; an M3 dwell fires (the pierce)
    dwell_lines = {i for i, text in enumerate(lines, 1) if text.upper().startswith("G4")}
    resting = np.isin(csv["line"], list(dwell_lines))
    assert resting.sum() * 1e-3 >= 0.8 * dwells  # 1 kHz steps (the settle after a stop too)
    assert np.all(csv["speed"][resting] < 5e-3)
    pierced = resting & (csv["cutting"] > 0)
    assert (csv["laser_power"][pierced] > 0).any()
    if program == "plate_kerf.ngc":  # G41 by job.kerf_m and G41.1 D0.2: half of 0.2 mm
        assert s["kerf_offset_programmed_m"] == pytest.approx(1e-4)
        assert abs(s["kerf_offset_m"] - 1e-4) <= 2e-6, s["kerf_offset_m"]
    else:
        assert "kerf_offset_m" not in s
    if program == "bracket_grbl.gcode":  # M8 ... M9 around the cut
        assert s["assist_gas_on_s"] > 0.5 * s["cycle_time_s"]
        assert csv["assist_gas"][-1] == 0.0


def test_a_job_that_cuts_nothing_has_null_figures_not_nan(tmp_path):
    f = tmp_path / "rapids.nc"
    f.write_text("G21 G90\nG0 X0 Y0\nG0 X10 Y0\nG0 X0 Y0\nM2\n")
    r = pmech("job", str(f), "--config", str(PAPER), "--config", str(JOBS / "bracket.yaml"),
              "--out", str(tmp_path / "out"), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text(),
                   parse_constant=lambda c: pytest.fail(f"{c} in summary.json"))
    assert s["energy_per_length_spread"] is None and s["contour_error_max_at"] is None
    r = pmech("job", str(f), "--config", str(PAPER), "--config", str(JOBS / "bracket.yaml"),
              "--out", str(tmp_path / "text"))
    assert "no steady cut to judge its energy per length" in r.stdout


def test_the_nearest_point_on_the_path_of_lines_and_arcs():
    """Points set off known distances from a line and an arc find their foot points (the
    deviation view of job.png draws from them)."""
    from pmech_ros.core.planner import nearest_on_path
    moves = gcode.parse("G21 G0 X0 Y0\nG1 X10 Y0 F600\nG3 X10 Y10 I0 J5\n")
    pts = np.array([[0.004, 0.0003], [0.010 + 0.0051 * math.cos(0.3),
                                      0.005 + 0.0051 * math.sin(0.3)]])
    near, dist = nearest_on_path(moves, pts)
    assert near[0] == pytest.approx([0.004, 0.0]) and dist[0] == pytest.approx(3e-4)
    assert near[1] == pytest.approx([0.010 + 0.005 * math.cos(0.3),
                                     0.005 + 0.005 * math.sin(0.3)])
    assert dist[1] == pytest.approx(1e-4)
    assert np.allclose(dist, distance_to_path(moves, pts))


def test_m4_power_follows_the_power_curve_with_its_minimum_and_grbl_is_the_default():
    from pmech_ros.core import job as J
    from pmech_ros.core import params as P
    assert J.laser_power("dynamic", 0.8, 0.1, 0.05, "main") == pytest.approx(0.4)  # grbl
    assert J.laser_power("dynamic", 0.8, 0.1, 0.2, "main") == pytest.approx(0.8)  # held
    p = P.override(P.load_file(PAPER), **{"job.power_curve": [0.5, 0.8, 1.0, 1.0],
                                          "job.power_min": 0.1})
    curve = J.PowerCurve.from_params(p)
    # through (0, 0), (0.5, 0.8), (1, 1): at a quarter of the feed 0.4, at 3/4 0.9
    assert J.laser_power("dynamic", 1.0, 0.1, 0.025, "main", curve) == pytest.approx(0.4)
    assert J.laser_power("dynamic", 0.5, 0.1, 0.075, "main", curve) == pytest.approx(0.45)
    # the laser's minimum while on; nothing when off, stopped or at zero power
    assert J.laser_power("dynamic", 1.0, 0.1, 0.0, "main", curve) == pytest.approx(0.1)
    assert J.laser_power("dynamic", 1.0, 0.1, 0.05, "stop", curve) == 0.0
    assert J.laser_power("dynamic", 0.0, 0.1, 0.05, "main", curve) == 0.0
    assert J.laser_power("constant", 0.3, 0.1, 0.0, "main", curve) == 0.3  # M3: no curve
    for bad in ([0.5], [0.5, 0.8, 0.4, 1.0], [0.0, 0.5], [1.0, 1.5]):
        with pytest.raises(P.ConfigError, match="job.power_curve"):
            P.override(p, **{"job.power_curve": bad})


def test_a_pierce_from_the_config_dwells_before_each_contour_the_program_does_not_pierce():
    from pmech_ros.core import job as J
    from pmech_ros.core.gcode import parse
    from pmech_ros.core import params as P
    p = P.load_file(PAPER)
    program = "\n".join(["G21 G90", "G0 X0 Y0", "M4 S1000 F6000", "G1 X10", "G1 Y10", "M5",
                         "G0 X20 Y0", "M3 S800", "G4 P0.3", "G1 X30", "M5",
                         "G0 X40 Y0", "M4 S500", "G1 X50"])
    moves = parse(program, "t.nc", 1000.0, J.placement_of(p))
    out = J.pierced(moves, 0.2, 0.0)
    added = [m for m in out if m.kind == "dwell" and m not in moves]
    # the first and the third contour; the second pierces itself (G4 P0.3, beam on)
    assert [(m.line, m.dwell_s, m.laser, m.power) for m in added] == [
        (4, 0.2, "constant", 1.0), (14, 0.2, "constant", 0.5)]
    assert all(m.start == m.end == nxt.start for m, nxt in zip(out, out[1:], strict=False)
               if m in added)
    assert J.pierced(moves, 0.0, 0.5) == moves  # 0 s: as programmed


def test_pmech_job_pierces_each_contour_at_the_configured_power(tmp_path):
    r = pmech("job", str(JOBS / "bracket.nc"), "--config", str(PAPER), "--config",
              str(JOBS / "bracket.yaml"), "--set", "job.pierce_s=0.1", "--set",
              "job.pierce_power=0.5", "--out", str(tmp_path), "--json")
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["result"] == "ok" and s["dwell_time_s"] == pytest.approx(0.4)  # 4 contours
    assert s["contour_error_max_m"] <= 10e-6
    csv = np.genfromtxt(tmp_path / "job.csv", delimiter=",", names=True)
    at_rest_on = (csv["speed"] < 1e-4) & (csv["laser_power"] > 0)
    assert np.isclose(csv["laser_power"][at_rest_on], 0.5).sum() * 1e-3 >= 0.3
