# Issue 13: the paper's tables at full size on the competent recipe, every run in outputs/competence
# (Lift's baseline and CamVLA seeds come from ppo_lift.yaml, which trains them for PPO). Ordered so
# that each table's gate comes first: the privileged-state bound per task (3 seeds, 5k steps, the
# canonical view), then each task's CamVLA seed 0 (its >= 70% gate on the training views decides
# whether the task keeps the 12k-step recipe), then the rows whose recipe is settled: Door's seeds,
# density and feature source / pose on Lift; then Stack's and PickPlaceCan's seeds (both near their
# gate: their failures are the image features' localisation, docs/competence.md; diag_ppc.yaml found
# neither 200 demos nor 128 px a lever, so they keep the recipe), NutAssemblySquare, density on Stack,
# multi-task; each table's third seeds last. The pages:
#   python experiments/report.py --bc outputs/competence --out reports
#   python experiments/campaign.py experiments/campaigns/tables.yaml [--status]
# memory_gb: a job's peak resident memory, its training views held in memory (frames x views x 84 x
# 84 x 3 bytes) + ~2.5 GB, so that the two runners never hold two large jobs at once (campaign.py).
# minutes: a job's wall time with the 2 cores to itself (fp32), estimated from the Lift runs. Every job
# carries over: an unfinished BC training's checkpoint and best snapshot are archived (archive.py),
# so with --until HH:MM a job stopped at a session's end resumes at its last checkpoint
# (train.checkpoint_every) on any machine, and the multi-task jobs (~300 min) span sessions.
# One torch thread per job: this campaign runs beside another one (ppo_lift.yaml), one per core. Beside
# a PPO run, the CamVLA-lite training step did 209 samples/s with 1 thread and 91 with 2 (bf16, AMD
# EPYC, 2026-12-21); alone, 2 threads are ~1.5x faster than 1, so drop this for a campaign run alone.
# Two runners of this file (once ppo_lift.yaml is done, one per core) share it: each holds the job it
# runs, and `after` keeps a task's other jobs behind its CamVLA seed 0 (its gate, and the demos and
# rendered views the others read: two runners must not collect one dataset at once) and each dagger
# evaluation behind the training whose weights it reads.
env: {OMP_NUM_THREADS: "1"}
archive: [outputs/competence]
carries_over: true
jobs:
  - name: state_Lift
    run: >-
      bc.py env=Lift policy=state train.steps=5000 "eval.views=[0]" eval.episodes=100 "seeds=[0,1,2]" eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/state-custom_views/seed2/run.json
    minutes: 45
  - name: state_Stack
    run: >-
      bc.py env=Stack policy=state train.steps=5000 "eval.views=[0]" eval.episodes=100 "seeds=[0,1,2]" eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/state-custom_views/seed2/run.json
    minutes: 45
  - name: state_PickPlaceCan
    run: >-
      bc.py env=PickPlaceCan policy=state train.steps=5000 "eval.views=[0]" eval.episodes=100 "seeds=[0,1,2]" eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/state-custom_views/seed2/run.json
    minutes: 45
  - name: state_Door
    run: >-
      bc.py env=Door policy=state train.steps=5000 "eval.views=[0]" eval.episodes=100 "seeds=[0,1,2]" eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/state-custom_views/seed2/run.json
    minutes: 45
  - name: camvla_Stack_seed0
    run: >-
      bc.py env=Stack policy=camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla/seed0/run.json
    minutes: 150
    memory_gb: 5
  - name: camvla_PickPlaceCan_seed0
    run: >-
      bc.py env=PickPlaceCan policy=camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/camvla/seed0/run.json
    minutes: 150
    memory_gb: 6
  - name: camvla_Door_seed0
    run: >-
      bc.py env=Door policy=camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/camvla/seed0/run.json
    minutes: 150
    memory_gb: 5
  - name: baseline_Stack_seed0
    run: >-
      bc.py env=Stack policy=baseline "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline/seed0/run.json
    after: [camvla_Stack_seed0]
    minutes: 130
    memory_gb: 5
  - name: baseline_Door_seed0
    run: >-
      bc.py env=Door policy=baseline "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/baseline/seed0/run.json
    after: [camvla_Door_seed0]
    minutes: 130
    memory_gb: 5
  - name: camvla_Door_seed1
    run: >-
      bc.py env=Door policy=camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/camvla/seed1/run.json
    after: [camvla_Door_seed0]
    minutes: 150
    memory_gb: 5
  - name: baseline_Door_seed1
    run: >-
      bc.py env=Door policy=baseline "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/baseline/seed1/run.json
    after: [camvla_Door_seed0]
    minutes: 130
    memory_gb: 5
  - name: camvla_Door_seed2
    run: >-
      bc.py env=Door policy=camvla "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/camvla/seed2/run.json
    after: [camvla_Door_seed0]
    minutes: 150
    memory_gb: 5
  - name: baseline_Door_seed2
    run: >-
      bc.py env=Door policy=baseline "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Door_Panda/baseline/seed2/run.json
    after: [camvla_Door_seed0]
    minutes: 130
    memory_gb: 5
  - name: density_camvla_train30_seed0
    run: >-
      bc.py env=Lift policy=camvla data.train_views=train30 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-train30/seed0/run.json
    minutes: 120
    memory_gb: 3
  - name: density_baseline_train30_seed0
    run: >-
      bc.py env=Lift policy=baseline data.train_views=train30 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/baseline-train30/seed0/run.json
    minutes: 100
    memory_gb: 3
  - name: density_camvla_dagger_train30_seed0
    run: >-
      bc.py env=Lift policy=camvla_dagger data.train_views=train30 weights=outputs/competence/Lift_Panda/camvla-train30 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger-train30/seed0/run.json
    after: [density_camvla_train30_seed0]
    minutes: 30
    memory_gb: 3
  # Table 4's 15-deg CamVLA-dagger row: Table 1's CamVLA weights, executed with the ground-truth rotation
  # (evaluation only, 8-11 min measured once the 15-deg views are rendered: early, so that the density
  # page has its three 15-deg rows at 3 seeds)
  - name: density_camvla_dagger_train15_seed0
    run: >-
      bc.py env=Lift policy=camvla_dagger weights=outputs/competence/Lift_Panda/camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger/seed0/run.json
    minutes: 12
    memory_gb: 3
  - name: density_camvla_dagger_train15_seed1
    run: >-
      bc.py env=Lift policy=camvla_dagger weights=outputs/competence/Lift_Panda/camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger/seed1/run.json
    minutes: 12
    memory_gb: 3
  - name: density_camvla_dagger_train15_seed2
    run: >-
      bc.py env=Lift policy=camvla_dagger weights=outputs/competence/Lift_Panda/camvla "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger/seed2/run.json
    minutes: 12
    memory_gb: 3
  - name: density_camvla_train45_seed0
    run: >-
      bc.py env=Lift policy=camvla data.train_views=train45 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-train45/seed0/run.json
    minutes: 120
    memory_gb: 3
  - name: density_baseline_train45_seed0
    run: >-
      bc.py env=Lift policy=baseline data.train_views=train45 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/baseline-train45/seed0/run.json
    minutes: 100
    memory_gb: 3
  - name: density_camvla_dagger_train45_seed0
    run: >-
      bc.py env=Lift policy=camvla_dagger data.train_views=train45 weights=outputs/competence/Lift_Panda/camvla-train45 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger-train45/seed0/run.json
    after: [density_camvla_train45_seed0]
    minutes: 30
    memory_gb: 3
  - name: density_camvla_train30_seed1
    run: >-
      bc.py env=Lift policy=camvla data.train_views=train30 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-train30/seed1/run.json
    minutes: 120
    memory_gb: 3
  - name: density_baseline_train30_seed1
    run: >-
      bc.py env=Lift policy=baseline data.train_views=train30 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/baseline-train30/seed1/run.json
    minutes: 100
    memory_gb: 3
  - name: density_camvla_dagger_train30_seed1
    run: >-
      bc.py env=Lift policy=camvla_dagger data.train_views=train30 weights=outputs/competence/Lift_Panda/camvla-train30 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger-train30/seed1/run.json
    after: [density_camvla_train30_seed1]
    minutes: 30
    memory_gb: 3
  - name: density_camvla_train45_seed1
    run: >-
      bc.py env=Lift policy=camvla data.train_views=train45 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-train45/seed1/run.json
    minutes: 120
    memory_gb: 3
  - name: density_baseline_train45_seed1
    run: >-
      bc.py env=Lift policy=baseline data.train_views=train45 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/baseline-train45/seed1/run.json
    minutes: 100
    memory_gb: 3
  - name: density_camvla_dagger_train45_seed1
    run: >-
      bc.py env=Lift policy=camvla_dagger data.train_views=train45 weights=outputs/competence/Lift_Panda/camvla-train45 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger-train45/seed1/run.json
    after: [density_camvla_train45_seed1]
    minutes: 30
    memory_gb: 3
  - name: camvla_fused_seed0
    run: >-
      bc.py env=Lift policy=camvla policy.geo_features=fused "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-fused/seed0/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_detach_seed0
    run: >-
      bc.py env=Lift policy=camvla policy.geo_detach=true "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-detach/seed0/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_fused_detach_seed0
    run: >-
      bc.py env=Lift policy=camvla policy.geo_features=fused policy.geo_detach=true "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-fused-detach/seed0/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_rotonly_seed0
    run: >-
      bc.py env=Lift policy=camvla policy.geo_rotation_only=true "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-rotonly/seed0/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_Stack_seed1
    run: >-
      bc.py env=Stack policy=camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla/seed1/run.json
    after: [camvla_Stack_seed0]
    minutes: 150
    memory_gb: 5
  - name: baseline_Stack_seed1
    run: >-
      bc.py env=Stack policy=baseline "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline/seed1/run.json
    after: [camvla_Stack_seed0]
    minutes: 130
    memory_gb: 5
  - name: camvla_Stack_seed2
    run: >-
      bc.py env=Stack policy=camvla "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla/seed2/run.json
    after: [camvla_Stack_seed0]
    minutes: 150
    memory_gb: 5
  - name: baseline_Stack_seed2
    run: >-
      bc.py env=Stack policy=baseline "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline/seed2/run.json
    after: [camvla_Stack_seed0]
    minutes: 130
    memory_gb: 5
  # PickPlaceCan's other image runs wait for experiments/campaigns/diag_ppc.yaml: seed 0 (100 demos)
  # scored 66.2% on the test grid's training views, under the 70% gate; its features misread where the
  # can is (docs/competence.md). Neither 200 demos (65.4 vs 69.2%, p = 0.70) nor 128 px images (67.9 vs
  # 69.2%, p = 1) helped in diag_ppc.yaml, so the task keeps 84 px and its gate is judged on 3 seeds' mean
  - name: baseline_PickPlaceCan_seed0
    run: >-
      bc.py env=PickPlaceCan policy=baseline "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/baseline/seed0/run.json
    after: [camvla_PickPlaceCan_seed0]
    minutes: 130
    memory_gb: 6
  - name: camvla_PickPlaceCan_seed1
    run: >-
      bc.py env=PickPlaceCan policy=camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/camvla/seed1/run.json
    after: [camvla_PickPlaceCan_seed0]
    minutes: 150
    memory_gb: 6
  - name: baseline_PickPlaceCan_seed1
    run: >-
      bc.py env=PickPlaceCan policy=baseline "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/baseline/seed1/run.json
    after: [camvla_PickPlaceCan_seed0]
    minutes: 130
    memory_gb: 6
  # NutAssemblySquare's state bound on its own recipe (docs/competence.md, NutAssemblySquare): the
  # stock one (5k steps, 100 demos) scored 5.1% on the selection rollouts; 300 demos, the object
  # quaternions as rotation matrices and a 512-wide net scored 87.3% +- 3.8 over 3 seeds at 50k steps
  # (below the 90% gate; moved to outputs/diag_nut/.../state_wide50k_3seeds). Its validation loss was
  # still falling: 0.014 at 50k, 0.0106 at 100k in the single 100k-step training (diag_nut's
  # state_objmatrix100k_n300_wide), so 100k steps, snapshots at 50k and 100k. Its image policies
  # after the other tasks' seeds.
  - name: state_NutAssemblySquare
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix data.n_demos=300
      "policy.hidden=[512,512]" "policy.head_hidden=[512]" train.steps=100000 train.select_every=50000
      "eval.views=[0]" eval.episodes=100 "seeds=[0,1,2]" eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/state-custom_views/seed2/run.json
    minutes: 90  # measured 92 min beside another job: per seed 23-25 min of training with two 39-rollout selections, 6-7 min of 100 test rollouts
  - name: camvla_NutAssemblySquare_seed0
    run: >-
      bc.py env=NutAssemblySquare policy=camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/camvla/seed0/run.json
    minutes: 150
    memory_gb: 7
  - name: baseline_NutAssemblySquare_seed0
    run: >-
      bc.py env=NutAssemblySquare policy=baseline "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/baseline/seed0/run.json
    after: [camvla_NutAssemblySquare_seed0]
    minutes: 130
    memory_gb: 7
  - name: camvla_NutAssemblySquare_seed1
    run: >-
      bc.py env=NutAssemblySquare policy=camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/camvla/seed1/run.json
    after: [camvla_NutAssemblySquare_seed0]
    minutes: 150
    memory_gb: 7
  - name: baseline_NutAssemblySquare_seed1
    run: >-
      bc.py env=NutAssemblySquare policy=baseline "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/baseline/seed1/run.json
    after: [camvla_NutAssemblySquare_seed0]
    minutes: 130
    memory_gb: 7
  # The feature-source / pose ablations' second seeds come after Table 1's seeds (Stack, PickPlaceCan,
  # NutAssemblySquare): every ablation row has one seed first, the headline table its three.
  - name: camvla_fused_seed1
    run: >-
      bc.py env=Lift policy=camvla policy.geo_features=fused "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-fused/seed1/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_detach_seed1
    run: >-
      bc.py env=Lift policy=camvla policy.geo_detach=true "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-detach/seed1/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_fused_detach_seed1
    run: >-
      bc.py env=Lift policy=camvla policy.geo_features=fused policy.geo_detach=true "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-fused-detach/seed1/run.json
    minutes: 135
    memory_gb: 4
  - name: camvla_rotonly_seed1
    run: >-
      bc.py env=Lift policy=camvla policy.geo_rotation_only=true "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-rotonly/seed1/run.json
    minutes: 135
    memory_gb: 4
  # Tables 4-5 on the harder task (issue 13: Lift and one harder task): Stack, whose 15-deg rows are
  # Table 1's (CamVLA seed 0 at its 70% gate). Stack's 740-rollout evaluation takes ~30 min.
  - name: density_Stack_camvla_dagger_train15_seed0
    run: >-
      bc.py env=Stack policy=camvla_dagger weights=outputs/competence/Stack_Panda/camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger/seed0/run.json
    after: [camvla_Stack_seed0]
    minutes: 35
    memory_gb: 3
  # Third seeds: Table 1's (PickPlaceCan, NutAssemblySquare) and then Lift density's. Planned last on the
  # 2-core AVX2 machine (fp32, ~0.7 steps/s per 1-thread job), so that every table would first be filled
  # at 2 seeds; moved ahead of Stack's density rows and the multi-task jobs on 2026-12-25 (below)
  - name: camvla_PickPlaceCan_seed2
    run: >-
      bc.py env=PickPlaceCan policy=camvla "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/camvla/seed2/run.json
    after: [camvla_PickPlaceCan_seed0]
    minutes: 150
    memory_gb: 6
  - name: baseline_PickPlaceCan_seed2
    run: >-
      bc.py env=PickPlaceCan policy=baseline "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/PickPlaceCan_Panda/baseline/seed2/run.json
    after: [camvla_PickPlaceCan_seed0]
    minutes: 130
    memory_gb: 6
  - name: camvla_NutAssemblySquare_seed2
    run: >-
      bc.py env=NutAssemblySquare policy=camvla "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/camvla/seed2/run.json
    after: [camvla_NutAssemblySquare_seed0]
    minutes: 150
    memory_gb: 7
  - name: baseline_NutAssemblySquare_seed2
    run: >-
      bc.py env=NutAssemblySquare policy=baseline "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/NutAssemblySquare_Panda/baseline/seed2/run.json
    after: [camvla_NutAssemblySquare_seed0]
    minutes: 130
    memory_gb: 7
  # Density's third seed
  - name: density_camvla_train30_seed2
    run: >-
      bc.py env=Lift policy=camvla data.train_views=train30 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-train30/seed2/run.json
    minutes: 120
    memory_gb: 3
  - name: density_baseline_train30_seed2
    run: >-
      bc.py env=Lift policy=baseline data.train_views=train30 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/baseline-train30/seed2/run.json
    minutes: 100
    memory_gb: 3
  - name: density_camvla_dagger_train30_seed2
    run: >-
      bc.py env=Lift policy=camvla_dagger data.train_views=train30 weights=outputs/competence/Lift_Panda/camvla-train30 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger-train30/seed2/run.json
    after: [density_camvla_train30_seed2]
    minutes: 30
    memory_gb: 3
  - name: density_camvla_train45_seed2
    run: >-
      bc.py env=Lift policy=camvla data.train_views=train45 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla-train45/seed2/run.json
    minutes: 120
    memory_gb: 3
  - name: density_baseline_train45_seed2
    run: >-
      bc.py env=Lift policy=baseline data.train_views=train45 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/baseline-train45/seed2/run.json
    minutes: 100
    memory_gb: 3
  - name: density_camvla_dagger_train45_seed2
    run: >-
      bc.py env=Lift policy=camvla_dagger data.train_views=train45 weights=outputs/competence/Lift_Panda/camvla-train45 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift_Panda/camvla_dagger-train45/seed2/run.json
    after: [density_camvla_train45_seed2]
    minutes: 30
    memory_gb: 3
  # Stack's density rows and the multi-task policies wait for diag_stack.yaml's camvla_128px (2026-12-25):
  # were 128 px to lift Stack's CamVLA over its 70% gate, Stack's rows would change recipe, and its
  # density rows (whose 15-deg rows are Table 1's) with them; the 17 GB multi-task jobs would not fit
  # beside that 11 GB diagnostic either. The third seeds above need neither, so they run first.
  - name: density_Stack_camvla_train30_seed0
    run: >-
      bc.py env=Stack policy=camvla data.train_views=train30 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla-train30/seed0/run.json
    minutes: 150
    memory_gb: 4
  - name: density_Stack_baseline_train30_seed0
    run: >-
      bc.py env=Stack policy=baseline data.train_views=train30 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline-train30/seed0/run.json
    minutes: 130
    memory_gb: 4
  - name: density_Stack_camvla_dagger_train30_seed0
    run: >-
      bc.py env=Stack policy=camvla_dagger data.train_views=train30 weights=outputs/competence/Stack_Panda/camvla-train30 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger-train30/seed0/run.json
    after: [density_Stack_camvla_train30_seed0]
    minutes: 35
    memory_gb: 3
  - name: density_Stack_camvla_train45_seed0
    run: >-
      bc.py env=Stack policy=camvla data.train_views=train45 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla-train45/seed0/run.json
    minutes: 150
    memory_gb: 3
  - name: density_Stack_baseline_train45_seed0
    run: >-
      bc.py env=Stack policy=baseline data.train_views=train45 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline-train45/seed0/run.json
    minutes: 130
    memory_gb: 3
  - name: density_Stack_camvla_dagger_train45_seed0
    run: >-
      bc.py env=Stack policy=camvla_dagger data.train_views=train45 weights=outputs/competence/Stack_Panda/camvla-train45 "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger-train45/seed0/run.json
    after: [density_Stack_camvla_train45_seed0]
    minutes: 35
    memory_gb: 3
  - name: density_Stack_camvla_dagger_train15_seed1
    run: >-
      bc.py env=Stack policy=camvla_dagger weights=outputs/competence/Stack_Panda/camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger/seed1/run.json
    after: [camvla_Stack_seed1]
    minutes: 35
    memory_gb: 3
  - name: density_Stack_camvla_train30_seed1
    run: >-
      bc.py env=Stack policy=camvla data.train_views=train30 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla-train30/seed1/run.json
    minutes: 150
    memory_gb: 4
  - name: density_Stack_baseline_train30_seed1
    run: >-
      bc.py env=Stack policy=baseline data.train_views=train30 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline-train30/seed1/run.json
    minutes: 130
    memory_gb: 4
  - name: density_Stack_camvla_dagger_train30_seed1
    run: >-
      bc.py env=Stack policy=camvla_dagger data.train_views=train30 weights=outputs/competence/Stack_Panda/camvla-train30 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger-train30/seed1/run.json
    after: [density_Stack_camvla_train30_seed1]
    minutes: 35
    memory_gb: 3
  - name: density_Stack_camvla_train45_seed1
    run: >-
      bc.py env=Stack policy=camvla data.train_views=train45 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla-train45/seed1/run.json
    minutes: 150
    memory_gb: 3
  - name: density_Stack_baseline_train45_seed1
    run: >-
      bc.py env=Stack policy=baseline data.train_views=train45 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline-train45/seed1/run.json
    minutes: 130
    memory_gb: 3
  - name: density_Stack_camvla_dagger_train45_seed1
    run: >-
      bc.py env=Stack policy=camvla_dagger data.train_views=train45 weights=outputs/competence/Stack_Panda/camvla-train45 "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger-train45/seed1/run.json
    after: [density_Stack_camvla_train45_seed1]
    minutes: 35
    memory_gb: 3
  - name: multitask_camvla_seed0
    run: >-
      bc.py "tasks=[Lift,Stack,PickPlaceCan,Door,NutAssemblySquare]" policy=camvla "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift+Stack+PickPlaceCan+Door+NutAssemblySquare_Panda/camvla/seed0/run.json
    after: [camvla_Stack_seed0, camvla_PickPlaceCan_seed0, camvla_Door_seed0, camvla_NutAssemblySquare_seed0]  # every task's data
    minutes: 300
    memory_gb: 17
  - name: multitask_baseline_seed0
    run: >-
      bc.py "tasks=[Lift,Stack,PickPlaceCan,Door,NutAssemblySquare]" policy=baseline "seeds=[0]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift+Stack+PickPlaceCan+Door+NutAssemblySquare_Panda/baseline/seed0/run.json
    after: [camvla_Stack_seed0, camvla_PickPlaceCan_seed0, camvla_Door_seed0, camvla_NutAssemblySquare_seed0]  # every task's data
    minutes: 300
    memory_gb: 17
  - name: multitask_camvla_seed1
    run: >-
      bc.py "tasks=[Lift,Stack,PickPlaceCan,Door,NutAssemblySquare]" policy=camvla "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift+Stack+PickPlaceCan+Door+NutAssemblySquare_Panda/camvla/seed1/run.json
    after: [camvla_Stack_seed0, camvla_PickPlaceCan_seed0, camvla_Door_seed0, camvla_NutAssemblySquare_seed0]  # every task's data
    minutes: 300
    memory_gb: 17
  - name: multitask_baseline_seed1
    run: >-
      bc.py "tasks=[Lift,Stack,PickPlaceCan,Door,NutAssemblySquare]" policy=baseline "seeds=[0,1]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Lift+Stack+PickPlaceCan+Door+NutAssemblySquare_Panda/baseline/seed1/run.json
    after: [camvla_Stack_seed0, camvla_PickPlaceCan_seed0, camvla_Door_seed0, camvla_NutAssemblySquare_seed0]  # every task's data
    minutes: 300
    memory_gb: 17

  - name: density_Stack_camvla_dagger_train15_seed2
    run: >-
      bc.py env=Stack policy=camvla_dagger weights=outputs/competence/Stack_Panda/camvla "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger/seed2/run.json
    after: [camvla_Stack_seed2]
    minutes: 35
    memory_gb: 3
  - name: density_Stack_camvla_train30_seed2
    run: >-
      bc.py env=Stack policy=camvla data.train_views=train30 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla-train30/seed2/run.json
    minutes: 150
    memory_gb: 4
  - name: density_Stack_baseline_train30_seed2
    run: >-
      bc.py env=Stack policy=baseline data.train_views=train30 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline-train30/seed2/run.json
    minutes: 130
    memory_gb: 4
  - name: density_Stack_camvla_dagger_train30_seed2
    run: >-
      bc.py env=Stack policy=camvla_dagger data.train_views=train30 weights=outputs/competence/Stack_Panda/camvla-train30 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger-train30/seed2/run.json
    after: [density_Stack_camvla_train30_seed2]
    minutes: 35
    memory_gb: 3
  - name: density_Stack_camvla_train45_seed2
    run: >-
      bc.py env=Stack policy=camvla data.train_views=train45 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla-train45/seed2/run.json
    minutes: 150
    memory_gb: 3
  - name: density_Stack_baseline_train45_seed2
    run: >-
      bc.py env=Stack policy=baseline data.train_views=train45 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/baseline-train45/seed2/run.json
    minutes: 130
    memory_gb: 3
  - name: density_Stack_camvla_dagger_train45_seed2
    run: >-
      bc.py env=Stack policy=camvla_dagger data.train_views=train45 weights=outputs/competence/Stack_Panda/camvla-train45 "seeds=[0,1,2]" eval.episodes=20 eval.progress=false out_root=outputs/competence
    done: outputs/competence/Stack_Panda/camvla_dagger-train45/seed2/run.json
    after: [density_Stack_camvla_train45_seed2]
    minutes: 35
    memory_gb: 3
