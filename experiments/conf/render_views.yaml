# python experiments/render_views.py dataset=data/Lift_Panda.hdf5 views=train15
dataset: ???            # a demo file from collect.py
views: train15          # grid name: train15 / train30 / train45 / test / test_vs_trainN / canonical
image_size: 84
pivot: workspace        # workspace / optical_axis / base
render_quality: fast    # fast / full
drift: false            # render a drifting hand-held camera around each view instead
drift_seed: 0
overwrite: false        # re-render views whose file exists
progress: true
workers: 0              # processes rendering views side by side; 0 = one per CPU core

hydra:
  run:
    dir: outputs/render_views/${now:%Y-%m-%d_%H-%M-%S}
