# The default of `torchskin train` (LightningCLI: any key can be overridden, e.g. --model.lam 0.5
#   --trainer.max_epochs 10; --print_config shows the resolved config). A copy to edit:
#   `torchskin config joint --out joint.yaml`, then `torchskin train --config joint.yaml`.
# Relative paths are against this file's folder, or the working folder for the packaged copy.
seed_everything: 0
trainer:
  accelerator: auto          # CPU here; a GPU when there is one
  devices: 1                 # DDP: --trainer.devices 4 --trainer.strategy ddp (each rank gets its share of subjects)
  max_epochs: 30
  deterministic: true
  default_root_dir: out/joint    # checkpoints in lightning_logs/version_*/checkpoints
  log_every_n_steps: 1
model:
  model: absorptive-exponential
  features: [slope, beta, absorption]
  head: linear               # linear | mlp | ordinal | population
  lam: 0.001                 # λ: rendering loss + λ · (age loss + anchor + fidelity terms)
  normalization: scale
  bounds: null               # null: the study's ranges (conventions: Faces and age)
  fixed: null                # null: the model's held study values (study_policy: n = 1.37)
  fit_method: gradient
  head_options:
    hidden: 16               # the mlp head's hidden units
    age_loss: ce             # ce (the study's age groups) | mse (age in years)
    lr: 0.05                 # Adam's, for a head that does not start two-stage
    weight_decay: 20.0       # L2 on the head, relative to the age loss
    balanced: true           # inverse-frequency weights of the age groups
  joint:
    start: two-stage         # two-stage (fit + the head's optimum on it: step 0 is the two-stage answer) | fit | defaults
    physics_lr: 0.001
    anchor: 1.0              # ½ Σ ((p − p̂)/σ̂)²: the fit's standard errors hold the training physics
    fidelity: 1.0            # ½ Δχ²: the curves' χ² rise over the fit's noise
    select: true             # keep the epoch (0 = the start) with the lowest validation age loss
data:
  dataset: null              # a capture dataset folder; null renders the synthetic cohort
  cohort_dir: out/cohort     # one folder per cohort setting below it, rendered once, then reused
  subjects: 48
  age_effect: 0.02           # slope rises by this per decade; 0 is a null cohort
  size: 64
  regions: null              # null: forehead, left_cheek, right_cheek, nose
  channels: null             # null: R, G, B
  fractions: [0.6, 0.2, 0.2]
  batch_size: 16
  loading:
    seed: 0                  # of the split and the batch order
    cohort_seed: 0           # of the synthetic cohort
    num_workers: 0
