# Trade-off study: bies_con_sgd without common random numbers (each row draws its own model noise and member).
defaults:
  - bies_con_sgd
  - _self_
name: bies_con_sgd_nocrn
crn: none
