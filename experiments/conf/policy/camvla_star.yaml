# camvla_star: camera-frame state (calibrated), camera-frame actions, predicted rotation
defaults:
  - _common
  - _self_

variant: camvla_star
action_frame: camera
state_frame: camera
hand_eye: predicted
geometric_head: true
