# BiES, the project's default (algo=bies): today the first edition's, `bies_mgda` (MGDA's α on ARS-scaled
# gradients, J^q over the live steps, SGD with γ = 0.01; see that file). The trade-off study of issue #50 replaces it
# by its winner (docs/tradeoff.md, rule 3). The ablations of the default (bies_no_bc, bies_fixed_alpha, bies_k500)
# derive from this file and follow it.
defaults:
  - bies_mgda
  - _self_
name: bies
