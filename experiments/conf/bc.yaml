# python experiments/bc.py env=Lift                      (the default run: 42 min from a fresh clone on 2 cores)
# python experiments/bc.py env=Lift policy=baseline
# python experiments/bc.py env=Lift policy.hand_eye=ground_truth     (CamVLA-dagger)
# python experiments/bc.py env=Lift policy.state_frame=camera        (CamVLA-star)
# python experiments/bc.py env=Lift debug=true                       (tiny smoke run, ~2 min)
# python experiments/bc.py env=Lift +profile=paper                   (paper-sized, for a GPU)
# python experiments/bc.py -m +ablation=variants                     (a paper ablation: conf/ablation/*.yaml)
# torchrun --nproc_per_node=2 experiments/bc.py env=Lift             (DDP)
defaults:
  - env: Lift
  - policy: camvla
  - _self_

name: null              # run name; null = the variant (camvla, baseline, camvla_dagger, ...)
seed: 0                 # seeds training; the demos and evaluation have their own seeds below
seeds: null             # a list, e.g. [0,1,2]: one run per training seed in <name>/seed<k>, aggregated in <name>/seeds.json
device: auto            # auto / cpu / cuda / cuda:1
resume: false           # continue the run in out_dir (a finished run is re-evaluated only)
overwrite: false        # delete an existing run folder of the same name first
skip_done: false        # a finished run (run.json exists) is left as it is: re-running a sweep does only what is missing
reuse_training: true    # take the weights of a finished run with the same training recipe (see bc.py's docstring)
reuse_roots: [outputs, "${out_root}"]  # where to look for such runs
debug: false            # tiny sizes for a smoke test (see `debug_sizes`)
out_root: outputs/bc    # runs go to ${out_root}/<task>_<robot>/<name>
tasks: null             # multi-task: a list of env names, e.g. [Lift,Stack]; null = just `env`

data:
  n_demos: 100          # successful expert demos (collected once, cached at `path`)
  seed: 0               # demo env seed (fixes the model) and episode seeds
  noise: 0.0            # expert action noise
  path: data/${env.task}_${env.robot}_n${data.n_demos}.hdf5   # {task} is substituted for multi-task
  train_views: train15  # rendered views: train15 / train30 / train45 (the paper's 15-deg grid: 13 views)
  in_memory: true       # load every image into RAM (13 views x 100 demos at 84 px ~ 1.2 GB)

train:
  steps: 12000          # ~33 min on 2 cores in bf16 (with selection); the image pathway needs them (docs/competence.md)
  batch_size: 64        # global batch (split over DDP processes)
  lr: 3.0e-4
  weight_decay: 1.0e-4
  warmup_steps: 200
  grad_clip: 1.0
  checkpoint_every: 1000
  log_every: 50
  eval_every: 1000      # validation loss on the held-out demos
  num_workers: 0
  ema: 0.0              # EMA decay of the weights (0 = off); the saved policy is the average
  select_every: 2000    # steps between snapshots scored by rollouts on the training views (0 = keep the last weights)
  precision: auto       # auto: bf16 autocast on a CPU with AMX (or a bf16 GPU), else fp32; or fp32 / bf16

select:                 # checkpoint selection (train.select_every > 0): never on the test views or placements
  episodes: 3           # per training view (13 views: 39 rollouts per snapshot)
  seed: 2000000         # episode j resets with seed + j: disjoint from the demos' and eval.seed's placements

eval:
  views: null           # null = the 5-deg test grid marked against data.train_views' interval
  episodes: 10          # per view: 37 views x 10 = 370 rollouts
  seed: 1000000
  hand_eye: policy      # policy / predicted / ground_truth / noisy
  noise_deg: 0.0
  hand_eye_refresh: null  # null: as the policy was configured; chunk / step / episode (the first pass's, kept)
  drift: false
  drift_amplitude_deg: 10.0
  horizon: null         # null = the env's horizon
  workers: 0            # 0 = one env process per core
  videos: 4
  progress: true

debug_sizes:            # applied on top when debug=true
  data: {n_demos: 3, train_views: train45, path: "data/debug_${env.task}_${env.robot}_n3.hdf5"}
  train: {steps: 6, batch_size: 8, warmup_steps: 2, checkpoint_every: 3, log_every: 2, eval_every: 3, select_every: 3}
  select: {episodes: 1}
  eval: {views: [0.0, 10.0, 45.0], episodes: 1, horizon: 10, videos: 1}
  out_root: outputs/bc_debug

hydra:
  run:
    dir: ${out_root}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:                # -m (multirun, e.g. +ablation=...): the local launcher runs the jobs one after another;
    dir: ${out_root}/multirun/${now:%Y-%m-%d_%H-%M-%S}   # hydra/launcher=submitit_slurm sends them to a cluster
    subdir: ${hydra.job.num}
  job:
    chdir: false
