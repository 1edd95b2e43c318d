# Why PickPlaceCan's CamVLA-lite misses the >= 70% gate (issue 13; seed 0: 66.2% seen on the test grid).
# A recipe is judged on the training views with placements of their own: seed 2,500,000 on, 6 per
# view, distinct (78 rollouts), disjoint from the test's (1,000,000 on) and from the checkpoint
# selection's (2,000,000 on: bc.py refuses an evaluation that overlaps it), the same for every row.
# What is known (docs/competence.md, "PickPlaceCan's image policy and its 70% gate"): the failures
# close the gripper ~4.6 cm from the can, mostly short along the camera's ray; the image features place
# the can relative to the hand to ~0.7 cm on held-out demos as on training ones; chunks of 5 beat 2
# and 10 (on the selection placements, seed 0's weights).
#   python experiments/campaign.py experiments/campaigns/diag_ppc.yaml --until HH:MM
archive: [outputs/diag_ppc]
carries_over: true  # an unfinished training's checkpoint is archived (archive.py)
jobs:
  - name: camvla_n100_reference
    # seed 0 of Table 1 (100 demos), its weights on this file's 78 rollouts: the row the others pair with
    run: >-
      bc.py env=PickPlaceCan policy=camvla weights=outputs/competence/PickPlaceCan_Panda/camvla/seed0
      name=camvla_n100_reference "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6
      eval.seed=2500000 eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_n100_reference/run.json
    env: {OMP_NUM_THREADS: "1"}
    minutes: 15
  - name: camvla_n200
    # twice the demos (placements), the rest of the recipe as seed 0's
    run: >-
      bc.py env=PickPlaceCan policy=camvla data.n_demos=200 'seeds=[0]' name=camvla_n200
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6 eval.seed=2500000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_n200/seed0/run.json
    env: {OMP_NUM_THREADS: "1"}
    minutes: 150
  - name: camvla_128px
    # more pixels per can (the failures are the features' misreading of where the can is, from the first
    # frames; at 84 px the can is ~4 px wide): 128 px, the paper profile's size; 100 demos as seed 0.
    # Renders the 13 training views at 128 px first (9.2 GB of images in memory to train)
    run: >-
      bc.py env=PickPlaceCan policy=camvla policy.image_size=128 'seeds=[0]' name=camvla_128px
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6 eval.seed=2500000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_128px/seed0/run.json
    memory_gb: 12
    env: {OMP_NUM_THREADS: "1"}
    minutes: 240
  - name: camvla_steps24k
    # the schedule's length, the lever diag_stack.yaml tests on Stack (whose trainings all chose their last
    # snapshot): 24,000 steps, 6 snapshots scored (every 4,000), 100 demos and 84 px as seed 0
    run: >-
      bc.py env=PickPlaceCan policy=camvla train.steps=24000 train.select_every=4000 'seeds=[0]'
      name=camvla_steps24k "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6
      eval.seed=2500000 eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_steps24k/seed0/run.json
    memory_gb: 6
    env: {OMP_NUM_THREADS: "1"}
    minutes: 240
  # as diag_stack.yaml: both weights again on 20 placements per training view (260 rollouts, seed
  # 2,600,000 on), the pair that decides the schedule's length
  - name: camvla_n100_reference_n260
    run: >-
      bc.py env=PickPlaceCan policy=camvla weights=outputs/competence/PickPlaceCan_Panda/camvla/seed0
      name=camvla_n100_reference_n260 "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]"
      eval.episodes=20 eval.seed=2600000 eval.placements=distinct eval.videos=0 eval.progress=false
      out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_n100_reference_n260/run.json
    env: {OMP_NUM_THREADS: "1"}
    minutes: 25
    memory_gb: 3
  - name: camvla_steps24k_n260
    run: >-
      bc.py env=PickPlaceCan policy=camvla weights=outputs/diag_ppc/PickPlaceCan_Panda/camvla_steps24k/seed0
      train.steps=24000 train.select_every=4000
      name=camvla_steps24k_n260 "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]"
      eval.episodes=20 eval.seed=2600000 eval.placements=distinct eval.videos=0 eval.progress=false
      out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_steps24k_n260/run.json
    after: [camvla_steps24k]
    env: {OMP_NUM_THREADS: "1"}
    minutes: 25
    memory_gb: 3
