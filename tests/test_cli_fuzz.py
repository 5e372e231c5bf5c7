"""Every subcommand with bad values (zero, negative, NaN, text for numbers, missing files,
cut and corrupted bags, unknown keys): exit code 2, one `pmech: error:` line, no traceback."""

import subprocess
import sys

import pytest

from tests.conftest import PAPER, ROOT

SAMPLE = ROOT / "bags" / "paper_sample"
MCAP = next(SAMPLE.glob("*.mcap"))


@pytest.fixture(scope="module")
def bad_bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad")
    data = MCAP.read_bytes()
    (d / "cut.mcap").write_bytes(data[: len(data) // 2])
    corrupt = bytearray(data)
    for at in range(len(data) // 3, len(data) // 3 + 4000, 97):  # bytes flipped mid-file
        corrupt[at] ^= 0x5A
    (d / "corrupt.mcap").write_bytes(bytes(corrupt))
    tail = bytearray(data)
    tail[-200:] = bytes(200)  # the summary and footer zeroed
    (d / "nofooter.mcap").write_bytes(bytes(tail))
    (d / "text.mcap").write_text("not a bag\n")
    (d / "empty_dir").mkdir()
    return d


NUMBERS = {
    "ik": (["--point", "{v}", "0.3"], ["nan", "inf", "x"]),
    "fk": (["--q", "1.0", "{v}"], ["nan", "-inf", "one"]),
    "accuracy --point 0 0.3": (["--tolerance", "{v}"], ["0", "-1", "nan", "x"]),
    "accuracy --point 0 0.3 ": (["--samples", "{v}"], ["0", "-5", "1.5", "x"]),
    "simulate --out {tmp}/s": (["--duration", "{v}"], ["0", "-1", "nan", "x"]),
    "simulate --out {tmp}/s ": (["--rate", "{v}"], ["0", "-1000", "inf"]),
    "analyze --out {tmp}/a": (["--grid", "{v}"], ["0", "-1", "2.5", "x"]),
    "analyze --out {tmp}/a ": (["--tolerance", "{v}"], ["0", "-1e-4", "nan"]),
    "run --out {tmp}/r": (["--duration", "{v}"], ["0", "-2", "nan"]),
    "run --out {tmp}/r ": (["--rate", "{v}"], ["0", "-1"]),
    "run --out {tmp}/r  ": (["--realtime-priority", "{v}"], ["99", "-1", "x", "1.5"]),
    "replay " + str(SAMPLE): (["--rate", "{v}"], ["0", "-1", "nan"]),
    "replay " + str(SAMPLE) + " ": (["--clock", "{v}"], ["0", "-100"]),
    "replay " + str(SAMPLE) + "  ": (["--start-offset", "{v}"], ["-1", "nan"]),
    "replay " + str(SAMPLE) + "   ": (["--duration", "{v}"], ["0", "-1"]),
    "bench kinematics": (["--points", "{v}"], ["0", "-3", "x"]),
    "bench soak": (["--duration", "{v}"], ["0", "-1"]),
    "calibrate": (["--plan", "{v}"], ["0", "-3", "x", "2"]),
    "calibrate nope.csv": (["--holdout", "{v}"], ["-0.1", "1.5", "nan"]),
    "job config/jobs/bracket.nc --out {tmp}/j": (["--set", "job.origin={v}"],
                                                 ["[0]", "x", "[nan, 0.6]"]),
    "job config/jobs/lettering.nc --out {tmp}/j": (["--set", "job.max_accel_m_s2={v}"],
                                                   ["0", "-1", "nan"]),
    "excite --out {tmp}/e": (["--speed", "{v}"], ["0", "-1", "nan"]),
    "identify nope": (["--smooth", "{v}"], ["0", "-1", "x"]),
}
CASES = [(cmd.strip(), [a.replace("{v}", v) for a in args])
         for cmd, (args, values) in NUMBERS.items() for v in values]
CASES += [
    ("ik --point 0 0.3", ["--config", "nope.yaml"]),
    ("simulate --out {tmp}/s", ["--config", "nope.yaml"]),
    ("run --out {tmp}/r", ["--config", "nope.yaml"]),
    ("simulate --out {tmp}/s", ["--set", "dynamics.mass=abc"]),
    ("simulate --out {tmp}/s", ["--set", "dynamics.mass=nan"]),
    ("simulate --out {tmp}/s", ["--set", "dynamics.mas=5"]),
    ("simulate --out {tmp}/s", ["--set", "dynamics.mass"]),
    ("run --out {tmp}/r", ["--set", "control.working_mode=sideways"]),
    ("ik --point 0 0.3", ["--mode", "sideways"]),
    ("ik --point 5 5", []),  # unreachable
    ("replay", ["nope.mcap"]),
    ("plot", ["nope", "-o", "{tmp}/p.png"]),
    ("job", ["nope.nc", "--out", "{tmp}/j"]),
    ("job", ["README.md", "--out", "{tmp}/j"]),
    ("job config/jobs/bracket.nc --out {tmp}/j", ["--set", "job.origin=[5.0, 5.0]"]),
    ("identify", ["nope", "--config", "nope.yaml"]),
    ("calibrate", ["README.md"]),
    ("bag info", ["nope"]),
    ("bag recover", ["nope"]),
    ("bag export", ["nope", "--csv", "{tmp}/e"]),
]
for bag in ("cut.mcap", "corrupt.mcap", "nofooter.mcap", "text.mcap", "empty_dir"):
    CASES += [("bag info", ["{bad}/" + bag]), ("replay", ["{bad}/" + bag]),
              ("plot", ["{bad}/" + bag, "-o", "{tmp}/p.png"]),
              ("bag export", ["{bad}/" + bag, "--csv", "{tmp}/e"])]
CASES += [("bag recover", ["{bad}/text.mcap"]), ("bag recover", ["{bad}/empty_dir"])]


@pytest.mark.parametrize("cmd, args", CASES, ids=[f"{c} {' '.join(a)}" for c, a in CASES])
def test_bad_input_is_one_error_line_and_exit_2(cmd, args, tmp_path, bad_bags, capfd,
                                                monkeypatch):
    """In this process (the console script's main): an exception that main() does not turn
    into its one line would fail the test here as it would print a traceback there."""
    from pmech_ros.cli.main import main
    monkeypatch.chdir(ROOT)
    fill = {"tmp": str(tmp_path), "bad": str(bad_bags)}
    argv = [w.format(**fill) for w in cmd.split()] + [a.format(**fill) for a in args]
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own exit (through Parser.error)
        code = e.code
    err = capfd.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, (code, err[-2000:])
    assert len(lines) == 1 and lines[0].startswith("pmech: error: "), err[-2000:]


def test_the_console_script_prints_no_traceback():
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "analyze", "--grid", "0",
                        "--out", "x"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_every_flag_has_help():
    from pmech_ros.cli.main import build_parser

    def parsers(p):
        yield p
        for a in p._actions:  # noqa: SLF001 - argparse keeps its subparsers here
            if hasattr(a, "choices") and isinstance(a.choices, dict):
                for sub in a.choices.values():
                    yield from parsers(sub)
    missing = [f"{p.prog} {'/'.join(a.option_strings) or a.dest}"
               for p in parsers(build_parser()) for a in p._actions  # noqa: SLF001
               if a.help in (None, "") and a.dest != "help"]
    assert not missing, missing
    assert "internal" not in build_parser().format_help()


def test_pmech_help_describes_the_commands():
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "--help"], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0
    for cmd in ("ik", "fk", "accuracy", "simulate", "analyze", "run", "replay", "plot", "bag",
                "bench", "job", "calibrate", "excite", "identify"):
        assert f"    {cmd}" in r.stdout, cmd
    assert str(PAPER.name) in subprocess.run(
        [sys.executable, "-m", "pmech_ros.cli.main", "simulate", "--help"], cwd=ROOT,
        capture_output=True, text=True, timeout=60).stdout
