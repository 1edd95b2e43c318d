# @package _global_
# Paper Table 4 (and Table 5's drops per unseen interval): training views every 30 and 45 deg, against
# the 15-deg runs of the `variants` ablation. Baseline, CamVLA and CamVLA-dagger; the 5-deg test grid.
#   python experiments/bc.py -m ablation=density
# Runs are named <variant>-train30 / <variant>-train45; CamVLA-dagger evaluates the CamVLA run's weights.
skip_done: true
weights: ${trained_run:${policy.variant},${out_root}/${env.task}_${env.robot},'-${data.train_views}'}
hydra:
  sweeper:
    params:
      data.train_views: train30,train45
      policy: baseline,camvla,camvla_dagger
