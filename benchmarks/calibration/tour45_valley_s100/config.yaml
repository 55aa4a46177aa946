accuracy_m: 0.5
batteries: 4
camera:
  height: 3956
  hfov_deg: 70.23376282179609
  sigma_px: 1.0
  width: 5280
camera_preset: dji-mavic3e
candidates: 2000
command: tour
complete_bound_m: 0.125
complete_fraction: 0.98
evaluator: none
forward_overlap: 0.8
max_tilt_deg: 45.0
metric: fisher-matched
oblique_pitch_deg: -45.0
planner: fisher
safety:
  clearance_m: 30.0
  geofence_margin_m: 100.0
  max_agl_m: 120.0
scenario:
  resolution: 5.0
  roi: null
  seed: 100
  terrain: valley
  terrain_seed: 0
side_overlap: 0.7
solver: auto
vehicle:
  acceleration_mps2: 2.0
  battery_s: 1500.0
  capture: fly-through
  climb_rate_mps: 4.0
  cruise_speed_mps: 8.0
  descent_rate_mps: 3.0
  gimbal_pitch_max_deg: 0.0
  gimbal_pitch_min_deg: -90.0
  hover_s: 1.0
  max_speed_mps: 15.0
  photo_s: 0.5
  yaw_rate_deg_s: 60.0
