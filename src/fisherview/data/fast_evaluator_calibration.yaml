# Parameters of the fast evaluator (fisherview.evaluation.fast) fitted to COLMAP, and the
# built-in texture's measured feature density (texture_builtin).
# Written by scripts/calibrate_fast_evaluator.py; FastEvaluatorConfig's defaults read it.
parameters:
  detection_factor: 1.3262
  max_view_angle_deg: 55.0
  max_scale_ratio: 5.7771
  noise_growth: 0.45437
  noise_scale: 0.47433
  repeatability: 0.52576
  pose_sigma_m: 0.015685
provenance:
  fitted: true
  date_utc: '2026-12-20T07:51:19Z'
  fisherview_commit: 4a8c3d2b48c2568654b463ab55f6efefedb54b56
  objective: mean over runs of the mean over evaluated steps of (|dc| + |dp|) / 2
    against COLMAP
  e_max_m: 0.5
  fitted_parameters:
  - detection_factor
  - repeatability
  - noise_scale
  - noise_growth
  - pose_sigma_m
  objective_start: 0.07136
  objective_fitted: 0.03705
  start:
    detection_factor: 0.94719
    max_view_angle_deg: 55.0
    max_scale_ratio: 5.7771
    noise_growth: 0.1467
    noise_scale: 0.32695
    repeatability: 0.33508
    pose_sigma_m: 0.0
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
    mae_completeness_start: 0.0939
    mae_precision_start: 0.036
    mae_completeness_fitted: 0.0408
    mae_precision_fitted: 0.0485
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
    mae_completeness_start: 0.2029
    mae_precision_start: 0.0565
    mae_completeness_fitted: 0.0385
    mae_precision_fitted: 0.0302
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
    mae_completeness_start: 0.0251
    mae_precision_start: 0.1541
    mae_completeness_fitted: 0.0197
    mae_precision_fitted: 0.0885
  - run: benchmarks/calibration/active_sertig_d075_s100
    terrain: ../shared/data/dem/sertig.tif
    command: survey
    n_images: 120
    steps:
    - 120
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.1046
    mae_precision_start: 0.0457
    mae_completeness_fitted: 0.0241
    mae_precision_fitted: 0.0371
  - run: benchmarks/calibration/active_hinwil_d075_s100
    terrain: ../shared/data/dem/hinwil.tif
    command: survey
    n_images: 60
    steps:
    - 20
    - 40
    - 60
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.0995
    mae_precision_start: 0.0053
    mae_completeness_fitted: 0.0429
    mae_precision_fitted: 0.0165
  - run: benchmarks/calibration/grid_slope_1440px_s100
    terrain: slope
    command: tour
    n_images: 120
    steps:
    - 30
    - 60
    - 90
    - 120
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.1628
    mae_precision_start: 0.0852
    mae_completeness_fitted: 0.0151
    mae_precision_fitted: 0.0626
  - run: benchmarks/calibration/tour45_valley_s100
    terrain: valley
    command: tour
    n_images: 95
    steps:
    - 24
    - 95
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.0105
    mae_precision_start: 0.0092
    mae_completeness_fitted: 0.0538
    mae_precision_fitted: 0.0053
  - run: benchmarks/calibration/tour45_hinwil_s100
    terrain: /work/shared/data/dem/hinwil.tif
    command: tour
    n_images: 67
    steps:
    - 22
    - 44
    - 66
    - 67
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.0466
    mae_precision_start: 0.0037
    mae_completeness_fitted: 0.0652
    mae_precision_fitted: 0.0042
  validation_runs: []
  command: scripts/calibrate_fast_evaluator.py benchmarks/calibration/nbv_fisher_valley_s1
    benchmarks/calibration/active_slope_s1 benchmarks/calibration/coverage_slope_150m
    benchmarks/calibration/active_sertig_d075_s100 benchmarks/calibration/active_hinwil_d075_s100
    benchmarks/calibration/grid_slope_1440px_s100 benchmarks/calibration/tour45_valley_s100
    benchmarks/calibration/tour45_hinwil_s100 --e-max 0.5 --image-scale 0.5 --fit
    detection_factor,repeatability,noise_scale,noise_growth,pose_sigma_m --max-evals
    40 --out /work/studies/s16/cal_on.yaml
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
  shading:
    shade:
    - 0.35
    - 0.45
    - 0.55
    - 0.65
    - 0.75
    - 0.85
    - 0.95
    - 1.0
    per_mpx:
    - 27.3
    - 300.8
    - 900.5
    - 2044.0
    - 3436.7
    - 5292.9
    - 7286.7
    - 8040.3
    nz_exponent: 1.1489
    source: measured on 26 tilted planes of the built-in texture (fit rms 0.062 in
      log)
    date_utc: '2026-12-19T19:06:23Z'
    fisherview_commit: 555b7034258bc9d4e0f681688bd72dc6390b8587
