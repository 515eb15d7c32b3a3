# Trade-off study: scale-fixed MGDA (bies_smf_sgd) with Adam, γ = 0.005 (es_wp's and bies_paper's).
defaults:
  - bies_smf_sgd
  - _self_
name: bies_smf_adam
optimizer: adam
lr: 0.005
lr_decay: 1.0
