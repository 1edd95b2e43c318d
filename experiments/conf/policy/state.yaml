# state: the privileged upper bound: proprio + the task's object state, no image, base-frame actions
defaults:
  - _common
  - _self_

variant: state
observation: state
action_frame: base
state_frame: base
hand_eye: none
geometric_head: false
aux_object: 0.0            # no image to regress it from
