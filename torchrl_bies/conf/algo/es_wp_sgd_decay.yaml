# Trade-off study: ES w/p (sum(r - λu), λ = 1, Eq. 2) in the SGD family of bies_smf_sgd / bies_con_sgd: ARS-scaled
# gradient, SGD γ_t = 0.01 · 0.985^t, CRN per pair, the same θ diagnostics. Its Adam twin is es_wp_adam_crn.
defaults:
  - es_wp
  - _self_
name: es_wp_sgd_decay
grad_normalization: ars
optimizer: sgd
lr: 0.01
lr_decay: 0.985
crn: pairs
diag_starts: 8
