# hydro tune robustness --servo proposed_i: the gains with the largest balanced
# fraction over the spec's training plants, layered on config/rig.yaml:
#   hydro sim pendulum --servo proposed_i --params THIS_FILE
force_servo:
  ros__parameters:
    servo: proposed_i
    kp_1_s: 21.213203435596427
    tr_s: 0.014142135623730949
    ki_1_s2: 150.0
balancer:
  ros__parameters:
    tr_s: 0.014142135623730949
