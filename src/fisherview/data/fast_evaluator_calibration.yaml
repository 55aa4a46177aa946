# Parameters of the fast evaluator (fisherview.evaluation.fast) fitted to COLMAP.
# Written by scripts/calibrate_fast_evaluator.py; FastEvaluatorConfig's defaults read it.
# Until a fit is run these are the physically motivated starting values:
#   features_per_mpx   detectable features per megapixel at a 10 cm pixel footprint
#                      (SIFT on the renderer's 1/f-like texture: a few thousand per Mpx)
#   max_view_angle_deg viewing-direction change at which the match probability reaches 0
#   max_scale_ratio    patch stretch (distance ratio x foreshortening change) at which it reaches 0
#   noise_growth       pixel noise sigma / cos(incidence)^noise_growth
parameters:
  features_per_mpx: 2000.0
  max_view_angle_deg: 50.0
  max_scale_ratio: 4.0
  noise_growth: 1.0
provenance:
  fitted: false
  note: physically motivated defaults, not yet fitted to COLMAP
  calibration_runs: []
