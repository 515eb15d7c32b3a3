# Baseline: the behaviour-cloning policy alone (BiES's starting point), evaluated the same way.
# searcher: bc runs no search iterations whatever algo.iterations says (a preset such as +experiment=quick
# sets it for every algo).
defaults:
  - bies_paper
  - _self_
name: bc
searcher: bc
iterations: 0
