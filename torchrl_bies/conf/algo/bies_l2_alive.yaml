# BiES with the two scale fixes of docs/algorithm.md ("Choices and options"), not the paper's defaults:
# each objective's ES gradient is l2-normalised before the MGDA weight alpha (otherwise alpha ~ 0 and the
# step follows g^q alone), and J^q is the mean disagreement over the steps a rollout is alive (with the
# paper's 1/H, a rollout that falls early collects fewer negative q terms, so J^q rewards falling).
defaults:
  - bies_paper
  - _self_
name: bies_l2_alive
grad_normalization: l2
q_average: alive
