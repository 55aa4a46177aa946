accuracy_m: 0.5
batteries: 4
camera:
  height: 1080
  hfov_deg: 90.0
  sigma_px: 1.0
  width: 1440
camera_preset: null
candidates: 2000
command: tour
complete_fraction: 0.95
evaluator: none
forward_overlap: 0.7
max_tilt_deg: 30.0
oblique_pitch_deg: -45.0
planner: nadir-grid
safety:
  clearance_m: 30.0
  geofence_margin_m: 100.0
  max_agl_m: 120.0
scenario:
  resolution: 5.0
  roi: null
  seed: 100
  terrain: slope
  terrain_seed: 0
side_overlap: 0.3
solver: auto
vehicle:
  acceleration_mps2: 2.0
  battery_s: 1500.0
  capture: hover
  climb_rate_mps: 4.0
  cruise_speed_mps: 8.0
  descent_rate_mps: 3.0
  gimbal_pitch_max_deg: 0.0
  gimbal_pitch_min_deg: -90.0
  hover_s: 1.0
  max_speed_mps: 15.0
  photo_s: 0.5
  yaw_rate_deg_s: 60.0
