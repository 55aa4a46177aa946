agl_m:
- 50.0
- 150.0
camera:
  height: 1080
  hfov_deg: 90.0
  sigma_px: 1.0
  width: 1440
candidates: 100
command: nbv
evaluation:
  e_max:
  - 1.0
  evaluator: none
  every: 5
  landmarks_per_cell: 2
  resolution: 1.0
information:
  criterion: E
  occlusion: true
  sigma_k_deg: 30.0
  sigma_max: 1.0
metric: fisher
resolution: 5.0
roi: null
seed: 1
select: 30
terrain: valley
terrain_seed: 0
tilt_deg: 45.0
