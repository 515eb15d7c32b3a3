# Trade-off study, round 2: bies_con_sgd with a looser budget, J^q ≥ J^q_0 − 3|J^q_0| (the disagreement may grow
# fourfold): J^q_0 comes from θ₀'s rollouts, which on tasks where θ₀ falls early are short and in-distribution.
defaults:
  - bies_con_sgd
  - _self_
name: bies_con_sgd_d3
constraint_delta: 3.0
