# Trade-off study: bies_con_adam on the pessimistic model return J^r_LCB = mean − k·std of each candidate's
# return over the elite members' own MDPs (same noise), k = 1 declared a priori; one start per candidate × 5
# elites (5 rollouts per candidate, against 4 for the other variants, so the cost is comparable).
defaults:
  - bies_con_adam
  - _self_
name: bies_con_adam_lcb
objective: lcb
lcb_k: 1.0
num_starts: 1
