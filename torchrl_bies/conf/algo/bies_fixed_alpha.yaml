# Ablation of the adaptive trade-off: the default BiES (torchrl_bies/conf/algo/bies.yaml: ars scaling, J^q over live
# steps, SGD) with a fixed weight alpha on J^r instead of MGDA's alpha
defaults:
  - bies
  - _self_
name: bies_fixed_alpha
alpha: 0.5
