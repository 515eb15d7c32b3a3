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
threads: auto    # torch threads: auto = the CPUs this process may use / the launcher's n_jobs; or an int
parallel: intra_op  # how the ES rollouts use the threads: intra_op (one block, torch's threads inside each op) |
                   # blocks (the population split over the threads, one torch thread each); both give the
                   # results of one thread (rows in whole tiles); intra_op ran faster (docs/performance.md)
resume: true     # continue from checkpoint.pt in the run directory if there is one

hydra:
  run:
    # deterministic: the same command finds its own checkpoint again; any override that changes results
    # (model=tiny, +experiment=quick, data.source=..., algo.sigma=...) adds a hash of them (run_identity.run_tag)
    dir: outputs/${env.name}-${data.level}/${algo.name}/seed${seed}${run_tag:${hydra:job.override_dirname}}
  sweep:
    # fixed (no timestamp): rerunning a killed sweep finds each job's checkpoint and resumes it
    dir: multirun/${hydra.job.name}
    subdir: ${sweep_subdir:${hydra:job.override_dirname}}  # long ones: a prefix and a hash
  job:
    config:
      override_dirname:
        exclude_keys: [progress, device, threads, parallel, hydra.launcher.n_jobs]
