# Trade-off study, round 2: both changes of bies_con_sgd_med and bies_con_sgd_d3.
defaults:
  - bies_con_sgd_med
  - _self_
name: bies_con_sgd_med_d3
constraint_delta: 3.0
