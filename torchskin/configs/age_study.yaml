# The thesis's chapter 5 age study: the default of `torchskin age-study` (a copy to edit:
# `torchskin config age_study --out age_study.yaml`). Without --data (or a 'data: FOLDER' line here;
# relative paths are against this file's folder, or the working folder for the packaged copy)
# the synthetic cohort below is generated into <out>/cohort first.
cohort:                  # torchskin.faces.synthetic_cohort options
  subjects: 48           # Table 5.1's cohort
  age_effect: 0.02       # planted: slope rises by this per decade (0: a null cohort)
  size: 112              # image height in pixels
  seed: 0
curves:                  # torchskin.faces.extract_curves options
  bin_width_deg: 2.0
  max_angle_deg: 70.0    # the thesis drops θ > 70°
  align: auto            # align frames onto C (torchskin.align) when normals come from the gradient frames; true/false
models: [absorptive-exponential, absorptive-gaussian, rh-exponential, rh-gaussian, oren-nayar, jensen, lambertian]
fit:
  method: grid+gradient
  fixed: null            # null: each model's held study values (study_policy: n = 1.37); the thesis fits s, β, a and k_model only
  tie_slopes: true       # s = s'
  bounds: {}             # {model: {parameter: [lo, hi]}} over the study's ranges (conventions: Faces and age)
statistics:
  categories: [all, gender, section, skin_type, cosmetics]
classification:
  parameters: [slope, beta, absorption]   # honest protocol's features (slope = each model's roughness)
  regions: null          # null: all four
  channels: null         # null: R, G, B
  folds: 5
  permutations: 99       # per age-group pair, subject-level label shuffles
  stop_after: 10         # sequential p-value: stop once 10 null scores reach the observed one
  repeats: 10            # the thesis protocol's seeded 90/10 splits
  test_size: 0.1
  seed: 0
recovery:                # on a synthetic cohort: the fit checked against its truth.csv
  model: null            # the planted model (null: the one truth.csv names)
  parameters: [slope, beta, absorption]
figures:
  subject: 0             # index or id of the subject in the per-subject figures
