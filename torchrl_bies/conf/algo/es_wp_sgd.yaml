# Ablation of "BiES ≫ ES w/p": ES w/p's single objective sum(r - lambda*u) (Eq. 2) stepped like the first edition's
# default BiES (torchrl_bies/conf/algo/bies_mgda.yaml) - SGD, lr 0.01, the ES gradient divided by b·σ_R (ARS V2-t) - instead of es_wp's
# Adam γ = 0.005 on the raw gradient, so that BiES vs this is the two objectives against the penalised one with
# the same optimiser. Protocol: docs/results_preamble.md, "Ablation: ES w/p with the default's optimiser".
defaults:
  - es_wp
  - _self_
name: es_wp_sgd
grad_normalization: ars
optimizer: sgd
lr: 0.01
