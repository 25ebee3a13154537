"""The face study's data side (thesis ch. 5, conventions: Faces and age): the capture dataset format, a synthetic
cohort with a known answer, face regions, per-region radiance curves and the age groups."""
from .age_groups import AGE_GROUPS, AGE_RANGES, age_group
from .cohort_options import CohortOptions
from .curve_options import FaceCurveOptions
from .curves import FaceCurves, Skip, align_subject, extract_curves, subject_normals
from .dataset import DatasetError, DatasetWriter, FaceDataset, SubjectFrames, load_dataset, write_dataset
from .face_detector import FaceDetection, detect_faces, landmark_detector_available, resolve_detector
from .face_shape import REGION_BOXES, REGION_LABELS, REGION_NAMES, FaceGeometry, FaceShape, render_face
from .regions import (FaceNotFoundError, FaceRegions, automatic_regions, detect_face, detect_face_box, face_regions,
                      region_iou)
from .synthetic import check_render_memory, synthetic_cohort, table_5_1_cohort

__all__ = ["load_dataset", "write_dataset", "DatasetWriter", "FaceDataset", "SubjectFrames", "DatasetError",
           "synthetic_cohort", "CohortOptions", "FaceCurveOptions", "check_render_memory", "table_5_1_cohort", "extract_curves", "FaceCurves", "Skip", "subject_normals",
           "align_subject", "face_regions", "automatic_regions", "detect_face_box", "region_iou", "FaceRegions",
           "FaceNotFoundError", "FaceShape", "FaceGeometry", "render_face", "REGION_NAMES", "REGION_LABELS",
           "REGION_BOXES", "AGE_GROUPS", "AGE_RANGES", "age_group",
           "detect_face", "detect_faces", "FaceDetection", "landmark_detector_available", "resolve_detector"]
