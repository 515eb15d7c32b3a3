# Trade-off study (docs/results_preamble.md, "Study: a trade-off that carries information"; declared before its runs).
# Scale-fixed MGDA: each objective's ES gradient divided by b·σ_R of the first iteration (θ₀'s population), so
# ||g^m|| keeps its information and α = MGDA's min-norm weight can trend; SGD with γ_t = 0.01 · 0.985^t (the step
# shrinks to ~1/4 over 100 iterations, as Adam's did in the first edition); common random numbers per pair;
# θ's diagnostics from 8 starts with fixed draws and member-wise returns.
defaults:
  - bies_mgda
  - _self_
name: bies_smf_sgd
grad_normalization: ars_initial
weighting: mgda
optimizer: sgd
lr: 0.01
lr_decay: 0.985
crn: pairs
diag_starts: 8
