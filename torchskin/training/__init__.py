"""Lightning training: face curves as a DataModule, joint physics + age models, the run helper."""
from .data import FaceCurvesDataModule, SubjectCurves
from .heads import HEADS, OrdinalHead, build_head
from .module import FACE_BOUNDS, JointAgeModule
from .splits import AGE_GROUPS, age_group_index, stratified_split

__all__ = ["FaceCurvesDataModule", "SubjectCurves", "JointAgeModule", "FACE_BOUNDS", "HEADS", "OrdinalHead",
           "build_head", "AGE_GROUPS", "age_group_index", "stratified_split"]
