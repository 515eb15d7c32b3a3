# BiES as the first edition ran it (its `algo=bies`): the winner of the adaptive-α study of issue #8
# (docs/results.md, "Study: an adaptive α"; protocol and selection rule committed before its runs). Algorithm 2 with
# - grad_normalization: ars - each objective's ES gradient divided by b·σ_R, σ_R the std of that objective's 2b
#   elite values (ARS V2-t; the step the paper's Algorithm 2 omits), so α weighs unit-free directions;
# - q_average: alive - J^q is the mean disagreement over the steps a rollout is alive (with 1/H a rollout that
#   falls early collects fewer negative q terms, so J^q would pay for falling);
# - optimizer: sgd with lr 0.01 - the plain step of Eq. 5, for which MGDA's common-ascent property holds
#   (γ fixed a priori for an initial per-coordinate step of ≈ 0.0035, not tuned).
# algo=bies_paper is the literal reading (unscaled gradients, 1/H, Adam), whose α collapses to ≈ 0. algo=bies was
# this until the trade-off study (issue #50) adopted its winner, bies_con_sgd; the study's variants derive from this
# file, not from bies, so that the adoption changed none of them.
defaults:
  - bies_paper
  - _self_
name: bies_mgda
grad_normalization: ars
q_average: alive
optimizer: sgd
lr: 0.01
