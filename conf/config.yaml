# Main config: python examples/bies.py env=hopper data=medium [algo=es_wp] [seed=1]
defaults:
  - env: hopper
  - data: medium
  - model: default
  - algo: bies
  - logger: csv
  - _self_

seed: 0          # seeds the S-MDP training, behaviour cloning and the search
device: cpu      # cpu | cuda: the same code on both
progress: true   # tqdm bars
resume: true     # continue from checkpoint.pt in the run directory if there is one

hydra:
  run:
    # deterministic: the same command finds its own checkpoint again
    dir: outputs/${env.name}-${data.level}/${algo.name}/seed${seed}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra:job.override_dirname}
  job:
    config:
      override_dirname:
        exclude_keys: [progress, device, hydra.launcher.n_jobs]
