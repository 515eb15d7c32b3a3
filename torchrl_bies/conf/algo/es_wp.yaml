# Ablation: single-objective ES on the penalised model return sum(r - lambda*u) (Eq. 2), same machinery
defaults:
  - bies_paper
  - _self_
name: es_wp
objective: penalized
