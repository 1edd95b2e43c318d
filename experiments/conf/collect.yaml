# python experiments/collect.py env=Lift n_demos=100
defaults:
  - env: Lift
  - _self_

n_demos: 100          # demos the file holds at the end (successful ones unless keep_failed)
seed: 0               # env seed (fixes the model, e.g. Lift's cube size) and the episode seeds
noise: ${env.demo_noise}  # std of the expert's action noise (the task's own: camvla_suite.tasks)
keep_failed: false    # also keep failed episodes
resume: false         # append to an existing file instead of refusing to overwrite it
commit_every: 10      # demos per atomic commit: a crash loses at most this many new demos
path: data/${env.task}_${env.robot}_n${n_demos}${noise_tag:${noise}}.hdf5   # bc.py's data.path
progress: true

hydra:
  run:
    dir: outputs/collect/${env.task}_${env.robot}/${now:%Y-%m-%d_%H-%M-%S}
