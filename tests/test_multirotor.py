"""The multirotor: validated limits, travel times against hand-computed legs, gimbal
poses, and the gimbal camera presets."""

import math

import numpy as np
import pytest

from fisherview.errors import InputError
from fisherview.multirotor import (Multirotor, heading_from_world_from_camera, leg_time_s, travel_time_matrix,
                                   world_from_camera_gimbal)
from fisherview.presets import camera_from_preset, camera_gimbal

V = Multirotor(cruise_speed_mps=8.0, acceleration_mps2=2.0, climb_rate_mps=4.0, descent_rate_mps=2.0,
               yaw_rate_deg_s=60.0)


@pytest.mark.parametrize("kw, match", [
    (dict(cruise_speed_mps=0.0), "cruise_speed"), (dict(cruise_speed_mps=20.0), "exceeds its maximum"),
    (dict(acceleration_mps2=-1.0), "acceleration"), (dict(yaw_rate_deg_s=float("nan")), "yaw_rate"),
    (dict(climb_rate_mps=0.0), "climb"), (dict(descent_rate_mps=0.0), "descent"),
    (dict(gimbal_pitch_min_deg=10.0, gimbal_pitch_max_deg=0.0), "gimbal pitch range"),
    (dict(capture="burst"), "hover or fly-through"), (dict(hover_s=-1.0), "hover_s"),
    (dict(battery_s=0.0), "battery"), (dict(takeoff="47.1"), "LAT,LON"), (dict(takeoff="95,10"), "latitude"),
])
def test_impossible_multirotors_are_refused(kw, match):
    with pytest.raises(InputError, match=match):
        Multirotor(**kw)


def test_config_round_trip():
    m = Multirotor(takeoff="46.8,9.82", capture="fly-through")
    assert Multirotor.from_dict(m.to_dict()) == m
    assert "takeoff" not in Multirotor().to_dict()
    assert m.capture_s == m.photo_s and Multirotor().capture_s == Multirotor().hover_s


def test_leg_times_by_hand():
    o = np.zeros(3)
    # 100 m at 8 m/s with 2 m/s²: 4 s up to speed (16 m), 68 m cruising (8.5 s), 4 s down: 16.5 s
    assert leg_time_s(V, o, [100, 0, 0]) == pytest.approx(16.5)
    assert leg_time_s(V, o, [60, 80, 0]) == pytest.approx(16.5)                # horizontal distance
    # 16 m is too short to reach 8 m/s: a triangle, 2 sqrt(16 / 2)
    assert leg_time_s(V, o, [16, 0, 0]) == pytest.approx(2 * math.sqrt(8))
    assert leg_time_s(V, o, [32, 0, 0]) == pytest.approx(32 / 8 + 8 / 2)         # exactly v² / a: both agree
    # fly-through: d / v
    assert leg_time_s(V, o, [100, 0, 0], stop=False) == pytest.approx(12.5)
    # climbing 80 m at 4 m/s (20 s) outlasts 3 m horizontally; descending 80 m at 2 m/s: 40 s
    assert leg_time_s(V, o, [3, 0, 80]) == pytest.approx(20.0)
    assert leg_time_s(V, [3, 0, 80], o) == pytest.approx(40.0)
    # turning 180 degrees at 60 deg/s (3 s) outlasts 2 m; 350 -> 10 is 20 degrees, not 340
    assert leg_time_s(V, o, [2, 0, 0], 0.0, 180.0) == pytest.approx(3.0)
    assert leg_time_s(V, o, o, 350.0, 10.0) == pytest.approx(20 / 60)


def test_travel_time_matrix_matches_the_legs_and_is_asymmetric_in_height():
    P = np.array([[0, 0, 100], [100, 0, 100], [100, 50, 160], [0, 50, 130]], float)
    h = np.array([0, 90, 180, 270.0])
    T = travel_time_matrix(V, P, h)
    assert T.shape == (4, 4) and np.all(np.diag(T) == 0)
    for i in range(4):
        for j in range(4):
            assert T[i, j] == pytest.approx(leg_time_s(V, P[i], P[j], h[i], h[j]))
    assert T[1, 2] == pytest.approx(60 / 4) and T[2, 1] == pytest.approx(60 / 2)


@pytest.mark.parametrize("heading, pitch", [(0, -90), (37, -90), (200, -45), (359, -10), (90, 0)])
def test_gimbal_poses_round_trip(heading, pitch):
    R = world_from_camera_gimbal(heading, pitch)
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    h, p = heading_from_world_from_camera(R[None])
    assert p[0] == pytest.approx(pitch, abs=1e-9)
    assert (h[0] - heading + 180) % 360 - 180 == pytest.approx(0, abs=1e-7)
    assert R[2, 0] == pytest.approx(0, abs=1e-12)                            # image rows level
    if pitch == -90:
        top = -R[:, 1]
        assert math.degrees(math.atan2(top[0], top[1])) % 360 == pytest.approx(heading % 360)


def test_gimbal_reach():
    v = Multirotor(gimbal_pitch_min_deg=-90, gimbal_pitch_max_deg=0)
    assert v.gimbal_reaches([-90, -45, 0]).all() and not v.gimbal_reaches([-95, 10]).any()


def test_gimbal_camera_presets():
    g = camera_gimbal("dji-mavic3e")
    assert g == {"pitch_min_deg": -90.0, "pitch_max_deg": 35.0, "dji_wpml": "m3e"}
    assert camera_gimbal("dji-m30-wide")["dji_wpml"] == "m30"
    assert camera_gimbal("dji-phantom4-rtk")["dji_wpml"] is None
    assert camera_gimbal("paper") is None and camera_gimbal("sony-rx1r-ii") is None
    p4 = camera_from_preset("dji-phantom4-rtk")
    assert (p4.width, p4.height) == (5472, 3648)
    assert p4.hfov_deg == pytest.approx(math.degrees(2 * math.atan(13.2 / 17.6)))   # 73.7 degrees
    assert camera_from_preset("dji-m30-wide").gsd_m(100) == pytest.approx(100 / (4000 / 2 / (6.4 / 9.0)), rel=1e-9)
    with pytest.raises(InputError, match="unknown camera preset"):
        camera_gimbal("nope")
