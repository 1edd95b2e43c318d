# python experiments/ppo_finetune.py env=Lift init=outputs/competence/Lift_Panda/camvla/seed0/train/policy.pt action_frame=camera
# python experiments/ppo_finetune.py env=Lift init=outputs/competence/Lift_Panda/baseline/seed0/train/policy.pt action_frame=base
# python experiments/ppo_finetune.py env=Lift init=none action_frame=base           (from-scratch PPO)
# python experiments/ppo_finetune.py ... +ppo_profile=large                          (500k steps, 16 workers)
defaults:
  - /_defaults/ppo      # policies.ppo.PPOConfig's defaults
  - /_defaults/eval     # evaluation.EvalConfig's defaults
  - env: Lift
  - _self_
  - optional debug: null  # debug=ppo_smoke: tiny sizes (conf/debug/ppo_smoke.yaml)

init: ???               # a BC policy.pt (its action frame must match action_frame), or none
action_frame: camera    # camera (CameraCentricAction) or base
hand_eye: predicted     # camera frame: predicted (the BC head, frozen, in each env) or ground_truth
name: null              # run name; null = <action_frame>_<bc|scratch>
out_root: outputs/ppo
seed: 0
device: auto
resume: false           # continue a killed run, or start it if it has no checkpoint yet (finished evaluations
                        # are read back; a finished run is only re-reported): re-running a sweep does what is missing
overwrite: false        # delete an existing run folder of the same name first
test: true              # false: no test-grid evaluation (eval_before/, eval_after/, eval_test_iid/): a recipe
                        # experiment, judged on the selection set only

# ppo.* and eval.* default to policies.ppo.PPOConfig and evaluation.EvalConfig (experiments/defaults.py);
# only what fine-tuning needs differently is set here
eval:                   # before and after, with the BC harness: the BC runs' own test episodes
  views: null           # null = the 5-deg test grid vs the training interval
  episodes: 20
  videos: 2
curve:                  # deterministic rollouts every ppo.eval_every env steps
  episodes: 4           # per view, each on its own placement (seed + i * episodes + j)
  unseen_views: 12      # test-grid views between the training views, evenly sub-sampled
  seed: 3000000         # disjoint from the demos', the test's (eval.seed) and the BC selection's
  workers: 2            # rollout processes (PPO's env workers wait meanwhile); results do not depend on it
select:                 # training views only, to compare recipes without the test grid (eval_select/)
  episodes: 20          # per training view, each on its own placement: BC and the fine-tuned policy
  seed: 3100000         # disjoint from the curve's (3,000,000 + <100), the test's and the BC selection's
  views: null           # null: PPO's training views (ppo.views). A grid name (train15) when PPO trains on fewer
                        # (ppo.views=train30): the BC training views PPO skipped are its held-out ("unseen") ones
test_iid:               # the test grid again, every episode its own placement (eval_test_iid/): BC and fine-tuned.
  episodes: 10          # per view. eval's test shares its 20 placements across all views, so its 740 episodes
  seed: 4000000         # hold 20 independent placements; these 370 hold 370. 0 = skip. Disjoint from all others

hydra:
  run:
    dir: ${out_root}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:                # -m seed=0,1,2 'init=.../seed${seed}/train/policy.pt': the jobs one after another
    dir: ${out_root}/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
