# Trade-off study (optional variant): CAGrad's conflict-averse direction (c = 0.5) on ARS-scaled gradients, Adam
# γ = 0.005, CRN per pair.
defaults:
  - bies_con_adam
  - _self_
name: bies_cagrad_adam
weighting: cagrad
cagrad_c: 0.5
