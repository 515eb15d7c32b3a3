# Baseline: the behaviour-cloning policy alone (BiES's starting point), evaluated the same way
defaults:
  - bies_paper
  - _self_
name: bc
iterations: 0
