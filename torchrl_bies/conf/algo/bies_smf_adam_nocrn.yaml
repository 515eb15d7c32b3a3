# Trade-off study: bies_smf_adam without common random numbers (each row draws its own model noise and member).
defaults:
  - bies_smf_adam
  - _self_
name: bies_smf_adam_nocrn
crn: none
