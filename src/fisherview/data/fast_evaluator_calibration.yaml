# Parameters of the fast evaluator (fisherview.evaluation.fast) fitted to COLMAP, and the
# built-in texture's measured feature density (texture_builtin).
# Written by scripts/calibrate_fast_evaluator.py; FastEvaluatorConfig's defaults read it.
parameters:
  detection_factor: 0.94719
  max_view_angle_deg: 55.0
  max_scale_ratio: 5.7771
  noise_growth: 0.1467
  noise_scale: 0.32695
  repeatability: 0.33508
provenance:
  fitted: true
  date_utc: '2026-12-18T15:33:05Z'
  fisherview_commit: 63fd0a49c7c98b98249f15873ccaf5ea83f184d2
  objective: mean over runs of the mean over evaluated steps of (|dc| + |dp|) / 2
    against COLMAP
  e_max_m: 0.5
  fitted_parameters:
  - detection_factor
  - repeatability
  - noise_scale
  objective_start: 0.07012
  objective_fitted: 0.0445
  start:
    detection_factor: 1.0646
    max_view_angle_deg: 55.0
    max_scale_ratio: 5.7771
    noise_growth: 0.1467
    noise_scale: 0.50791
    repeatability: 0.6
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
    mae_completeness_start: 0.0362
    mae_precision_start: 0.1247
    mae_completeness_fitted: 0.01
    mae_precision_fitted: 0.0383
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
    mae_completeness_start: 0.0327
    mae_precision_start: 0.0716
    mae_completeness_fitted: 0.0378
    mae_precision_fitted: 0.0255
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
    mae_completeness_start: 0.0565
    mae_precision_start: 0.0714
    mae_completeness_fitted: 0.0093
    mae_precision_fitted: 0.0908
  - run: benchmarks/calibration/active_sertig_d075_s100
    terrain: ../shared/data/dem/sertig.tif
    command: survey
    n_images: 120
    steps:
    - 40
    - 80
    - 120
    image_scale: 0.5
    colmap_poses: estimated
    mae_completeness_start: 0.0271
    mae_precision_start: 0.0538
    mae_completeness_fitted: 0.0238
    mae_precision_fitted: 0.0481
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
    mae_completeness_start: 0.1568
    mae_precision_start: 0.0704
    mae_completeness_fitted: 0.1411
    mae_precision_fitted: 0.0204
  validation_runs: []
  command: scripts/calibrate_fast_evaluator.py benchmarks/calibration/nbv_fisher_valley_s1
    benchmarks/calibration/active_slope_s1 benchmarks/calibration/coverage_slope_150m
    benchmarks/calibration/active_sertig_d075_s100 benchmarks/calibration/active_hinwil_d075_s100
    --e-max 0.5 --image-scale 0.5 --fit detection_factor,repeatability,noise_scale
    --max-evals 18 --out src/fisherview/data/fast_evaluator_calibration.yaml
  note: 'session 10 model: detection from the scene''s measured feature density (texture_builtin
    on the built-in terrains, measured per DEM + orthophoto with its map), COLMAP''s
    cap on features per image, noise_scale and repeatability. Fits of the session:
    without the map (detection_factor, noise_scale, noise_growth; J 0.0678 -> 0.0664,
    sets noise_growth); with the map (detection_factor, noise_scale; 0.0703); this
    one adds repeatability (detection_factor, repeatability, noise_scale; 0.0701 ->
    0.0445). max_view_angle_deg and max_scale_ratio are kept from the session-5 fit.'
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
