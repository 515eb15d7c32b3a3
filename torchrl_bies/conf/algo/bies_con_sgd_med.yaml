# Trade-off study, round 2 (docs/results_preamble.md, "Study, round 2"; declared before its runs): bies_con_sgd with
# the dual step on the population's median J^q instead of its mean (J^q is heavy-tailed: a few outlier rollouts
# moved λ in round 1), the budget's J^q_0 the first population's median likewise.
defaults:
  - bies_con_sgd
  - _self_
name: bies_con_sgd_med
weighting: constrained_median
