# Baseline: COMO-CMA-ES (comocma's Sofomore over separable CMA-ES kernels) on (-J^r, -J^q),
# same policy, BC start and S-MDP rollouts as BiES
defaults:
  - bies_paper
  - _self_
name: como_cma_es
searcher: como_cma_es
como:
  num_kernels: 5         # points sought on the front
  sigma0: 0.02           # initial step size (same scale as BiES's sigma)
  popsize: 12            # per kernel (5 x 12 = 60 candidates per iteration, close to BiES's 64)
  diagonal: true         # separable CMA: full covariance is impractical for ~5k parameters
  select: knee           # deployed policy from the front: knee | max_return | max_certainty
  reference_margin: 0.1  # reference point = worst first-population value + 10 % of its range
