"""DXF in (core/dxf.py, ezdxf): each entity kind as moves, bulges as arcs, units, layers,
and the sample plate through the loop within its targets."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import ezdxf
import pytest

from pmech_ros.core import dxf
from pmech_ros.core import params as P
from pmech_ros.core.gcode import Placement
from tests.conftest import PAPER, ROOT

JOBS = ROOT / "config" / "jobs"


def drawing(tmp_path, build, units=4):
    doc = ezdxf.new(units=units)
    build(doc.modelspace())
    path = tmp_path / "part.dxf"
    doc.saveas(path)
    return path


def read(path, **job):
    p = P.override(P.load_file(PAPER), **{f"job.{k}": v for k, v in job.items()})
    return dxf.read(path, p, Placement())


def test_a_bulge_is_the_arc_it_stands_for(tmp_path):
    """bulge 1: a counter-clockwise half circle on the chord; bulge -tan(22.5 deg): a
    clockwise quarter circle."""
    def build(msp):
        msp.add_lwpolyline([(0, 0, 1.0), (10, 0, 0)], format="xyb")
        msp.add_lwpolyline([(20, 0, -math.tan(math.pi / 8)), (30, 10, 0)], format="xyb")
    moves = [m for m in read(drawing(tmp_path, build)) if m.kind == "arc"]
    half, quarter = moves
    assert half.center == pytest.approx((0.005, 0.0)) and half.ccw
    assert half.sweep == pytest.approx(math.pi)
    assert quarter.center == pytest.approx((0.030, 0.0)) and not quarter.ccw
    assert quarter.sweep == pytest.approx(-math.pi / 2)


def test_entities_units_and_layers(tmp_path):
    def build(msp):
        msp.add_line((0, 0), (1, 0), dxfattribs={"layer": "CUT"})
        msp.add_circle((2, 2), 0.5, dxfattribs={"layer": "CUT"})
        msp.add_arc((5, 0), 1, 0, 90, dxfattribs={"layer": "CUT"})
        msp.add_line((0, -1), (9, -1), dxfattribs={"layer": "DIMS"})
        msp.add_spline([(6, 0), (7, 1), (8, 0), (9, 1)], dxfattribs={"layer": "CUT"})
    path = drawing(tmp_path, build, units=1)  # inch
    moves = read(path, dxf_skip_layers="DIMS")
    cut = [m for m in moves if m.kind != "rapid"]
    assert cut[0].end == pytest.approx((0.0254, 0.0))  # 1 inch
    assert all(m.start[1] > -0.0254 * 0.5 for m in moves)  # DIMS (y = -1 in) not cut
    circle = next(m for m in cut if m.kind == "arc" and m.start == m.end)
    assert circle.length_m == pytest.approx(2 * math.pi * 0.5 * 0.0254)
    spline = [m for m in cut if "SPLINE" in m.where]
    assert len(spline) > 5 and all(m.kind == "line" for m in spline)
    only = read(path, dxf_cut_layers="DIMS")
    assert [m.kind for m in only if m.kind != "rapid"] == ["line"]


def test_an_entity_that_cannot_be_cut_is_named(tmp_path):
    def build(msp):
        msp.add_line((0, 0), (1, 0))
        msp.add_ellipse((0, 0), major_axis=(2, 0), ratio=0.5)
    with pytest.raises(dxf.DxfError, match=r"entity 2 \(ELLIPSE on layer '0'"):
        read(drawing(tmp_path, build))
    with pytest.raises(dxf.DxfError, match="nothing to cut"):
        read(drawing(tmp_path, lambda msp: msp.add_line((0, 0), (1, 0))),
             dxf_skip_layers="0")
    bad = tmp_path / "bad.dxf"
    bad.write_text("not a drawing")
    with pytest.raises(dxf.DxfError, match="bad.dxf"):
        read(bad)


def test_the_sample_plate_meets_its_targets(tmp_path):
    """A rounded outline, a hole, a slot with a spline edge at 100 mm/s on the ideal plant:
    contour error <= 10 um, energy per length within +-2 %, the acceleration limit kept."""
    r = subprocess.run([sys.executable, "-m", "pmech_ros.cli.main", "job",
                        str(JOBS / "plate.dxf"), "--config", str(PAPER), "--config",
                        str(JOBS / "plate.yaml"), "--out", str(tmp_path), "--json",
                        "--plot"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["contour_error_max_m"] <= 10e-6 and s["energy_per_length_spread"] <= 0.02
    assert s["max_path_accel_m_s2"] <= 5.0 * 1.001 and s["result"] == "ok"
    assert 0.190 < s["path_length_m"] < 0.200  # the DIMS line (40 mm) is not cut
    assert s["figures"] == [str(tmp_path / "job.png")] and (tmp_path / "job.png").stat().st_size
