# @package _global_
# A few-minute smoke run: python examples/bies.py env=hopper data=medium +experiment=quick
# It sets the ensemble's layers, weight decay and epochs below itself: beside model=tiny these win (the
# members and holdout stay tiny's); `--cfg job -p model` prints the mix a command gets
data:
  num_steps: 20000
model:
  ensemble:
    hidden: [64, 64]
    weight_decay: [2.5e-5, 5.0e-5, 1.0e-4]
  train:
    max_epochs: 5
algo:
  iterations: 5
  num_pairs: 8
  num_elites: 4
  horizon: 100
  num_starts: 2
  bc:
    steps: 500
  eval:
    every: 5
    episodes: 2
  cloud_every: 1
