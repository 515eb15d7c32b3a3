# No behaviour cloning: θ₀ is the policy's random initialisation (Table 4's ablation)
defaults:
  - default
  - _self_
enabled: false
