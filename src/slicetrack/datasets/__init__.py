"""Point-cloud readers and writers, sequence folders, MOT text files and the demo data.

>>> from slicetrack.datasets import read_cloud
>>> cloud = read_cloud("pump_room.e57")
>>> cloud.xyz.shape, cloud.origin
"""

from slicetrack.datasets.clouds import open_cloud, read_cloud, write_cloud
from slicetrack.datasets.mot import MotTable, read_mot, write_mot
from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.datasets.sequence import SeqInfo, SequenceFolder

__all__ = ["PointCloud", "open_cloud", "read_cloud", "write_cloud", "MotTable", "read_mot", "write_mot",
           "SeqInfo", "SequenceFolder"]
