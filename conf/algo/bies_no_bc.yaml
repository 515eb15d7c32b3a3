# Ablation: BiES from a random initialisation (no behaviour cloning)
defaults:
  - bies
  - _self_
name: bies_no_bc
bc:
  enabled: false
