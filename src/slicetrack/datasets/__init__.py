"""Point-cloud readers and writers, sequence folders, MOT text files and the demo data.

>>> from slicetrack.datasets import read_cloud
>>> cloud = read_cloud("pump_room.e57")
>>> cloud.xyz.shape, cloud.origin
"""

from slicetrack.datasets.clouds import open_cloud, read_cloud, write_cloud
from slicetrack.datasets.cylinders_file import (CylinderFileError, read_cylinders, read_cylinders_csv,
                                                read_cylinders_json, read_truth_cylinders, write_cylinders_csv,
                                                write_cylinders_json)
from slicetrack.datasets.mot import MotTable, read_mot, write_mot
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.sequence import SeqInfo, SequenceFolder

__all__ = ["PointCloud", "open_cloud", "read_cloud", "write_cloud", "MotTable", "read_mot", "write_mot",
           "SeqInfo", "SequenceFolder", "CylinderFileError", "read_cylinders", "read_cylinders_json",
           "write_cylinders_json", "read_cylinders_csv", "write_cylinders_csv", "read_truth_cylinders"]
