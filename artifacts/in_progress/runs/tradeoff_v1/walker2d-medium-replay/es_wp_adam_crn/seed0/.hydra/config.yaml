env:
  name: walker2d
data:
  level: medium-replay
  source: generated
  dataset_id: null
  path: null
  num_steps: 1000000
  seed: 0
  nonfinite: raise
  actions_out_of_bounds: warn
model:
  ensemble:
    num_members: 7
    num_elites: 5
    hidden:
    - 200
    - 200
    - 200
    - 200
    weight_decay:
    - 2.5e-05
    - 5.0e-05
    - 7.5e-05
    - 7.5e-05
    - 0.0001
    init_max_logvar: 0.5
    init_min_logvar: -10.0
    logvar_bound_coef: 0.01
  train:
    lr: 0.001
    batch_size: 256
    holdout_ratio: 0.2
    max_holdout: 5000
    bootstrap: bootstrap
    holdout_unit: auto
    max_epochs: null
    max_gradient_steps: 155480
    max_time_s: null
    patience: 5
    improvement: 0.01
    lr_schedule: constant
    lr_min: 0.0
    fused_adam: false
  next_state: sample
  uncertainty_members: all
  cache: true
algo:
  policy:
    hidden:
    - 64
    - 64
    activation: tanh
  bc:
    enabled: true
    steps: 20000
    batch_size: 256
    lr: 0.001
    holdout: 5000
  eval:
    every: 10
    episodes: 10
  name: es_wp_adam_crn
  searcher: bies
  objective: penalized
  iterations: 100
  num_pairs: 32
  num_elites: 16
  sigma: 0.02
  lr: 0.005
  optimizer: adam
  alpha: null
  grad_normalization: none
  scale_ema: 0.05
  weighting: mgda
  constraint_delta: 1.0
  dual_lr: 0.5
  multiplier_init: 1.0
  cagrad_c: 0.5
  lr_decay: 1.0
  sigma_decay: 1.0
  crn: pairs
  lcb_k: null
  diag_starts: 8
  q_average: horizon
  penalty_lambda: 1.0
  horizon: 1000
  num_starts: 4
  rollout: fused
  compile: false
  cloud_every: 10
logger:
  backend: csv
  project: torchrl_bies
seed: 0
device: cpu
progress: true
threads: auto
resume: true
