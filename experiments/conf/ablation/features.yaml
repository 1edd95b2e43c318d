# @package _global_
# Feature source of the geometric head: the image encoder's features (the paper) or the fused
# image + language + proprio features, each with and without stopping the head's gradient (detach).
#   python experiments/bc.py -m ablation=features
skip_done: true
hydra:
  sweeper:
    params:
      policy: camvla
      policy.geo_features: encoder,fused
      policy.geo_detach: false,true
