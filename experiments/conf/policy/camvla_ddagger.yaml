# camvla_ddagger: camera-frame state and actions, ground-truth rotation
defaults:
  - _common
  - _self_

variant: camvla_ddagger
action_frame: camera
state_frame: camera
hand_eye: ground_truth
geometric_head: true
