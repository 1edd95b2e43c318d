# @package _global_
# Paper Table 6: the five state / action / hand-eye-source variants of DESIGN.md.
#   python experiments/bc.py -m +ablation=variants
# CamVLA-dagger (ground-truth rotation at execution) trains exactly as CamVLA does, and CamVLA-ddagger
# as CamVLA-star: those two evaluate the weights of the run they share a training recipe with.
# Finished runs are skipped, so re-running the sweep completes only what is missing.
skip_done: true
hydra:
  sweeper:
    params:
      policy: baseline,camvla,camvla_dagger,camvla_star,camvla_ddagger
