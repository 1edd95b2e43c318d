# Issue 12 on Lift / Panda: the competent BC policies (3 seeds per frame) and residual PPO on each,
# 200k env steps under the hard-view curriculum, plus the from-scratch reference. Camera frame first
# (the goal is stated there), then the base frame. About 25 h on the 2-core development CPU (fp32):
# a CamVLA BC seed ~2.2 h, a baseline seed ~1.7 h, a PPO seed ~2 h of training + evaluations.
#   python experiments/campaign.py experiments/campaigns/ppo_lift.yaml [--status]
# then: python experiments/report.py --bc outputs/competence --competence outputs/competence --out reports
# minutes: a BC job's wall time with the 2 cores to itself; carries_over (every job): PPO's ppo.zip and
# an unfinished BC training's checkpoint are archived, so a job may start late in a session and
# resume on any machine (campaign.py --until HH:MM).
# A PPO job is done at its run.json, written after its last evaluation (eval_after/ comes before the
# selection set and the independent-placement grid: a job stopped between them is not done).
archive: [outputs/competence, outputs/ppo, outputs/ppo_recipe]
carries_over: true
jobs:
  - name: bc_camvla_seed0
    run: bc.py env=Lift policy=camvla "seeds=[0]" eval.episodes=20 out_root=outputs/competence eval.progress=false
    done: outputs/competence/Lift_Panda/camvla/seed0/run.json
    memory_gb: 4
    minutes: 135
  - name: ppo_camera_seed0
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=0 init=outputs/competence/Lift_Panda/camvla/seed0/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/camera_residual_hardviews/seed0/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: bc_camvla_seed1
    run: bc.py env=Lift policy=camvla "seeds=[0,1]" eval.episodes=20 out_root=outputs/competence eval.progress=false
    done: outputs/competence/Lift_Panda/camvla/seed1/run.json
    memory_gb: 4
    minutes: 135
  - name: ppo_camera_seed1
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=1 init=outputs/competence/Lift_Panda/camvla/seed1/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/camera_residual_hardviews/seed1/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: bc_camvla_seed2
    run: bc.py env=Lift policy=camvla "seeds=[0,1,2]" eval.episodes=20 out_root=outputs/competence eval.progress=false
    done: outputs/competence/Lift_Panda/camvla/seed2/run.json
    memory_gb: 4
    minutes: 135
  - name: ppo_camera_seed2
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=2 init=outputs/competence/Lift_Panda/camvla/seed2/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/camera_residual_hardviews/seed2/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: bc_baseline_seed0
    run: bc.py env=Lift policy=baseline "seeds=[0]" eval.episodes=20 out_root=outputs/competence eval.progress=false
    done: outputs/competence/Lift_Panda/baseline/seed0/run.json
    memory_gb: 4
    minutes: 110
  # Recipe experiment (training views only): camera seed 2 fitted its 13 training views and lost at the
  # unseen ones between them. PPO on every other training view (train30), checked on all 13 (the six it
  # skipped are held out from PPO, not from BC), with and without the BC image features in the residual.
  # 40 placements per view (6 held-out views x 40 = 240 paired episodes against BC there).
  - name: heldout30_camera_seed2
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=2 init=outputs/competence/Lift_Panda/camvla/seed2/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 ppo.views=train30 select.views=train15 select.episodes=40 test=false
      name=heldout30_camera_residual_hardviews resume=true out_root=outputs/ppo_recipe eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo_recipe/Lift_Panda/heldout30_camera_residual_hardviews/seed2/eval_select/after/results.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: heldout30_camera_noimage_seed2
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=2 init=outputs/competence/Lift_Panda/camvla/seed2/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 ppo.views=train30 select.views=train15 select.episodes=40 test=false
      ppo.residual_image_features=false name=heldout30_camera_residual_noimage_hardviews resume=true
      out_root=outputs/ppo_recipe eval.workers=2 ppo.progress_bar=false eval.progress=false
    done: outputs/ppo_recipe/Lift_Panda/heldout30_camera_residual_noimage_hardviews/seed2/eval_select/after/results.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  # The held-out views showed no difference between the two residuals (229 vs 232 of 240, p = 0.55):
  # the base frame takes the image residual, as the camera seeds did. Its seed 0 goes first: it needs
  # only baseline seed 0 and carries over, so it can fill the end of a session a BC training would not.
  - name: ppo_base_seed0
    run: >-
      ppo_finetune.py env=Lift action_frame=base seed=0 init=outputs/competence/Lift_Panda/baseline/seed0/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/base_residual_hardviews/seed0/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: bc_baseline_seed1
    run: bc.py env=Lift policy=baseline "seeds=[0,1]" eval.episodes=20 out_root=outputs/competence eval.progress=false
    done: outputs/competence/Lift_Panda/baseline/seed1/run.json
    memory_gb: 4
    minutes: 110
  - name: bc_baseline_seed2
    run: bc.py env=Lift policy=baseline "seeds=[0,1,2]" eval.episodes=20 out_root=outputs/competence eval.progress=false
    done: outputs/competence/Lift_Panda/baseline/seed2/run.json
    memory_gb: 4
    minutes: 110
  - name: ppo_base_seed1
    run: >-
      ppo_finetune.py env=Lift action_frame=base seed=1 init=outputs/competence/Lift_Panda/baseline/seed1/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/base_residual_hardviews/seed1/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: ppo_base_seed2
    run: >-
      ppo_finetune.py env=Lift action_frame=base seed=2 init=outputs/competence/Lift_Panda/baseline/seed2/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/base_residual_hardviews/seed2/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  # The camera-frame goal (failures halved) sat at the edge with 3 seeds: 0.41x seen, 0.53x unseen on
  # the test grid; the training-view curves are flat from ~75k env steps, so a longer budget is not the
  # lever. Two more seeds of the same recipe settle it, reported with all five (nothing chosen on the
  # test grid). fp32 as seeds 0-2 were trained (precision=auto would take bf16 on this CPU since
  # 2026-12-21), one thread beside the other campaign.
  - name: bc_camvla_seed3
    run: >-
      bc.py env=Lift policy=camvla "seeds=[0,1,2,3]" train.precision=fp32 eval.episodes=20 out_root=outputs/competence
      eval.progress=false
    done: outputs/competence/Lift_Panda/camvla/seed3/run.json
    memory_gb: 4
    minutes: 135
    env: {OMP_NUM_THREADS: "1"}
  - name: ppo_camera_seed3
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=3 init=outputs/competence/Lift_Panda/camvla/seed3/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/camera_residual_hardviews/seed3/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  - name: bc_camvla_seed4
    run: >-
      bc.py env=Lift policy=camvla "seeds=[0,1,2,3,4]" train.precision=fp32 eval.episodes=20 out_root=outputs/competence
      eval.progress=false
    done: outputs/competence/Lift_Panda/camvla/seed4/run.json
    memory_gb: 4
    minutes: 135
    env: {OMP_NUM_THREADS: "1"}
  - name: ppo_camera_seed4
    run: >-
      ppo_finetune.py env=Lift action_frame=camera seed=4 init=outputs/competence/Lift_Panda/camvla/seed4/train/policy.pt
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/camera_residual_hardviews/seed4/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
  # The from-scratch reference last: its actor is the whole image network, run and updated every step
  # (no chunks): ~7 env steps/s on 2026-12-21 (8,192 steps in ~20 min), ~17.5 over the whole run
  # (200,704 in 191 min, 2026-12-22; 0 of 740 test episodes); the camera-frame seeds above decide the
  # issue's goal. No critic warm-up (ppo_finetune.py turns it off for init=none: there is no BC start
  # to keep). The first try (8,192 steps with the warm-up
  # on) was deleted.
  - name: ppo_scratch_base_seed0
    run: >-
      ppo_finetune.py env=Lift action_frame=base seed=0 init=none
      ppo.view_sampling=failures ppo.total_timesteps=200000 resume=true out_root=outputs/ppo eval.workers=2
      ppo.progress_bar=false eval.progress=false
    done: outputs/ppo/Lift_Panda/base_scratch_hardviews/seed0/run.json
    memory_gb: 4
    env: {OMP_NUM_THREADS: "1"}
