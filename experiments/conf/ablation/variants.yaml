# @package _global_
# Paper Table 6: the five state / action / hand-eye-source variants of DESIGN.md.
#   python experiments/bc.py -m ablation=variants
# CamVLA-dagger (ground-truth rotation at execution) is CamVLA's network and CamVLA-ddagger CamVLA-star's:
# those two evaluate the weights of that run of this sweep (run before them); the others train.
# Finished runs are skipped, so re-running the sweep completes only what is missing.
skip_done: true
weights: ${trained_run:${policy.variant},${out_root}/${env.task}_${env.robot}}
hydra:
  sweeper:
    params:
      policy: baseline,camvla,camvla_dagger,camvla_star,camvla_ddagger
