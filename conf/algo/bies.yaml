# BiES, the project's default (issue #8 study, docs/results.md): the paper's Algorithm 2 with the options
# that the study selects. Until the study ends it equals bies_paper.
defaults:
  - bies_paper
  - _self_
name: bies
