"""The thesis's chapter 5 results (Tables 5.2–5.15), transcribed for side-by-side reports.

Correlations are ``{(model, parameter): (R, G, B)}``; the thesis prints r only (its shading of
p < 0.05 cells is lost in the text), so the report derives p from r and the sample count
:data:`SAMPLES` with :func:`torchskin.studies.age.statistics.p_from_r`.
"""
from __future__ import annotations

from ...protocol import TABLE_5_1_AGES

__all__ = ["TABLE_5_1_AGES", "SAMPLES", "TABLE_5_2_TO_5_4", "TABLE_5_5_TO_5_8", "CATEGORY_OF", "TABLE_5_9_TO_5_15"]

# samples (subject × region curves) behind each table: Table 5.1's 23 men and 25 women, 4 regions
SAMPLES = {"all": 192, "M": 92, "F": 100, "forehead": 48, "cheeks": 96}

TABLE_5_2_TO_5_4 = {   # all samples
    ("absorptive-exponential", "slope"): (0.2146, 0.2309, 0.1555),
    ("absorptive-exponential", "beta"): (0.0044, -0.0785, -0.0724),
    ("absorptive-exponential", "absorption"): (0.1924, 0.2781, 0.1758),
    ("absorptive-gaussian", "slope"): (0.2405, 0.2434, 0.1662),
    ("absorptive-gaussian", "beta"): (0.2637, 0.3083, 0.2231),
    ("absorptive-gaussian", "absorption"): (0.0651, -0.0494, 0.0379),
    ("rh-exponential", "slope"): (0.3948, 0.3518, 0.3010),
    ("rh-exponential", "beta"): (0.2575, 0.2365, 0.2695),
    ("rh-gaussian", "slope"): (0.3156, 0.3104, 0.2489),
    ("rh-gaussian", "beta"): (0.1405, 0.1558, 0.1201),
    ("oren-nayar", "roughness"): (0.2578, 0.2977, 0.1936),
    ("jensen", "sigma_s"): (0.1718, 0.1633, 0.1320),
    ("jensen", "sigma_a"): (-0.1718, -0.1634, -0.1320),
}

# roughness only, by category: {value: {model: (R, G, B)}}
TABLE_5_5_TO_5_8 = {
    "M": {"absorptive-exponential": (0.2204, 0.2345, 0.1756), "absorptive-gaussian": (-0.0096, 0.05847, -0.0585),
          "rh-exponential": (0.3516, 0.2852, 0.2374), "rh-gaussian": (0.1944, 0.2016, 0.1476),
          "oren-nayar": (0.1730, 0.2426, 0.1107), "jensen": (0.0217, 0.0155, 0.0023)},
    "F": {"absorptive-exponential": (0.1087, 0.1492, 0.0730), "absorptive-gaussian": (0.3767, 0.32354, 0.2743),
          "rh-exponential": (0.3347, 0.3188, 0.2731), "rh-gaussian": (0.3682, 0.3481, 0.2832),
          "oren-nayar": (0.3124, 0.3013, 0.2702), "jensen": (0.3779, 0.3514, 0.3167)},
    "forehead": {"absorptive-exponential": (0.3178, 0.4057, 0.3649), "absorptive-gaussian": (0.3967, 0.5033, 0.4154),
                 "rh-exponential": (0.5502, 0.5651, 0.5658), "rh-gaussian": (0.4698, 0.5430, 0.5379),
                 "oren-nayar": (0.3688, 0.4847, 0.3702), "jensen": (0.1700, 0.2276, 0.1431)},
    "cheeks": {"absorptive-exponential": (0.2554, 0.2291, 0.0631), "absorptive-gaussian": (0.2627, 0.2239, 0.1195),
               "rh-exponential": (0.4313, 0.3650, 0.2887), "rh-gaussian": (0.3510, 0.3304, 0.2335),
               "oren-nayar": (0.3256, 0.3528, 0.2287), "jensen": (0.2385, 0.2016, 0.1732)},
}
CATEGORY_OF = {"M": "gender", "F": "gender", "forehead": "section", "cheeks": "section"}

# SVM accuracy (%), 10 % hold-out, averaged over the six age-group pairs: {(model, parameter): (R, G, B)}
TABLE_5_9_TO_5_15 = {
    ("absorptive-exponential", "slope"): (70.13, 69.24, 69.24),
    ("absorptive-gaussian", "slope"): (69.67, 69.67, 68.48),
    ("rh-exponential", "slope"): (66.9, 67.24, 69.08),
    ("rh-gaussian", "slope"): (67.59, 68.63, 68.48),
    ("oren-nayar", "roughness"): (68.04, 68.63, 65.81),
    ("jensen", "sigma_s"): (67.89, 67.29, 66.25),
    ("absorptive-exponential", "beta"): (69.74, 71.33, 69.24),
    ("absorptive-gaussian", "beta"): (67.20, 67.94, 67.16),
    ("rh-exponential", "beta"): (67.16, 67.16, 69.84),
    ("rh-gaussian", "beta"): (67.16, 69.24, 68.65),
    ("absorptive-exponential", "absorption"): (69.24, 69.24, 69.24),
    ("absorptive-gaussian", "absorption"): (69.24, 67.71, 67.16),
    ("jensen", "sigma_a"): (67.89, 67.29, 66.25),
}
