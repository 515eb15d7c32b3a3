# Where a run's behaviour clone goes, next to its dataset's actions near the states it visits:
#   python scripts/probe_clone.py env=halfcheetah data=mixed seed=0
# The clone is the run's θ₀ (the same config and seeds as examples/bies.py's, so the same clone); the probe
# writes clone_probe.json to its own directory (below; any override that changes the result adds a hash).
defaults:
  - env: hopper
  - data: medium
  - algo: bc
  - _self_

seed: 0
device: cpu
progress: true
threads: auto    # torch threads: auto = the CPUs this process may use; or an int

probe:
  k: 300                      # dataset rows nearest to each probed state
  steps: [0, 10, 50, 200, 999]  # the steps of each evaluation episode whose states are probed (those it reaches)

hydra:
  run:
    dir: outputs/probes/${env.name}-${data.level}/clone/seed${seed}${run_tag:${hydra:job.override_dirname}}
  job:
    config:
      override_dirname:
        exclude_keys: [progress, device, threads]
