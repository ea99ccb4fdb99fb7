# A seconds-long grid of the cheap "toy" task (a circle drive with a chosen scale error,
# heading drift and noise): checks a local or remote Dask setup and the report without
# any real data.
#
#   geovo experiment examples/toy_grid.yaml --workers 2 --out results/toy
#   geovo experiment examples/toy_grid.yaml --scheduler tcp://HOST:8786 --out /shared/toy
#   geovo report results/toy
name: toy_grid
task: toy
datasets:
  - {name: loop, path: .}
axes:
  scale_error: [0.0, 0.02, -0.05]
  yaw_drift_deg_per_m: [0.0, 0.05]
fixed:
  noise_m: 0.2
  sleep_s: 0.2
