# hydro tune robustness --servo proposed: the gains with the largest balanced
# fraction over the spec's training plants, layered on config/rig.yaml:
#   hydro sim pendulum --servo proposed --params THIS_FILE
force_servo:
  ros__parameters:
    servo: proposed
    kp_1_s: 21.213203435596427
    tr_s: 0.007071067811865476
balancer:
  ros__parameters:
    tr_s: 0.007071067811865476
