# Ablation of the adaptive trade-off: the default BiES (whatever algo=bies is; today bies_mgda's ars scaling, J^q
# over live steps, SGD) with a fixed weight alpha on J^r instead of the default's own weight
defaults:
  - bies
  - _self_
name: bies_fixed_alpha
alpha: 0.5
