# BiES, the project's default (algo=bies): the winner of issue #50's trade-off study, `bies_con_sgd`
# (docs/tradeoff.md, rule 3; protocol and rules in docs/results_preamble.md, committed before the runs). The
# constrained reading of the two objectives: maximise J^r subject to J^q ≥ J^q₀ − δ|J^q₀| (δ = 1), the weight
# α = 1/(1 + λ) on the ARS-scaled gradients with λ by dual ascent, SGD with a decaying step, common random numbers
# per antithetic pair (docs/algorithm.md, "The default"). The first edition's default is `bies_mgda`. The ablations of
# the default (bies_no_bc, bies_fixed_alpha, bies_k500) derive from this file and follow it.
defaults:
  - bies_con_sgd
  - _self_
name: bies
