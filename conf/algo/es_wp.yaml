# Ablation: single-objective ES on the penalised model return sum(r - lambda*u) (Eq. 2), same machinery
defaults:
  - bies
  - _self_
name: es_wp
objective: penalized
