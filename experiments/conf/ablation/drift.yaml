# @package _global_
# Beyond the paper: a hand-held camera that drifts during the episode (azimuth +-10 deg plus
# elevation, radius and roll wander; DriftingCamera), evaluated on the default runs' weights.
#   python experiments/bc.py -m +ablation=drift
skip_done: true
out_root: outputs/ablations/drift
eval:
  drift: true
  episodes: 5
  videos: 2
hydra:
  sweeper:
    params:
      policy: baseline,camvla
