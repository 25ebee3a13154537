"""The study protocol is defined once (torchskin.protocol) and every part of the study reads it."""
import inspect
import subprocess
import sys
from dataclasses import fields

import numpy as np

from torchskin import protocol
from torchskin.align import FLASH as ALIGN_FLASH
from torchskin.capture.stage import FLASH
from torchskin.faces import AGE_GROUPS, CohortOptions, FaceCurveOptions, age_group, extract_curves, synthetic_cohort
from torchskin.faces.dataset_format import FLASH as DATASET_FLASH, MAX_LABEL
from torchskin.faces.face_shape import REGION_NAMES
from torchskin.models import THESIS_MODELS, study_policy
from torchskin.studies.age import STUDY_MODELS, check_config, classification, fit_cohort
from torchskin.studies.age.fits import CohortFitOptions
from torchskin.studies.age.schema import SECTIONS
from torchskin.studies.thesis import age_tables


def test_the_age_groups_and_their_pairs_come_from_the_protocol():
    assert AGE_GROUPS is protocol.AGE_GROUPS
    assert protocol.AGE_GROUP_PAIRS == ((20, 30), (20, 40), (20, 50), (30, 40), (30, 50), (40, 50))
    assert classification.thesis_protocol.__defaults__[0] is protocol.AGE_GROUP_PAIRS
    assert check_config()["classification"]["pairs"] == [list(p) for p in protocol.AGE_GROUP_PAIRS]
    # every group's youngest age is in that group, the age before it in the one below
    for (lo, _), group, below in zip(protocol.AGE_RANGES[1:], AGE_GROUPS[1:], AGE_GROUPS):
        assert age_group([lo - 0.5, lo]).tolist() == [below, group]


def test_table_5_1_and_the_frame_names_are_defined_once():
    assert age_tables.TABLE_5_1_AGES is protocol.TABLE_5_1_AGES
    assert sum(map(sum, protocol.TABLE_5_1_AGES.values())) == sum(map(sum, protocol.TABLE_5_1_SKIN.values())) == 48
    assert ALIGN_FLASH is FLASH and DATASET_FLASH is FLASH
    assert MAX_LABEL == len(REGION_NAMES) == 4


def test_one_model_list_in_the_order_of_the_thesis_chapter_5_tables():
    assert STUDY_MODELS is THESIS_MODELS and protocol.STUDY_MODELS is THESIS_MODELS
    assert fit_cohort.__defaults__[0] is THESIS_MODELS
    assert check_config()["models"] == list(THESIS_MODELS)
    for table in age_tables.TABLE_5_5_TO_5_8.values():
        assert list(table) == [m for m in THESIS_MODELS if study_policy(m).roughness]


def test_the_study_defaults_are_the_protocols():
    cfg = check_config()
    assert cfg["curves"].bin_width_deg == protocol.BIN_WIDTH_DEG
    assert cfg["curves"].max_angle_deg == protocol.MAX_ANGLE_DEG
    assert protocol.BINS * protocol.BIN_WIDTH_DEG == protocol.MAX_ANGLE_DEG
    assert tuple(cfg["classification"]["parameters"]) == protocol.DEFAULT_FEATURES
    assert tuple(cfg["recovery"]["parameters"]) == protocol.DEFAULT_FEATURES
    np.testing.assert_allclose(np.degrees(protocol.bin_centers().numpy()), np.arange(1.0, 70.0, 2.0), atol=1e-12)


def test_importing_the_study_builds_no_model_and_reads_no_config():
    code = ("import torchskin.config as c, torchskin.models.registry as r\n"
            "calls = []\n"
            "build, load = r.build_model, c.load_packaged_config\n"
            "r.build_model = lambda *a, **k: calls.append('build_model') or build(*a, **k)\n"
            "c.load_packaged_config = lambda *a, **k: calls.append('config') or load(*a, **k)\n"
            "import torchskin.studies.age, torchskin.training, torchskin.sweep, torchskin.cli\n"
            "print(calls)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300)
    assert out.stdout.strip() == "[]"


def test_the_config_sections_are_the_options_of_the_functions_they_configure():
    cfg = check_config({"cohort": {"size": 64, "seed": 3}, "curves": {"bin_angle": "center"},
                        "fit": {"method": "gradient", "fixed": {"n": 1.4}}})
    assert cfg["cohort"] == CohortOptions(size=64, seed=3)
    assert cfg["curves"] == FaceCurveOptions(bin_angle="center")
    assert cfg["fit"] == CohortFitOptions(method="gradient", fixed={"n": 1.4})
    # every setting of the functions' options is a key of the section, with the same default
    for section, options in (("cohort", CohortOptions), ("curves", FaceCurveOptions), ("fit", CohortFitOptions)):
        assert fields(SECTIONS[section]) == fields(options)
    for function, limit in ((synthetic_cohort, 60), (extract_curves, 60), (fit_cohort, 60)):
        source = inspect.getsource(function)
        assert len(inspect.signature(function).parameters) <= 10, function.__name__
        assert len(source.splitlines()) <= limit + 2, function.__name__
