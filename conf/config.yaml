# Main config: python examples/bies.py env=hopper data=medium [algo=es_wp] [seed=1]
defaults:
  - env: hopper
  - data: medium
  - model: default
  - logger: csv
  - _self_

seed: 0          # seeds data order, S-MDP training (model.train.seed follows it) and the algorithm
device: cpu      # cpu | cuda: the same code on both
progress: true   # tqdm bars
