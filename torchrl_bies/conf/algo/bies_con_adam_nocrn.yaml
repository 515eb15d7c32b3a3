# Trade-off study: bies_con_adam without common random numbers (each row draws its own model noise and member).
defaults:
  - bies_con_adam
  - _self_
name: bies_con_adam_nocrn
crn: none
