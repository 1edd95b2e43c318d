# Why NutAssemblySquare's state bound fails its >= 90% gate (issue 13), one training each, read on the
# 39 selection rollouts of the training views (placements select.seed=2000000.., never the test's).
# Known so far (docs/competence.md): 0 / 2.6 / 5.1% at 2k / 4k / 5k steps on the stock recipe, 5.1%
# with the rotation matrix as proprio, 7.7% with demo noise 0.1; the failures close the gripper 4.4 cm
# from the nut's handle and turn the hand up to 180 deg: the expert's grasp heading is a discontinuous
# choice (two headings across the handle x four peg headings x two ways to turn), which an MSE head
# averages; yet the flow-matching head gives 2.6% (state_flow).
#   python experiments/campaign.py experiments/campaigns/diag_nut.yaml --until HH:MM
# done = train/policy.pt: written after the selection rollouts, which are what these jobs measure
archive: [outputs/diag_nut]
carries_over: true  # an unfinished training's checkpoint is archived (archive.py)
jobs:
  - name: state_noise0.1
    run: >-
      bc.py env=NutAssemblySquare policy=state data.noise=0.1 name=state_noise0.1 train.steps=5000 train.select_every=5000
      "eval.views=[0]" eval.episodes=20 eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_noise0.1/train/policy.pt
    minutes: 45
  - name: state_flow
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.action_head=flow name=state_flow train.steps=5000 train.select_every=5000
      "eval.views=[0]" eval.episodes=20 eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_flow/train/policy.pt
    minutes: 50
  - name: state_objmatrix50k_n300
    # the matrix policy's validation loss levels off at ~0.027 by 35k steps: 3x the demos
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix data.n_demos=300
      name=state_objmatrix50k_n300 train.steps=50000 train.select_every=50000 "eval.views=[0]"
      eval.episodes=20 eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k_n300/train/policy.pt
    minutes: 45  # 300 demos (a file of their own) at ~6 s each alone, 50,000 steps, one selection
  - name: state_steps50k
    # the stock recipe sees each sample ~19 times in 5,000 steps of 64; robomimic and Diffusion Policy
    # train low-dim Square for thousands of epochs. A state step costs ~5 ms (OMP_WAIT_POLICY=PASSIVE)
    run: >-
      bc.py env=NutAssemblySquare policy=state name=state_steps50k train.steps=50000 train.select_every=25000
      "eval.views=[0]" eval.episodes=20 eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_steps50k/train/policy.pt
    minutes: 25
  - name: state_objmatrix50k
    # the nut-to-hand quaternion sits near 180 deg and changes sign ~12 times per demo: its rotation
    # matrix instead (policy.object_rotation=matrix), at the 50k-step budget
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix name=state_objmatrix50k
      train.steps=50000 train.select_every=25000 "eval.views=[0]" eval.episodes=20 eval.progress=false
      out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k/train/policy.pt
    minutes: 25
  - name: state_objmatrix50k_k1
    # state_objmatrix50k's weights re-planning every step instead of every 5 (an execution option):
    # the peg needs ~2 deg and ~4 mm. On the selection's own 39 placements (seeds 2,000,000.., one
    # view: the state policy sees no image), so the two are paired episode by episode
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix train.steps=50000
      train.select_every=25000 weights=outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k
      policy.n_action_steps=1 name=state_objmatrix50k_k1 "eval.views=[0]" eval.episodes=39 eval.seed=2000000
      eval.placements=distinct eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k_k1/run.json
    minutes: 10
  - name: state_objmatrix50k_k10
    # the same weights executing whole chunks of 10 (k = 1 gave 15/39 against k = 5's 27/39)
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix train.steps=50000
      train.select_every=25000 weights=outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k
      policy.n_action_steps=10 name=state_objmatrix50k_k10 "eval.views=[0]" eval.episodes=39 eval.seed=2000000
      eval.placements=distinct eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k_k10/run.json
    minutes: 10
  - name: state_objmatrix100k_n300_wide
    # state_objmatrix50k_n300 (76.9%) ended with training loss 0.019 against validation 0.021: not
    # over-fitting but under-fitting, so twice the steps and twice the widths (trunk 512x2, head 512)
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix data.n_demos=300
      "policy.hidden=[512,512]" "policy.head_hidden=[512]" name=state_objmatrix100k_n300_wide
      train.steps=100000 train.select_every=50000 "eval.views=[0]" eval.episodes=20 eval.progress=false
      out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix100k_n300_wide/train/policy.pt
    minutes: 40
  - name: state_objmatrix50k_n300_flow
    # the failures turn the hand ~150 deg where the successes turn ~94: the expert's discrete heading
    # choice near its boundaries, which a flow-matching head can represent and an MSE head averages
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix data.n_demos=300
      policy.action_head=flow name=state_objmatrix50k_n300_flow train.steps=50000 train.select_every=50000
      "eval.views=[0]" eval.episodes=20 eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_objmatrix50k_n300_flow/train/policy.pt
    minutes: 30
  - name: state_wide50k_ema_seed1
    # tables.yaml's 3-seed state bound on the wide recipe scores 87.2% / 76.9% (seeds 0 / 1) on the
    # selection rollouts at 50k steps and 15.4% / 71.8% at 25k: the weights swing from snapshot to
    # snapshot. An EMA of the weights (decay 0.999, Diffusion Policy's practice) on seed 1, the weaker
    # seed, paired with its 30/39 on the same 39 placements
    run: >-
      bc.py env=NutAssemblySquare policy=state policy.object_rotation=matrix data.n_demos=300
      "policy.hidden=[512,512]" "policy.head_hidden=[512]" train.steps=50000 train.select_every=25000
      train.ema=0.999 seed=1 name=state_wide50k_ema_seed1 "eval.views=[0]" eval.episodes=20
      eval.progress=false out_root=outputs/diag_nut
    done: outputs/diag_nut/NutAssemblySquare_Panda/state_wide50k_ema_seed1/train/policy.pt
    minutes: 30
# state_wide50k_3seeds (in outputs/diag_nut, not a job here): tables.yaml's first 3-seed state bound,
# the wide recipe at 50k steps (87.3% +- 3.8 on 100 test rollouts per seed), moved here when tables.yaml
# took the 100k-step recipe so that Table 1 reads one state run per task
