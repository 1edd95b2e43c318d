# @package _global_
# Pose representation: the geometric head predicting the full 6-DoF T_base_cam (tau and omega) vs
# the rotation only (omega; the action composition needs only R_base_cam).
#   python experiments/bc.py -m ablation=pose
skip_done: true
hydra:
  sweeper:
    params:
      policy: camvla
      policy.geo_rotation_only: false,true
