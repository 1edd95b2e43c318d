# @package _global_
# Beyond the paper: a hand-held camera that drifts during the episode (DriftingCamera: sinusoids of
# amplitude 10 deg azimuth, 3 deg elevation, 3 cm, 2 deg roll; eval.drift_amplitude_deg scales them),
# evaluated on the default runs' weights.
#   python experiments/bc.py -m ablation=drift
skip_done: true
weights: outputs/bc/${env.task}_${env.robot}/${policy.variant}   # the variants ablation's runs (train them first)
out_root: outputs/ablations/drift
eval:
  drift: true
  hand_eye_refresh: chunk   # the camera moves: re-predict every chunk, not once per episode
  episodes: 5
  videos: 2
hydra:
  sweeper:
    params:
      policy: baseline,camvla
