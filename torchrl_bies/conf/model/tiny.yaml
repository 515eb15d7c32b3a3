# A tiny S-MDP for smoke tests and CI
defaults:
  - default
  - _self_
ensemble:
  num_members: 3
  num_elites: 2
  hidden: [32, 32]
  weight_decay: [0.0, 0.0, 0.0]
train:
  max_epochs: 2
  max_holdout: 200
