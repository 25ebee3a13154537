"""Lightning training: face curves as a DataModule, joint physics + age models, the run helper."""
from .data import FaceCurvesDataModule, SubjectCurves
from .heads import HEADS, OrdinalHead, build_head
from .module import JointAgeModule
from .population import PopulationHead
from .splits import age_group_index, stratified_split

__all__ = ["FaceCurvesDataModule", "SubjectCurves", "JointAgeModule", "HEADS", "OrdinalHead",
           "PopulationHead", "build_head", "age_group_index", "stratified_split"]
