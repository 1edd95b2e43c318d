# camvla: base-frame state, camera-frame actions, rotation from its own geometric head
defaults:
  - _common
  - _self_

variant: camvla
action_frame: camera
state_frame: base
hand_eye: predicted
geometric_head: true
