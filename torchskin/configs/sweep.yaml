# `torchskin config sweep --out sweep.yaml`, then `torchskin sweep --config sweep.yaml`
# (relative paths are against this file's folder)
# Every combination of the grid's values is one trial; each trial's config is `base` with the
# grid's values set at their (dotted) keys. Finished trials are skipped when the sweep is rerun.
trial: fit-recovery          # fit-recovery (fitting engine on planted curves) | joint (a joint.yaml: torchskin config joint)
out: out/sweep
base:
  model: absorptive-exponential
  normalization: scale
  method: gradient
  curves: 64                 # curves with planted parameters per trial
  bins: 35                   # 0–70° in 2° bins (conventions: Faces and age)
  noise: 0.01                # relative noise σ
  seed: 0
  bounds: {slope: [0.01, 2.0]}
grid:
  model: [rh-exponential, absorptive-exponential]
  noise: [0.005, 0.02]
  seed: [0, 1]
ray:
  address: null              # null: a local instance; "auto": the cluster `ray start` joined
  num_cpus_per_trial: 1
