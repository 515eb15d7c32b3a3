# Trade-off study: ES w/p (es_wp: Adam γ = 0.005 on the raw gradient) with CRN per pair and the same θ diagnostics
# as the Adam variants of BiES it faces.
defaults:
  - es_wp
  - _self_
name: es_wp_adam_crn
crn: pairs
diag_starts: 8
