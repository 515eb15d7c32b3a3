# BiES read literally (Algorithm 2 as printed): bi-objective ES on (J^r, J^q) with per-objective elites and the
# MGDA weight alpha, unscaled objective gradients, J^q = sum(q)/H, Adam. One set of hyperparameters for all tasks.
# Derived from it directly: bies_mgda (hence bies and the trade-off study's variants), es_wp, como_cma_es, bc,
# bies_l2_alive, bies_paper_no_bc; all share its machinery.
# The parts a user swaps inside a method are groups of their own: algo/policy, algo/bc (default | none), algo/eval,
# e.g. python examples/bies.py algo=bies algo/bc=none (Table 4's ablation).
defaults:
  - policy: mlp
  - bc: default
  - eval: default
  - _self_
name: bies_paper
searcher: bies            # bies | como_cma_es
objective: bi             # bi: tell(J_r, J_q) | penalized: single objective sum(r - lambda*u) (ES w/p, Eq. 2)
#                           | lcb: tell(J_r_lcb, J_q) (needs lcb_k)
iterations: 100
num_pairs: 32             # N antithetic pairs -> 2N candidates per iteration
num_elites: 16            # b, per objective
sigma: 0.02               # perturbation scale
lr: 0.005                 # gamma (Adam step size)
optimizer: adam           # adam | sgd
alpha: null               # null: MGDA (Eq. 7); a number in [0, 1]: fixed weight on J^r
grad_normalization: none  # none (paper) | ars: / (b sigma_R) per objective (ARS V2-t) | ars_initial: / (b sigma_R
#                           of iteration 1) | ars_ema: / (b * moving average of sigma_R) | l2: / ||g^m||
scale_ema: 0.05           # ars_ema: rate of the moving average
weighting: mgda           # mgda (Eq. 7) | constrained (J^r s.t. J^q >= J^q_0 - delta|J^q_0|, dual ascent) |
                          # constrained_median (the same on the population's median J^q) | cagrad
constraint_delta: 1.0     # constrained: relative disagreement budget (1: the disagreement may double)
dual_lr: 0.5              # constrained: step of the multiplier's dual ascent on the normalised violation
multiplier_init: 1.0      # constrained: initial multiplier (alpha = 1/(1 + multiplier))
cagrad_c: 0.5             # cagrad: radius of the conflict-averse ball
lr_decay: 1.0             # gamma_t = lr * lr_decay^t
sigma_decay: 1.0          # sigma_t = sigma * sigma_decay^t
crn: none                 # common random numbers: none | pairs (a pair's two candidates share the model's draws)
#                           | population (every candidate shares starts and draws)
lcb_k: null               # objective=lcb: J^r_LCB = mean - k std over the elites' own MDPs
diag_starts: null         # theta's model score and J^q from this many starts with fixed draws (null: one pair)
q_average: horizon        # horizon (paper: J^q = sum(q)/H) | alive (mean over live steps)
penalty_lambda: 1.0       # lambda of the MOPO penalty (objective=penalized)
horizon: 1000             # H, S-MDP rollout length
num_starts: 4             # start states per candidate (shared by each antithetic pair)
rollout: fused            # fused (direct batched loop) | env (SMDPEnv.rollout)
compile: false            # torch.compile the fused step (~17 % faster per step on CPU, 10-20 s to compile)
cloud_every: 10           # population-cloud record period (iterations)
