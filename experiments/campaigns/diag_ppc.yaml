# Why PickPlaceCan's CamVLA-lite misses the >= 70% gate (issue 13; seed 0: 66.2% seen on the test grid),
# judged on the training views with selection placements only (seed 2,000,000 on, 6 per view,
# distinct: 78 rollouts; never the test's). Known (docs/competence.md, "PickPlaceCan's image policy"):
# seed 0 scores 73.1% there executing chunks of 5, 69.2% with 10, 59.0% with 2; 23 of 26 replayed
# failures never reached the can (the grasp closes 3-7 cm off it), and success per placement
# falls with the distance to the nearest demo placement (r = -0.52 over the 20 test placements),
# while the image features locate the can on held-out demos as well as on training ones (0.74 vs
# 0.75 cm median): placement coverage, not over-fitting of the seen ones.
#   python experiments/campaign.py experiments/campaigns/diag_ppc.yaml --until HH:MM
archive: [outputs/diag_ppc]
carries_over: true  # an unfinished training's checkpoint is archived (archive.py)
jobs:
  - name: camvla_n200
    # twice the demos (placements), the rest of the recipe as seed 0's
    run: >-
      bc.py env=PickPlaceCan policy=camvla data.n_demos=200 'seeds=[0]' name=camvla_n200
      "eval.views=[-90,-75,-60,-45,-30,-15,0,15,30,45,60,75,90]" eval.episodes=6 eval.seed=2000000
      eval.placements=distinct eval.videos=0 eval.progress=false out_root=outputs/diag_ppc
    done: outputs/diag_ppc/PickPlaceCan_Panda/camvla_n200/seed0/run.json
    env: {OMP_NUM_THREADS: "1"}
    minutes: 150
