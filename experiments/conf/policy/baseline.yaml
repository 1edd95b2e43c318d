# baseline: base-frame state and actions, no hand-eye (the usual visuomotor policy)
defaults:
  - _common
  - _self_

variant: baseline
action_frame: base
state_frame: base
hand_eye: none
geometric_head: false
