# @package _global_
# Paper Table 1: baseline vs CamVLA per task, one single-task policy each, mean success over unseen
# views. NutAssemblySquare's expert succeeds least often (experiments/expert_success.py); its demos
# take longest to collect. One multi-task policy instead: python experiments/bc.py tasks=[Lift,Stack,...]
#   python experiments/bc.py -m ablation=multitask
skip_done: true
hydra:
  sweeper:
    params:
      env: Lift,Stack,PickPlaceCan,Door,NutAssemblySquare
      policy: baseline,camvla
