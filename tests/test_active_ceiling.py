"""The active planner's own ceiling (``active.max_agl_m``, set from the requirement):
every planned segment stays under it, and a flight pushed above it still plans (under
the safety limit) instead of loitering for ever."""

import numpy as np

import fisherview as fv
from fisherview.planners.active import ActivePlanner, ActivePlannerConfig
from fisherview.safety import SafetyChecker, SafetyLimits
from fisherview.simulate import ActiveFlight, safe_start
from fisherview.utilities import make_utility
from fisherview.vehicle import FixedWing


def _flight(ceiling, start_agl, duration=120.0):
    terrain = fv.Terrain.synthetic("valley", resolution=10.0)
    camera = fv.Camera(720, 540, 90.0)
    imap = fv.InformationMap(terrain, camera)
    vehicle = FixedWing()
    planner = ActivePlanner(make_utility("fisher", imap), vehicle, SafetyChecker(terrain, SafetyLimits()),
                            ActivePlannerConfig(depth=2, maneuvers="5", max_agl_m=ceiling))
    start, _ = safe_start(planner.loiter_is_safe if start_agl <= (ceiling or 1e9) else
                          ActivePlanner(make_utility("fisher", fv.InformationMap(terrain, camera)), vehicle,
                                        SafetyChecker(terrain, SafetyLimits())).loiter_is_safe,
                          terrain, "sw", start_agl, vehicle.min_turn_radius_m)
    flight = ActiveFlight(planner, imap, (0.0, 0.0), duration, 0.5, 2.0, start)
    while not flight.finished:
        flight.step()
    r = flight.result()
    T = np.array(r.traj)
    agl = T[:, 3] - terrain.height_at(T[:, 1], T[:, 2])
    return agl, r.modes


def test_flights_stay_under_the_planners_ceiling():
    free, _ = _flight(None, 70.0)
    capped, modes = _flight(120.0, 70.0)
    assert free.max() > 150.0            # without a ceiling it climbs (the test can fail)
    assert capped.max() <= 120.0 + 1e-6
    assert set(modes) == {"plan"}


def test_a_flight_above_its_ceiling_keeps_planning():
    agl, modes = _flight(60.0, 120.0, duration=60.0)
    assert modes.count("plan") == len(modes)
    assert agl.min() >= SafetyLimits().clearance_m
