# Trade-off study (docs/results_preamble.md, "Study: a trade-off that carries information"; declared before its runs).
# The constrained reading: maximise J^r subject to J^q ≥ J^q_0 − δ|J^q_0| with δ = 1 (the population's mean
# disagreement may double, the factor of the uncertainty_stop safeguard), J^q_0 the first population's mean;
# Lagrange multiplier λ by projected dual ascent (λ_0 = 1, η = 0.5 on the violation normalised by the bound),
# step α g^r + (1 − α) g^q with α = 1/(1 + λ) on ARS-scaled gradients; SGD γ_t = 0.01 · 0.985^t; CRN per pair.
defaults:
  - bies_mgda
  - _self_
name: bies_con_sgd
grad_normalization: ars
weighting: constrained
constraint_delta: 1.0
dual_lr: 0.5
multiplier_init: 1.0
optimizer: sgd
lr: 0.01
lr_decay: 0.985
crn: pairs
diag_starts: 8
