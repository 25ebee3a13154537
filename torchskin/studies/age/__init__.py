"""The age study (thesis ch. 5): every model fitted to a cohort's face-region curves,
parameter–age correlations, age classification by the thesis's protocol and an honest one, and
the report."""
from ...protocol import AGE_GROUP_PAIRS, STUDY_MODELS
from .classification import FeatureSet, age_regression, feature_set, honest_classification, thesis_protocol
from .fits import CohortFitOptions, CohortFits, fit_cohort, study_settings
from .identifiability import identifiability
from .recovery import read_truth, recovery
from .pipeline import analyze
from .report import write_outputs
from .results import Classification, ClassificationRow, Correlations, CorrelationRow, HonestFeatures
from .schema import check_config
from .statistics import CATEGORIES, correlations, p_from_r
from .study import Study
from .workflow import age_study

__all__ = ["fit_cohort", "CohortFitOptions", "CohortFits", "STUDY_MODELS", "study_settings", "recovery", "read_truth",
           "correlations", "p_from_r", "CATEGORIES", "feature_set", "FeatureSet",
           "thesis_protocol", "honest_classification", "age_regression", "AGE_GROUP_PAIRS",
           "check_config", "identifiability", "analyze", "Study", "write_outputs", "age_study", "Correlations",
           "CorrelationRow", "Classification", "ClassificationRow", "HonestFeatures"]
