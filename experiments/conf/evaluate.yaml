# python experiments/evaluate.py checkpoint=outputs/bc/Lift_Panda/camvla/train/policy.pt
# python experiments/evaluate.py checkpoint=[outputs/bc/Lift_Panda/baseline/train/policy.pt,outputs/bc/Lift_Panda/camvla/train/policy.pt]
# python experiments/evaluate.py checkpoint=... eval.hand_eye=noisy eval.noise_deg=10
# python experiments/evaluate.py checkpoint=... eval.drift=true
defaults:
  - /_defaults/eval     # evaluation.EvalConfig's defaults
  - env: Lift           # used only when the checkpoint has no run.json beside its run (bc.py writes one)
  - _self_

checkpoint: ???         # a policy.pt, or a list of them (compared on one plot)
out_dir: null           # null = outputs/evaluate/<first label>_<time>
train_interval_deg: null  # null = from run.json (else 15); marks views seen / unseen

eval:                   # defaults: evaluation.EvalConfig's (experiments/defaults.py)
  views: null           # null = the 5-deg test grid vs the training interval; or a grid name / list of azimuths

hydra:
  run:
    dir: outputs/evaluate/hydra/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
