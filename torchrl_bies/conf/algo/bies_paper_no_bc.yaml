# Ablation of the literal reading: bies_paper from a random initialisation (no behaviour cloning)
defaults:
  - bies_paper
  - _self_
name: bies_paper_no_bc
bc:
  enabled: false
