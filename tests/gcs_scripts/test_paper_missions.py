"""The committed missions of the source papers' paths (mission_files/) are what the generator
makes, and they fly the papers' geometry: checked in metres through the WGS-84 tangent plane at
the planned home."""
from __future__ import annotations

import math
import os
import re
import subprocess
import sys

import pytest

from gcs_scripts.make_paper_missions import PX4_DEFAULT_HOME, main, write_paper_missions
from gcs_scripts.mission_file import read_mission_file
from gcs_scripts.mission_plan import NAV_LAND, NAV_LOITER_TIME, NAV_TAKEOFF, NAV_WAYPOINT
from gcs_scripts.paper_paths import PAPER_PATHS, figure_eight_times
from quadsitl.geodesy import LocalTangentPlane
from tests.conftest import REPO

MISSION_DIR = os.path.join(REPO, "mission_files")
NAMES = [p.name for p in PAPER_PATHS]
FORMATS = (".plan", ".waypoints")
TOL_M = 0.1   # degE7 storage rounds to ~1 cm


def load(name: str, suffix: str):
    return read_mission_file(os.path.join(MISSION_DIR, name + suffix))


def ned_points(plan) -> list[tuple[float, float, float]]:
    """(north, east, altitude above home) of every item, in metres."""
    home = plan.home
    ltp = LocalTangentPlane(home.lat_deg, home.lon_deg, home.alt_amsl_m)
    out = []
    for item in plan.mission:
        n, e, _ = ltp.ned_from_geodetic(item.lat_deg, item.lon_deg, home.alt_amsl_m + item.z)
        out.append((n, e, item.z))
    return out


def path_points(name: str, suffix: str) -> list[tuple[float, float]]:
    """The waypoints between takeoff and land, horizontal (north, east)."""
    return [(n, e) for n, e, _ in ned_points(load(name, suffix))[1:-1]]


def test_committed_files_are_exactly_what_the_generator_writes(tmp_path):
    assert main(["--out", str(tmp_path)]) == 0
    generated = sorted(os.listdir(tmp_path))
    assert generated == sorted(n + s for n in NAMES for s in FORMATS)
    committed = sorted(f for f in os.listdir(MISSION_DIR) if f != "README.md")
    assert committed == generated
    for f in generated:
        with open(tmp_path / f) as a, open(os.path.join(MISSION_DIR, f)) as b:
            assert a.read() == b.read(), (f"{f} differs: "
                                          "rerun make_paper_missions --out mission_files")


@pytest.mark.parametrize("suffix", FORMATS)
@pytest.mark.parametrize("name", NAMES)
def test_every_paper_mission_takes_off_at_home_and_lands(name, suffix):
    plan = load(name, suffix)
    assert plan.home == PX4_DEFAULT_HOME
    commands = [i.command for i in plan.mission]
    assert commands[0] == NAV_TAKEOFF and commands[-1] == NAV_LAND
    assert set(commands[1:-1]) <= {NAV_WAYPOINT, NAV_LOITER_TIME}
    assert {i.frame for i in plan.mission} == {6}                 # GLOBAL_RELATIVE_ALT_INT
    n, e, _ = ned_points(plan)[0]
    assert math.hypot(n, e) < TOL_M
    last_wp, land = ned_points(plan)[-2:]
    assert math.dist(last_wp[:2], land[:2]) < TOL_M and land[2] == 0.0
    assert not plan.fence and not plan.rally


@pytest.mark.parametrize("suffix", FORMATS)
def test_square_has_four_10_m_legs_at_right_angles(suffix):
    pts = [(0.0, 0.0)] + path_points("quadrotor_model_square", suffix)
    legs = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts, pts[1:])]
    assert len(legs) == 4
    for dn, de in legs:
        assert abs(math.hypot(dn, de) - 10.0) < TOL_M
    for (a, b), (c, d) in zip(legs, legs[1:]):
        assert abs(a * c + b * d) < 1.0                         # dot product ≈ 0: 90°
    assert math.hypot(*pts[-1]) < TOL_M                          # closed at home
    assert {i.z for i in load("quadrotor_model_square", suffix).mission[1:-1]} == {5.0}


@pytest.mark.parametrize("suffix", FORMATS)
def test_cross_goes_10_m_out_along_each_axis_and_back(suffix):
    pts = path_points("quadrotor_model_cross", suffix)
    tips, centres = pts[0::2], pts[1::2]
    for (n, e), (tn, te) in zip(tips, [(10, 0), (0, 10), (-10, 0), (0, -10)]):
        assert abs(n - tn) < TOL_M and abs(e - te) < TOL_M
    assert all(math.hypot(*c) < TOL_M for c in centres)


@pytest.mark.parametrize("suffix", FORMATS)
def test_lemniscate_points_lie_on_the_bernoulli_curve(suffix):
    a = 10.0
    pts = path_points("quadrotor_model_lemniscate", suffix)
    assert len(pts) == 17 and math.dist(pts[0], pts[-1]) < TOL_M   # 16 samples, closed
    for x, y in pts:
        r2 = x * x + y * y
        # (x² + y²)² = a² (x² − y²); a 1 cm error moves either side by < 2 a³ · 0.01 m.
        assert abs(r2 * r2 - a * a * (x * x - y * y)) < 2 * a ** 3 * 0.01
    assert abs(max(x for x, _ in pts) - a) < TOL_M and abs(min(x for x, _ in pts) + a) < TOL_M


@pytest.mark.parametrize("suffix", FORMATS)
@pytest.mark.parametrize("name,radius_m", [("quadrotor_model_circle_r10", 10.0),
                                           ("nmpc_vs_pid_circle_r5", 5.0)])
def test_circles_have_16_points_on_their_radius(name, radius_m, suffix):
    pts = path_points(name, suffix)
    assert len(pts) == 17 and math.dist(pts[0], pts[-1]) < TOL_M
    for n, e in pts:
        assert abs(math.hypot(n, e) - radius_m) < TOL_M
    chords = [math.dist(p, q) for p, q in zip(pts, pts[1:])]
    assert max(chords) - min(chords) < TOL_M                     # evenly spaced


@pytest.mark.parametrize("suffix", FORMATS)
def test_figure_eight_follows_the_nmpc_chapter_equations(suffix):
    pts = path_points("nmpc_vs_pid_figure_eight", suffix)
    times = figure_eight_times(24)
    assert len(pts) == len(times) == 25
    for (x, y), t in zip(pts, times):
        assert abs(x - 5.0 * math.sin(0.5 * t)) < TOL_M
        assert abs(y - 3.5 * math.sin(t)) < TOL_M


@pytest.mark.parametrize("suffix", FORMATS)
def test_hover_climbs_to_1_m_holds_10_s_and_lands_at_home(suffix):
    plan = load("quadrotor_model_hover_1m", suffix)
    takeoff, hold, land = plan.mission
    assert takeoff.z == 1.0 and (hold.command, hold.param1, hold.z) == (NAV_LOITER_TIME, 10.0, 1.0)
    assert (takeoff.x, takeoff.y) == (hold.x, hold.y) == (land.x, land.y)


def test_generator_writes_into_a_new_directory(tmp_path):
    written = write_paper_missions(str(tmp_path / "new"))
    assert len(written) == 2 * len(PAPER_PATHS) and all(os.path.exists(w) for w in written)


def test_the_old_tool_name_still_writes_the_same_missions(tmp_path):
    """``python -m gcs_scripts.make_seed_missions`` (the name before the papers were named by
    subject) is kept for scripts that call it: same files, under the new names."""
    r = subprocess.run([sys.executable, "-m", "gcs_scripts.make_seed_missions",
                        "--out", str(tmp_path)], cwd=REPO, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(tmp_path)) == sorted(n + s for n in NAMES for s in FORMATS)
    for f in os.listdir(tmp_path):
        with open(tmp_path / f) as a, open(os.path.join(MISSION_DIR, f)) as b:
            assert a.read() == b.read(), f


def test_the_readme_maps_every_old_file_name_to_an_existing_mission():
    """mission_files/README.md tells users the new name of each file first named by the
    papers' numbers; no copy under an old name is kept."""
    with open(os.path.join(MISSION_DIR, "README.md")) as f:
        renamed = dict(re.findall(r"^\| `(seed\d{3}_\w+)` \| `(\w+)` \|$", f.read(), re.M))
    assert len(renamed) == len([n for n in NAMES if n != "square"])
    assert sorted(renamed.values()) == sorted(n for n in NAMES if n != "square")
    for old in renamed:
        assert not any(os.path.exists(os.path.join(MISSION_DIR, old + s)) for s in FORMATS), old
