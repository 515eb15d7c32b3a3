# @package _global_
# MOPO's own budget (GPU-sized): 1000 epochs x 1000 steps, 50k branched rollouts per round
mopo:
  epochs: 1000
  rollout_batch: 50000
  model_buffer: 2500000
