# Ablation: the default BiES from a random initialisation (no behaviour cloning; Table 4)
defaults:
  - bies
  - _self_
name: bies_no_bc
bc:
  enabled: false
