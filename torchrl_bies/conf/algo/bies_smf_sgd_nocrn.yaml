# Trade-off study: bies_smf_sgd without common random numbers (each row draws its own model noise and member).
defaults:
  - bies_smf_sgd
  - _self_
name: bies_smf_sgd_nocrn
crn: none
