"""Cloud -> slice sequence (paper section 4) and the pixel <-> world mapping.

>>> from slicetrack.slicing import SliceParams, slice_cloud
>>> result = slice_cloud(cloud, params=SliceParams(axis="x", pixel=0.02))
>>> result.render(12)            # (height, width) uint8 image of frame 12
"""

from slicetrack.slicing.mapping import SliceMapping
from slicetrack.slicing.params import RenderSpec, SliceParams, axis_basis, parse_axis
from slicetrack.slicing.slicer import SliceResult, slice_chunks, slice_cloud

__all__ = ["SliceMapping", "SliceParams", "RenderSpec", "SliceResult", "axis_basis", "parse_axis",
           "slice_chunks", "slice_cloud"]
