# Ablation of the adaptive trade-off: the default BiES (whatever algo=bies is; today bies_con_sgd's constrained
# reading) with a fixed weight alpha on J^r instead of the default's own weight (a fixed alpha overrides `weighting`)
defaults:
  - bies
  - _self_
name: bies_fixed_alpha
alpha: 0.5
