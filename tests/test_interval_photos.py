"""Interval photos of multirotor tours (``--photo-interval``): where they fall on a leg,
how the selection commits them, and what the run folder and the missions hold."""

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fisherview.cli import main
from fisherview.multirotor import Multirotor, interval_photos, leg_time_s, world_from_camera_gimbal
from fisherview.planners.interval import IntervalPhotos
from fisherview.planners.tour import GainCache, TourLegs, select_views
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.terrain import Terrain


def _reference(v, a, b, ha, hb, pa, pb, s):
    """The obvious loop: a photo every s seconds after leaving a, while one more interval
    still fits before b's photo; everything moves linearly in time along the leg."""
    T = float(leg_time_s(v, a, b, ha, hb))
    out, t = [], s
    while t <= T - s + 1e-9 * T:
        f = t / T
        turn = hb - ha
        while turn > 180:
            turn -= 360
        while turn < -180:
            turn += 360
        out.append((np.asarray(a) + f * (np.asarray(b) - np.asarray(a)), (ha + f * turn) % 360, pa + f * (pb - pa), t))
        t += s
    return out


coord = st.floats(-300, 300)


@settings(max_examples=80, deadline=None)
@given(a=st.tuples(coord, coord, st.floats(50, 150)), b=st.tuples(coord, coord, st.floats(50, 150)),
       ha=st.floats(0, 359.9), hb=st.floats(0, 359.9), pa=st.floats(-90, -30), pb=st.floats(-90, -30),
       s=st.floats(0.7, 6.0), hover=st.booleans())
def test_interval_photos_match_the_obvious_loop(a, b, ha, hb, pa, pb, s, hover):
    v = Multirotor(capture="hover" if hover else "fly-through")
    P, h, p, t = interval_photos(v, a, b, ha, hb, pa, pb, s)
    ref = _reference(v, a, b, ha, hb, pa, pb, s)
    assert len(t) == len(ref)
    T = float(leg_time_s(v, a, b, ha, hb))
    for k, (rp, rh, rpitch, rt) in enumerate(ref):
        assert t[k] == pytest.approx(rt) and t[k] <= T - s + 1e-6
        assert np.allclose(P[k], rp)
        assert abs((h[k] - rh + 180) % 360 - 180) < 1e-6 and p[k] == pytest.approx(rpitch)
    if len(t) > 1:
        assert np.allclose(np.diff(t), s)
    # never past the turn: every photo's heading is within the short arc from a to b
    arc = abs((hb - ha + 180) % 360 - 180)
    for x in h:
        assert abs((x - ha + 180) % 360 - 180) <= arc + 1e-6


def test_no_interval_no_photos_and_short_legs_none():
    v = Multirotor(capture="fly-through", cruise_speed_mps=8.0)
    assert len(interval_photos(v, (0, 0, 100), (400, 0, 100), 0, 0, -90, -90, None)[3]) == 0
    # 16 m at 8 m/s: 2 s, no room for a 2 s interval before the next view's photo
    assert len(interval_photos(v, (0, 0, 100), (16, 0, 100), 0, 0, -90, -90, 2.0)[3]) == 0
    # 80 m: 10 s, photos at 2, 4, 6, 8 s
    _, _, _, t = interval_photos(v, (0, 0, 100), (80, 0, 100), 0, 0, -90, -90, 2.0)
    assert list(t) == [2.0, 4.0, 6.0, 8.0]


class _EveryGain:
    """The utility with every candidate's gain recomputed at each step."""

    local_gains = False

    def __init__(self, u):
        self._u = u

    def __getattr__(self, name):
        return getattr(self._u, name)


def _valley_setup(n=150):
    from fisherview.camera import PAPER_CAMERA
    from fisherview.information import InformationMap
    from fisherview.jobs.tour_job import takeoff_point
    from fisherview.planners.tour import gimbal_candidates
    terrain = Terrain.synthetic("valley", resolution=20.0)
    v = Multirotor(battery_s=900.0, capture="fly-through")
    checker = SafetyChecker(terrain, SafetyLimits())
    home = takeoff_point(terrain, v, checker)
    P, R, heading, pitch, _ = gimbal_candidates(terrain, v, n, 3, (60.0, 100.0), 45.0)

    def fresh():
        imap = InformationMap(terrain, PAPER_CAMERA, sigma_max=1.0)
        return imap, imap.observations((P, R)), TourLegs(v, checker, home, P, heading)
    return fresh, heading, pitch


def test_selection_commits_each_legs_photos_exactly():
    from fisherview.utilities import make_utility
    fresh, heading, pitch = _valley_setup()
    runs = []
    for local in (True, False):
        imap, obs, legs = fresh()
        u = make_utility("fisher-matched", imap, 0, initial_pair=False)
        photos = IntervalPhotos(imap, legs, heading, pitch, 2.0)
        sel = select_views(u if local else _EveryGain(u), obs, legs, 2, 0.25, 0.99, max_views=20, photos=photos)
        runs.append((sel, u))
    (a, ua), (b, ub) = runs
    # recomputing only the gains of candidates sharing a cell with the view or its photos is exact
    assert a.batteries == b.batteries and [r["gain"] for r in a.rows] == [r["gain"] for r in b.rows]
    # the utility holds the views and each leg's photos in flight order: a replay gives the same map
    imap, obs, legs = fresh()
    r = make_utility("fisher-matched", imap, 0, initial_pair=False)
    photos = IntervalPhotos(imap, legs, heading, pitch, 2.0)
    n_photos = 0
    for route in a.batteries:
        for k, c in enumerate(route):
            r.commit(obs, [c])
            if k:
                P, R, _, _, t = photos.of_leg(route[k - 1], c)
                if len(t):
                    r.commit(imap.observations((P, R)), np.arange(len(t)))
                    n_photos += len(t)
    assert n_photos > 0
    assert np.array_equal(r.b, ua.b) and r.uncertainty() == ua.uncertainty()
    # and the photos changed the selection: without them the same steps gain differently
    imap, obs, legs = fresh()
    c = select_views(make_utility("fisher-matched", imap, 0, initial_pair=False), obs, legs, 2, 0.25, 0.99,
                     max_views=20)
    assert [r["gain"] for r in c.rows] != [r["gain"] for r in a.rows]


def test_photo_gains_dirty_only_what_they_see():
    from fisherview.utilities import make_utility
    fresh, heading, pitch = _valley_setup(80)
    imap, obs, legs = fresh()
    u = make_utility("fisher-matched", imap, 0, initial_pair=False)
    gains = GainCache(u, obs, len(obs))
    avail = np.ones(len(obs), dtype=bool)
    gains.current()
    photos = IntervalPhotos(imap, legs, heading, pitch, 1.0)
    far = int(np.argmax(np.linalg.norm(legs.P[:, :2] - legs.P[0, :2], axis=1)))
    for a, b in ((0, far), (far, 1)):
        gains.commit(b, avail)
        avail[b] = False
        assert photos.commit(u, gains, a, b, avail) > 0
        assert np.array_equal(gains.current()[avail], np.asarray(u.gains(obs))[avail])


# ------------------------------------------------------------------ the run folder and the missions
TOUR = ["tour", "--vehicle", "multirotor", "--terrain", "valley", "--resolution", "10", "--accuracy", "0.2",
        "--candidates", "120", "--quiet", "--camera", "dji-mavic3e", "--batteries", "2", "--battery-time", "240",
        "--vertical-datum", "AMSL"]


@pytest.fixture(scope="module")
def photo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tour") / "run"
    assert main([*TOUR, "--photo-interval", "2", "--evaluator", "fast", "--out", str(out)]) == 0
    return out


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_tour_with_interval_photos(photo_run):
    s = json.loads((photo_run / "summary.json").read_text())
    views, flight = _rows(photo_run / "views.csv"), _rows(photo_run / "flight.csv")
    kinds = [r["kind"] for r in views]
    assert s["images"] == len(views) == len(flight) and s["views"] == kinds.count("view") > 3
    assert s["interval_photos"] == kinds.count("interval") > 0 and s["photo_interval_s"] == 2.0
    assert s["min_clearance_m"] >= 30.0
    for b in {r["battery"] for r in views}:
        rs = [r for r in views if r["battery"] == b]
        assert rs[0]["kind"] == rs[-1]["kind"] == "view"        # a battery starts and ends at views
        t = np.array([float(r["t"]) for r in rs])
        assert np.all(np.diff(t) > 0)
        last_photo = -math.inf
        for k, r in enumerate(rs):
            if r["kind"] == "interval":
                assert int(r["candidate"]) == -1
                assert float(r["t"]) - last_photo >= 2.0 - 1e-6      # the camera's interval
                # on the straight leg between the views around it
                a = next(x for x in reversed(rs[:k]) if x["kind"] == "view")
                c = next(x for x in rs[k + 1:] if x["kind"] == "view")
                A, C, X = (np.array([float(x[q]) for q in "xyz"]) for x in (a, c, r))
                f = np.dot(X - A, C - A) / np.dot(C - A, C - A)
                assert 0 < f < 1 and np.allclose(A + f * (C - A), X, atol=1e-6)
                R = world_from_camera_gimbal(float(r["heading_deg"]), float(r["gimbal_pitch_deg"]))
                from fisherview.camera import quaternion_from_matrix
                assert np.allclose(np.abs(quaternion_from_matrix(R)),
                                   np.abs([float(r[q]) for q in ("qw", "qx", "qy", "qz")]), atol=1e-9)
            last_photo = float(r["t"]) + (0.5 if r["kind"] == "view" else 0.0)
    ft = np.array([float(r["t_s"]) for r in flight])
    assert np.all(np.diff(ft) > 0)
    # the judge and the summary's map see every image
    assert 0 <= s["fast_completeness"] <= 1 and s["complete_at_bound"] > 0


def test_interval_photos_are_missions_waypoints_with_a_photo(photo_run, tmp_path):
    views = _rows(photo_run / "views.csv")
    out = tmp_path / "qgc"
    assert main(["export", str(photo_run), "--format", "qgc-plan", "--out", str(out)]) == 0
    n = 0
    for b in sorted({r["battery"] for r in views}):
        plan = json.loads((out / f"flight{int(b):02d}.plan").read_text())
        n += sum(1 for i in plan["mission"]["items"] if i["command"] == 2000)     # MAV_CMD_IMAGE_START_CAPTURE
    assert n == len(views)


def test_without_the_option_nothing_changes(tmp_path):
    out = tmp_path / "run"
    assert main([*TOUR, "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["interval_photos"] == 0 and s["photo_interval_s"] is None
    assert {r["kind"] for r in _rows(out / "views.csv")} == {"view"}
    assert "photo_interval_s" not in (out / "config.yaml").read_text()


@pytest.mark.parametrize("value", ["0.5", "0", "-2", "nan", "inf"])
def test_an_impossible_interval_is_refused(tmp_path, capsys, value):
    out = tmp_path / "run"
    assert main([*TOUR, "--photo-interval", value, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "--photo-interval must be at least 0.7 s" in err[0]
    assert not out.exists()


def _world(crs, lat, lon):
    from pyproj import Transformer
    x, y = Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(np.asarray(lon), np.asarray(lat))
    return np.column_stack([x, y])


def _fly_timers(W, timer, views, S):
    """The photos a camera timer takes on the exported waypoints ``W`` ((n, 3), world
    frame; ``timer`` (n,) seconds or NaN) when the aircraft flies each view-to-view leg
    as the tour's model does (evenly, in the planned leg time): a photo every S seconds
    after the timer's waypoint until the next waypoint."""
    vx = np.array([[float(r[q]) for q in "xyz"] for r in views])
    out = []
    for k in np.flatnonzero(~np.isnan(timer)):
        a = int(np.argmin(np.linalg.norm(vx - W[k], axis=1)))           # the view starting the leg
        assert np.linalg.norm(vx[a] - W[k]) < 0.05
        b = next(j for j in range(a + 1, len(views)) if views[j]["kind"] == "view")
        shots = views[a + 1:b]
        T = float(views[b]["t"]) - (float(shots[0]["t"]) - S)
        speed = np.linalg.norm(vx[b] - vx[a]) / T                          # along the straight leg
        seg = np.linalg.norm(W[k + 1] - W[k])
        j = 1
        while j * S * speed < seg:
            out.append(W[k] + (j * S * speed / seg) * (W[k + 1] - W[k]))
            j += 1
    return np.array(out).reshape(-1, 3)


@pytest.mark.parametrize("fmt", ["dji-wpml", "litchi"])
def test_timer_exports_take_the_planned_interval_photos(photo_run, tmp_path, fmt):
    """Exported as the camera's timer, the missions photograph every view at a waypoint,
    and the timers, flown as planned, take the planned interval photos where the tour put
    them, no more."""
    import zipfile
    from xml.etree import ElementTree as ET
    views = _rows(photo_run / "views.csv")
    s = json.loads((photo_run / "summary.json").read_text())
    z0 = s["takeoff_xyz"][2]
    out = tmp_path / fmt
    assert main(["export", str(photo_run), "--format", fmt, "--interval-photos", "timer", "--out", str(out)]) == 0
    man = json.loads((out / "missions.json").read_text())
    assert man["interval_photos"] == "timer" and man["photo_interval_s"] == 2.0
    for b in sorted({r["battery"] for r in views}):
        rs = [r for r in views if r["battery"] == b]
        files = [f for f in man["files"] if f["battery"] == int(b)]
        W, timer, photo = [], [], []
        for f in files:
            if fmt == "litchi":
                with open(out / f["file"], newline="") as fh:
                    rows = list(csv.DictReader(fh))
                assert len(rows) <= 99
                xy = _world(s["crs"], [float(r["latitude"]) for r in rows], [float(r["longitude"]) for r in rows])
                z = [float(r["altitude(m)"]) + z0 for r in rows]
                t = [float(r["photo_timeinterval"]) for r in rows]
                ph = [r["actiontype1"] == "1" for r in rows]
            else:
                with zipfile.ZipFile(out / f["file"]) as zf:
                    root = ET.fromstring(zf.read("wpmz/waylines.wpml"))
                K, WP = "{http://www.opengis.net/kml/2.2}", "{http://www.dji.com/wpmz/1.0.2}"
                marks = root.findall(f"{K}Document/{K}Folder/{K}Placemark")
                ll = np.array([[float(v) for v in p.find(f"{K}Point/{K}coordinates").text.split(",")] for p in marks])
                xy = _world(s["crs"], ll[:, 1], ll[:, 0])
                z = [float(p.find(f"{WP}executeHeight").text) + z0 for p in marks]
                t, ph = [], []
                for p in marks:
                    trig = {g.find(f"{WP}actionTrigger/{WP}actionTriggerType").text:
                            g.find(f"{WP}actionTrigger/{WP}actionTriggerParam") for g in p.findall(f"{WP}actionGroup")}
                    t.append(float(trig["multipleTiming"].text) if "multipleTiming" in trig else -1)
                    ph.append("reachPoint" in trig)
            Wf = np.column_stack([xy, z])
            skip = 1 if W else 0                      # a part starts where the previous ended
            W += list(Wf[skip:])
            timer += [x if x > 0 else np.nan for x in t[skip:]]
            photo += ph[skip:]
        W, timer = np.array(W), np.array(timer)
        vs = [r for r in rs if r["kind"] == "view"]
        shot = W[np.array(photo)]
        np.testing.assert_allclose(shot, [[float(r[q]) for q in "xyz"] for r in vs], atol=0.02)
        planned = np.array([[float(r[q]) for q in "xyz"] for r in rs if r["kind"] == "interval"]).reshape(-1, 3)
        flown = _fly_timers(W, timer, rs, 2.0)
        assert len(flown) == len(planned) > 0
        np.testing.assert_allclose(flown, planned, atol=0.05)
    assert sum(f["photo_waypoints"] for f in man["files"]) == sum(r["kind"] == "view" for r in views)


def test_a_plan_takes_no_timer_and_litchi_takes_timers_by_default(photo_run, tmp_path, capsys):
    out = tmp_path / "qgc"
    assert main(["export", str(photo_run), "--format", "qgc-plan", "--interval-photos", "timer",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "as waypoints, not as a camera timer" in err[0]
    assert not out.exists()
    assert main(["export", str(photo_run), "--format", "litchi", "--out", str(tmp_path / "l")]) == 0
    man = json.loads((tmp_path / "l" / "missions.json").read_text())
    assert man["interval_photos"] == "timer" and sum(f["timers"] for f in man["files"]) > 0
    assert "stops at every waypoint with a photo action" in man["litchi_note"]
