# The reference recipe: 155,480 gradient steps (40 epochs of a 1M-row dataset), the default until round 3 of
# docs/smdp_budget.md adopted S20 (half of it). Every S-MDP of the first edition (docs/results.md) and of the
# trade-off study (docs/tradeoff.md) was trained with it: model=reference reproduces them and loads them from the
# cache and the model store (the same values, the same keys).
defaults:
  - default
  - _self_
train:
  max_gradient_steps: 155480
