# Experiment presets (fisherview experiment KIND --preset NAME). "paper" follows Lim et
# al. 2023 (Sec. IX-X, Fig. 5, 7, 8); "quick" finishes in minutes on 2 cores.
paper:
  nbv:
    terrains: [valley, slope, sertig]
    metrics: [fisher, fisher-lookahead6, fisher-matched, fisher-matched-lookahead6, spherical, exploration, geometric,
              random]
    variants:   # a label: its metric and configuration overrides
      fisher-lookahead6: {metric: fisher, lookahead: 6}
      fisher-matched-lookahead6: {metric: fisher-matched, lookahead: 6}
    seeds: 5
    candidates: 100
    select: 50
    eval_every: 5
    width: 1440
    height: 1080
  resolution:
    terrains: [valley]
    metrics: [fisher, fisher-matched, spherical, exploration]
    seeds: 3
    candidates: 100
    select: 30
    eval_every: 5
    widths: [1440, 720, 360]
  survey:
    terrains: [valley, slope]
    planners: [active, coverage]
    seeds: 5
    duration: {valley: 400, slope: 600}
    wind: "0"
  timing:
    resolutions: [5.0, 1.0]
    repeats: 5
  survey-fair:
    # experiment survey-fair (jobs/fair_job.py): active vs the tuned and the paper's lawnmower
    terrains: [valley, slope, sertig, hinwil]
    requirements: [0.25, 0.5, 1.0]
    seeds: 5
    tune_seeds: [100, 101]
    budget_factor: 1.5
    min_budget_s: 360
    max_budget_s: 2400
    eval_every: 20
    tune_eval_resolution: 2.0
    colmap_seeds: 1
    colmap_marks: 2
    colmap_image_scale: 0.5
    # the camera's fastest trigger, seconds, for both: active images that often; the
    # lawnmower's sweep tries the forward overlap that fires that often (session 13)
    trigger_interval_s: 1.0
    sweep:
      height_factor: [0.6, 0.75, 1.0, 1.25]
      side_overlap: [0.5, 0.6, 0.75]
      lane_direction: [fastest, contour]
      crosshatch: [false, true]
      turn_images: [false, true]

quick:
  nbv:
    terrains: [valley]
    metrics: [fisher, fisher-matched, exploration]
    seeds: 2
    candidates: 40
    select: 15
    eval_every: 5
    width: 720
    height: 540
    resolution: 10.0
    eval_resolution: 4.0
  resolution:
    terrains: [valley]
    metrics: [fisher, exploration]
    seeds: 1
    candidates: 40
    select: 10
    eval_every: 5
    widths: [720, 360]
    resolution: 10.0
    eval_resolution: 4.0
  survey:
    terrains: [valley]
    planners: [active, coverage]
    seeds: 1
    duration: {valley: 120}
    wind: "0"
    depth: 2
    resolution: 10.0
    eval_resolution: 4.0
    width: 720
    height: 540
  timing:
    resolutions: [10.0]
    repeats: 3
  survey-fair:
    terrains: [valley]
    requirements: [1.0]
    seeds: 2
    tune_seed: 100
    budget_factor: 1.3
    max_budget_s: 400
    eval_every: 10
    colmap_seeds: 0
    # the camera's fastest trigger, as in the paper preset (active images every second;
    # the lawnmower's sweep also tries the overlap that fires that often)
    trigger_interval_s: 1.0
    depth: 2
    resolution: 10.0
    eval_resolution: 4.0
    width: 720
    height: 540
    sweep:
      height_factor: [1.0, 1.25]
      side_overlap: [0.75]
      lane_direction: [fastest, contour]
      crosshatch: [false]
      turn_images: [false, true]
