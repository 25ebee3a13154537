"""The face-capture dataset (thesis §5.1): its format (:mod:`.dataset_format`), reading with
validation (:mod:`.dataset_read`) and writing atomically (:mod:`.dataset_write`), under one name."""
from ..errors import DatasetError
from .dataset_format import (EXTENSIONS, FILE_NAMES, FLASH, MAPS, MAX_AGE, MAX_LABEL, META_KEYS, REQUIRED_COLUMNS,
                             parse_row, read_utf8)
from .dataset_read import FaceDataset, SubjectFrames, load_dataset
from .dataset_write import DatasetWriter, write_dataset

__all__ = ["DatasetError", "DatasetWriter", "FaceDataset", "SubjectFrames", "load_dataset", "write_dataset",
           "parse_row", "read_utf8", "EXTENSIONS", "FILE_NAMES", "FLASH", "MAPS", "MAX_AGE", "MAX_LABEL", "META_KEYS",
           "REQUIRED_COLUMNS"]
