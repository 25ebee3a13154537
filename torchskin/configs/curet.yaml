# The thesis's chapter 3 comparison on CUReT: `torchskin config curet --out curet.yaml`, then
# `torchskin compare-curet --config curet.yaml` (or experiments/curet_comparison.py).
# Relative paths are taken against this file's folder (the working folder for the packaged copy).
# data: /path/to/curet           # a CUReT folder (table.txt + abrdf.dat or r/g/bbrdf.dat);
#                                 # without it (and without --data): $TORCHSKIN_DATA/curet
out: out/curet_comparison
normalization: max                # thesis ch. 3: data and prediction over their own maxima
tie_slopes: true                  # s = s' in every fit, as the thesis did
models: [absorptive-exponential, absorptive-gaussian, rh-exponential, rh-gaussian, jensen, oren-nayar, lambertian]
table_samples: [1, 3, 7, 18, 19, 21, 25, 48, 51, 52, 53, 55, 61]   # the 13 samples of Tables 3.2-3.4
extra_samples: [39, 5]            # human skin and leather, not fitted by the thesis
figure_samples: [53, 61]          # Figures 3.12 and 3.13
sphere_samples: [48, 25]          # Figure 3.14
