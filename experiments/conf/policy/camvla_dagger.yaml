# camvla_dagger: CamVLA executed with the ground-truth hand-eye rotation
defaults:
  - _common
  - _self_

variant: camvla_dagger
action_frame: camera
state_frame: base
hand_eye: ground_truth
geometric_head: true
