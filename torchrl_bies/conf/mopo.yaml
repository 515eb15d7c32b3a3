# MOPO with TorchRL's SAC on the project's S-MDP: python examples/mopo.py env=hopper data=medium
# mopo.penalty=0 gives MBPO. +mopo_preset=paper for MOPO's own budget.
defaults:
  - env: hopper
  - data: medium
  - model: default
  - logger: csv
  - _self_

seed: 0
device: cpu
progress: true
threads: auto    # torch threads: auto = the CPUs this process may use / the launcher's n_jobs; or an int
resume: true     # continue from checkpoint.pt in the run directory if there is one

mopo:
  horizon: null          # h; null: MOPO's published choice for the task (table below)
  penalty: null          # lambda; null: MOPO's published choice; 0: MBPO
  epochs: 30             # CPU-sized budget (MOPO: 1000)
  steps_per_epoch: 1000  # SAC gradient steps per epoch
  rollout_every: 250     # gradient steps between two rounds of branched rollouts
  rollout_batch: 2000    # branched rollouts started per round, from dataset states (MOPO: 50000)
  model_buffer: 500000   # model-transition capacity
  real_ratio: 0.05       # fraction of real transitions in each SAC batch
  batch_size: 256
  lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  hidden: [256, 256]
  eval_every: 5          # epochs
  eval_episodes: 10

# MOPO's (h, lambda) for the D4RL MuJoCo tasks (Yu et al. 2020, appendix / released configs);
# medium-replay is D4RL's "mixed". Tasks not listed fall back to `default`.
per_task:
  default: [5, 1.0]
  halfcheetah: {random: [5, 0.5], medium: [1, 1.0], medium-replay: [5, 1.0], medium-expert: [5, 1.0]}
  hopper: {random: [5, 1.0], medium: [5, 5.0], medium-replay: [5, 1.0], medium-expert: [5, 1.0]}
  walker2d: {random: [1, 1.0], medium: [5, 5.0], medium-replay: [1, 1.0], medium-expert: [1, 2.0]}

hydra:
  run:
    dir: outputs/${env.name}-${data.level}/mopo/seed${seed}${run_tag:${hydra:job.override_dirname}}
  sweep:
    # fixed (no timestamp): rerunning a killed sweep finds each job's checkpoint and resumes it
    dir: multirun/${hydra.job.name}
    subdir: ${sweep_subdir:${hydra:job.override_dirname}}  # long ones: a prefix and a hash
