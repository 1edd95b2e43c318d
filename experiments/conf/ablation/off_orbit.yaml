# @package _global_
# Beyond the paper: the training azimuths seen from off the training orbit, at another elevation
# (25 and 60 deg; the orbit is at 42) or distance (90% and 125% of the radius), on the default runs'
# weights. Compare with the same azimuths and episodes on the orbit (the default runs' seen views).
#   python experiments/bc.py -m ablation=off_orbit
skip_done: true
weights: outputs/bc/${env.task}_${env.robot}/${policy.variant}   # the variants ablation's runs (train them first)
out_root: outputs/ablations/off_orbit
eval:
  episodes: 5
  videos: 1
hydra:
  sweeper:
    params:
      policy: baseline,camvla
      eval.views: train15_el25,train15_el60,train15_r0.9,train15_r1.25
