# The paper's second BiES column of Table 2: BiES with rollouts of k = 1-500 steps (the default's H = 1000 halved),
# everything else the default's (algo=bies). Issue #47: on the 12 Table-2 tasks, seeds 0-2, as the machine allows.
defaults:
  - bies
  - _self_
name: bies_k500
horizon: 500
