"""Data: the category registry, shape records, KeypointNet and point-cloud file readers/writers.

The procedural generators live in :mod:`useek.data.synthetic` (not imported here).
"""

from useek.data.categories import CATEGORIES, CLASS_ID_TO_NAME, Category, get_category, procedural_categories
from useek.data.cloud_io import CLOUD_EXTENSIONS, read_cloud, write_cloud
from useek.data.errors import DataFormatError
from useek.data.keypointnet import (
    DROP_REASONS,
    SPLITS,
    KeypointDataset,
    annotation_path,
    cloud_path,
    load_annotations,
    load_category,
    read_split,
)
from useek.data.keypointnet_writer import write_keypointnet
from useek.data.pcd import PcdHeader, read_pcd, read_pcd_header, write_pcd
from useek.data.records import KeypointShape

__all__ = [
    "CATEGORIES",
    "CLASS_ID_TO_NAME",
    "CLOUD_EXTENSIONS",
    "DROP_REASONS",
    "SPLITS",
    "Category",
    "DataFormatError",
    "KeypointDataset",
    "KeypointShape",
    "PcdHeader",
    "annotation_path",
    "cloud_path",
    "get_category",
    "load_annotations",
    "load_category",
    "procedural_categories",
    "read_cloud",
    "read_pcd",
    "read_pcd_header",
    "read_split",
    "write_cloud",
    "write_keypointnet",
    "write_pcd",
]
