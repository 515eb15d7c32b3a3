# Trade-off study: the constrained reading (bies_con_sgd) with Adam, γ = 0.005.
defaults:
  - bies_con_sgd
  - _self_
name: bies_con_adam
optimizer: adam
lr: 0.005
lr_decay: 1.0
