# python experiments/bc.py env=Lift                      (the default run: 42 min from a fresh clone on 2 cores)
# python experiments/bc.py env=Lift policy=baseline
# python experiments/bc.py env=Lift policy.hand_eye=ground_truth     (CamVLA-dagger)
# python experiments/bc.py env=Lift policy.state_frame=camera        (CamVLA-star)
# python experiments/bc.py env=Lift debug=smoke                      (tiny smoke run, ~2 min)
# python experiments/bc.py env=Lift +profile=paper                   (paper-sized, for a GPU)
# python experiments/bc.py -m ablation=variants                      (a paper ablation: conf/ablation/*.yaml)
# torchrun --nproc_per_node=2 experiments/bc.py env=Lift             (DDP)
defaults:
  - /_defaults/train    # policies.TrainConfig's defaults
  - /_defaults/eval     # evaluation.EvalConfig's defaults
  - env: Lift
  - policy: camvla      # a preset of policies.config.PRESETS: state, baseline, camvla, camvla_dagger, ...
  - _self_
  - optional ablation: null   # ablation=<name>: a paper ablation (conf/ablation/), with -m
  - optional debug: null      # debug=smoke: tiny sizes (conf/debug/smoke.yaml), after the ablation's

name: null              # run name; null = the variant (camvla, baseline, camvla_dagger, ...)
seed: 0                 # seeds training; the demos and evaluation have their own seeds below
seeds: null             # a list, e.g. [0,1,2]: one run per training seed in <name>/seed<k>, aggregated in <name>/seeds.json
device: auto            # auto / cpu / cuda / cuda:1
resume: false           # continue the run in out_dir (a finished run is re-evaluated only)
overwrite: false        # delete an existing run folder of the same name first
skip_done: false        # a finished run (run.json exists) is left as it is: re-running a sweep does only what is missing
weights: null           # a finished run whose weights this run evaluates with its own execution options, e.g.
                        # policy=camvla_dagger weights=outputs/bc/Lift_Panda/camvla (with seeds: <run>/seed<k>)
out_root: outputs/bc    # runs go to ${out_root}/<task>_<robot>/<name>
tasks: null             # multi-task: a list of env names, e.g. [Lift,Stack]; null = just `env`

data:
  n_demos: 100          # successful expert demos (collected once, cached at `path`)
  seed: 0               # demo env seed (fixes the model) and episode seeds
  noise: ${env.demo_noise}  # std of the expert's action noise (the task's own: camvla_suite.tasks)
  path: data/${env.task}_${env.robot}_n${data.n_demos}${noise_tag:${data.noise}}.hdf5   # per task for multi-task
  train_views: train15  # rendered views: train15 / train30 / train45 (the paper's 15-deg grid: 13 views)
  in_memory: true       # load every image into RAM (13 views x 100 demos at 84 px ~ 1.2 GB)

select:                 # checkpoint selection (train.select_every > 0): never on the test views or placements
  episodes: 3           # per training view (13 views: 39 rollouts per snapshot)
  seed: 2000000         # episode j resets with seed + j: disjoint from the demos' and eval.seed's placements

# train.* and eval.* default to policies.TrainConfig and evaluation.EvalConfig (experiments/defaults.py),
# policy.* to policies.PolicyConfig's preset: only what this script needs differently is set here
eval:
  views: null           # null = the 5-deg test grid, seen/unseen against data.train_views' interval

hydra:
  run:
    dir: ${out_root}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:                # -m (multirun, e.g. ablation=...): the local launcher runs the jobs one after another;
    dir: ${out_root}/multirun/${now:%Y-%m-%d_%H-%M-%S}   # hydra/launcher=submitit_slurm sends them to a cluster
    subdir: ${hydra.job.num}
  job:
    chdir: false
