active:
  depth: 2
  gimbal: false
  maneuvers: '15'
  segment_s: 10.0
  view_interval_s: 2.0
camera:
  height: 540
  hfov_deg: 90.0
  sigma_px: 1.0
  width: 720
command: survey
complete:
  bound_m: 0.5
  fraction: 0.99
coverage:
  agl_m: 100.0
  forward_overlap: 0.8
  grid_angle_deg: null
  side_overlap: 0.75
duration_s: 200.0
evaluation:
  e_max:
  - 1.0
  evaluator: fast
  every: 10
  landmarks_per_cell: 2
  resolution: 2.0
information:
  criterion: E
  occlusion: true
  sigma_k_deg: 30.0
  sigma_max: 1.0
metric: fisher
planner: coverage
resolution: 10.0
roi: null
safety:
  clearance_m: 30.0
  geofence_margin_m: 400.0
  max_agl_m: 400.0
seed: 0
start:
  agl_m: 100.0
  corner: sw
terrain: valley
terrain_seed: 0
vehicle:
  airspeed_mps: 15.0
  climb_rates_mps:
  - -3.0
  - 0.0
  - 3.0
  max_bank_deg: 35.0
  min_turn_radius_m: 60.0
wind: '0'
