# Ablation: BiES with a fixed weight alpha on J^r instead of MGDA
defaults:
  - bies_paper
  - _self_
name: bies_fixed_alpha
alpha: 0.5
