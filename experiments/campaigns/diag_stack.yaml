# Why Stack's CamVLA-lite misses the >= 70% gate (issue 13; 3 seeds: 70.4 / 67.3 / 63.5% = 67.1% on the
# test grid's training views). Every Stack training so far (3 CamVLA, 3 baseline seeds) chose its last
# snapshot: the selection score climbed to the end of the 12,000 steps (CamVLA seed 2: 8 / 51 / 54 / 64 /
# 64 / 72% at 2k..12k), and 12,000 steps of 64 show the 92,209 training samples (100 demos x 13 views)
# only 8.3 times. So the first lever is the length of the schedule: 24,000 steps, the cosine decay
# stretched with it, 6 snapshots scored as in the recipe (every 4,000 steps), the rest unchanged.
# Judged as diag_ppc.yaml judges a recipe: the 13 training views with placements of their own (seed
# 2,500,000 on, 6 per view, distinct: 78 rollouts, disjoint from the test's and the selection's), the
# same for every row, paired against seed 0's weights there (python experiments/compare.py <run> <ref>).
#   python experiments/campaign.py experiments/campaigns/diag_stack.yaml --until HH:MM
archive: [outputs/diag_stack]
carries_over: true  # an unfinished training's checkpoint is archived (archive.py)
# 1 thread per job, two runners side by side on the 2 cores. Steps 13000-14000 ran alone with 2 threads
# (2026-12-24, AVX2 EPYC, fp32): 1.3 steps/s against 1.07 with 1 thread beside another training, so
# two 1-thread jobs do 1.6x the work of one 2-thread job, and the file went back to 1 thread
env: {OMP_NUM_THREADS: "1"}
jobs:
  - name: camvla_reference
    # seed 0 of Table 1 (12,000 steps), its weights on this file's 78 rollouts: the row the others pair with
    run: >-
      bc.py env=Stack policy=camvla weights=outputs/competence/Stack_Panda/camvla/seed0
      name=camvla_reference "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6
      eval.seed=2500000 eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_reference/run.json
    minutes: 15
    memory_gb: 3
  - name: camvla_steps24k
    # twice the schedule, the rest of the recipe as seed 0's
    run: >-
      bc.py env=Stack policy=camvla train.steps=24000 train.select_every=4000 'seeds=[0]' name=camvla_steps24k
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6 eval.seed=2500000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_steps24k/seed0/run.json
    minutes: 240
    memory_gb: 5
  # 78 rollouts resolve only large gains (the reference's Wilson interval is +-10 points), and a Stack
  # rollout costs ~2 s: both weights again on 20 placements per training view (260 rollouts, seed
  # 2,600,000 on, disjoint from the 78's), the pair that decides the lever
  - name: camvla_reference_n260
    run: >-
      bc.py env=Stack policy=camvla weights=outputs/competence/Stack_Panda/camvla/seed0
      name=camvla_reference_n260 "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=20
      eval.seed=2600000 eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_reference_n260/run.json
    minutes: 15
    memory_gb: 3
  - name: camvla_steps24k_n260
    run: >-
      bc.py env=Stack policy=camvla weights=outputs/diag_stack/Stack_Panda/camvla_steps24k/seed0
      train.steps=24000 train.select_every=4000
      name=camvla_steps24k_n260 "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=20
      eval.seed=2600000 eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_steps24k_n260/run.json
    after: [camvla_steps24k]
    minutes: 15
    memory_gb: 3
  # Result (2026-12-24): 24k steps 72.3% [66.6, 77.4] against the reference's 70.0% [64.2, 75.2] on the
  # 260 (48 vs 42 discordant, McNemar p = 0.6): twice the compute for no resolved gain, so the rows keep
  # 12,000 steps. The next lever costs nothing per step: an exponential moving average of the weights
  # (decay 0.999, a horizon of ~1,000 of the 12,000 steps; snapshots and the saved policy are the EMA),
  # which the NutAssemblySquare state recipe gained 33/39 against 30/39 from (docs/competence.md)
  - name: camvla_ema
    run: >-
      bc.py env=Stack policy=camvla train.ema=0.999 'seeds=[0]' name=camvla_ema
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6 eval.seed=2500000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_ema/seed0/run.json
    minutes: 240
    memory_gb: 5
  - name: camvla_ema_n260
    run: >-
      bc.py env=Stack policy=camvla weights=outputs/diag_stack/Stack_Panda/camvla_ema/seed0 train.ema=0.999
      name=camvla_ema_n260 "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=20
      eval.seed=2600000 eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_ema_n260/run.json
    after: [camvla_ema]
    minutes: 15
    memory_gb: 3
  # Result (2026-12-25): the EMA 72.7% [67.0, 77.7] against 70.0% on the 260 (43 vs 36, p = 0.5). Both
  # levers left the failures' cause alone: the cube located to ~1 cm by features 6 px wide. The next lever
  # is the encoder's capacity at the same 21 x 21 feature map (twice the widths, 2.5x the step's cost:
  # 0.31 -> 0.78 s per bf16 step on one Zen 4 thread beside two jobs; ResNet-18's 3 x 3 map at 84 px
  # would coarsen the keypoints instead, 1.18 s). Only for a machine with bf16 units (~2-3 h); fp32 on
  # the AVX2 EPYC would take ~15 h. Judged on the 260 rollouts directly, against camvla_reference_n260.
  - name: camvla_wide
    run: >-
      bc.py env=Stack policy=camvla "policy.encoder_channels=[64,128,128,256]" 'seeds=[0]' name=camvla_wide
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=20 eval.seed=2600000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_wide/seed0/run.json
    minutes: 180
    memory_gb: 6
  # Result (2026-12-25): twice the widths 65.0% [59.0, 70.5] against the reference's 70.0% on the 260
  # (38 vs 51 discordant, McNemar p = 0.2; selection 13 / 44 / 54 / 62 / 69 / 64% at 2k..12k, 10k chosen;
  # 7,603 s of bf16 training on one thread beside two jobs): capacity is not the lever either
  # The failures grasp the cube off-centre across the camera's ray (2.0 cm against 1.0 cm in the
  # successes), i.e. sideways in the image, where a position is read off pixels: 3 pixels at 84 px (0.66 cm
  # each at the orbit's pivot), the cube 6 px wide, the keypoints on a 21 x 21 map. PickPlaceCan's 128 px
  # run (67.9% against 69.2%, diag_ppc.yaml) tested pixels against an error along the ray (depth), which
  # pixels resolve less; Stack's is the case they should. 128 px (the paper profile's size): a 32 x 32
  # map, the cube ~9 px, ~2.3x the step's cost and images' memory (7,855 frames x 13 views: 4.7 GiB).
  # Renders the 13 views at 128 px first.
  - name: camvla_128px
    run: >-
      bc.py env=Stack policy=camvla policy.image_size=128 'seeds=[0]' name=camvla_128px
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=20 eval.seed=2600000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_stack
    done: outputs/diag_stack/Stack_Panda/camvla_128px/seed0/run.json
    minutes: 240
    memory_gb: 7
