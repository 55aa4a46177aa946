# Parameters of the fast evaluator (fisherview.evaluation.fast) fitted to COLMAP, and the
# built-in texture's measured feature density (texture_builtin).
# Written by scripts/calibrate_fast_evaluator.py; FastEvaluatorConfig's defaults read it.
parameters:
  detection_factor: 1.0
  max_view_angle_deg: 55.0
  max_scale_ratio: 5.7771
  noise_growth: 0.0
  noise_scale: 0.5
provenance:
  fitted: true
  date_utc: '2026-12-16T14:36:56Z'
  fisherview_commit: e7db9935fd889850c8880d91ecf08648c7b26d05
  objective: mean over runs of the mean over evaluated steps of (|dc| + |dp|) / 2
    against COLMAP
  e_max_m: 1.0
  fitted_parameters:
  - features_per_mpx
  - max_view_angle_deg
  - max_scale_ratio
  - noise_growth
  objective_start: 0.17664
  objective_fitted: 0.09127
  start:
    features_per_mpx: 2000.0
    max_view_angle_deg: 50.0
    max_scale_ratio: 4.0
    noise_growth: 1.0
  calibration_runs:
  - run: benchmarks/calibration/nbv_fisher_valley_s1
    terrain: valley
    command: nbv
    n_images: 30
    steps:
    - 10
    - 20
    - 30
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.0915
    mae_precision_start: 0.18
    mae_completeness_fitted: 0.0665
    mae_precision_fitted: 0.094
  - run: benchmarks/calibration/coverage_slope_150m
    terrain: slope
    command: survey
    n_images: 70
    steps:
    - 10
    - 20
    - 30
    - 40
    - 50
    - 60
    - 70
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.1332
    mae_precision_start: 0.1778
    mae_completeness_fitted: 0.1051
    mae_precision_fitted: 0.1338
  - run: benchmarks/calibration/active_slope_s1
    terrain: slope
    command: survey
    n_images: 95
    steps:
    - 20
    - 40
    - 60
    - 80
    - 95
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.3605
    mae_precision_start: 0.1168
    mae_completeness_fitted: 0.0763
    mae_precision_fitted: 0.0719
  validation_runs: []
  command: scripts/calibrate_fast_evaluator.py benchmarks/calibration/nbv_fisher_valley_s1
    benchmarks/calibration/coverage_slope_150m benchmarks/calibration/active_slope_s1
    --image-scale 0.5 --max-evals 40
texture_builtin:
  footprint_m:
  - 0.035
  - 0.07
  - 0.14
  - 0.28
  - 0.56
  features_per_mpx:
  - 815.3
  - 1980.5
  - 3743.6
  - 5294.5
  - 6388.9
  source: built-in texture, measured on the valley's truth
  date_utc: '2026-12-18T14:19:21Z'
  fisherview_commit: b3fd2caa279783f0dc15042df56ec994ea0b301e
