# The S-MDP: bootstrap ensemble of Gaussian dynamics models (MOPO / mbrl-lib defaults)
ensemble:
  num_members: 7
  num_elites: 5
  hidden: [200, 200, 200, 200]
  weight_decay: [2.5e-5, 5.0e-5, 7.5e-5, 7.5e-5, 1.0e-4]   # one per layer
  init_max_logvar: 0.5
  init_min_logvar: -10.0
  logvar_bound_coef: 0.01
train:
  lr: 1.0e-3
  batch_size: 256
  holdout_ratio: 0.2
  max_holdout: 5000     # MOPO uses 1000; 5000 gives a steadier early-stopping signal on 1M rows
  bootstrap: bootstrap  # bootstrap | permutation
  holdout_unit: auto    # rows | episodes | auto (rows for generated data, scored on another seed's dataset; episodes otherwise)
  max_epochs: null      # no epoch cap: the budget is max_gradient_steps, so a small dataset stops by early stopping
  max_gradient_steps: 77740   # S20: 20 epochs of a 1M-row dataset (19 on hopper/walker2d-medium), adopted by round 3
                              # of docs/smdp_budget.md (open-loop MSE and BiES's final score, medium trio, seeds
                              # 0-2); mixed (3M) and medium-expert (2M) cost the same (whole epochs). The 155,480-step
                              # recipe before it (the first edition's, the trade-off study's) is model=reference
  max_time_s: null      # wall-time cap in seconds
  patience: 5
  improvement: 0.01
  lr_schedule: constant # constant (MOPO) | cosine (lr -> lr_min over the epoch budget)
  lr_min: 0.0           # the cosine schedule's last learning rate
  fused_adam: false     # torch.optim.Adam(fused=True): the same update, fewer kernels
  step: autograd        # autograd (the original) | fused (hand-written gradients, fewer kernels: the same model
                        # up to float rounding, a new cache key; see torchrl_bies/models/fused_step.py)
  matmul_dtype: float32 # float32 | bfloat16 (step: fused only; mixed precision: ~4x faster matmuls on a CPU
                        # with AVX512-BF16/AMX, slower without; another model, a new cache key)
next_state: sample      # sample (a random elite's Gaussian, MOPO) | mean (elite mean)
uncertainty_members: all  # members behind r-hat, q and u: all (the paper's ensemble, MOPO's u) | elites
cache: true             # reuse the trained S-MDP for the same dataset, seed and config
snapshots: []           # gradient-step budgets below train.max_gradient_steps: while training, also cache the S-MDP
                        # each would train (the same bits), under its own key (train.max_gradient_steps=<budget>)
