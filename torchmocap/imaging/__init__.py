"""Image processing line (paper §4) and colour learning.

``ImageLine(config)(images) -> ImageMaps`` turns a stereo pair ``[C, 3, H, W]`` into the spread
gradient map of the shirt silhouette and the shirt and skin masks. See the modules for
definitions.
"""

from torchmocap.imaging.config import ImagingConfig
from torchmocap.imaging.hsi import in_interval, rgb_to_hsi
from torchmocap.imaging.line import ImageLine, ImageMaps

__all__ = ["ImageLine", "ImageMaps", "ImagingConfig", "in_interval", "rgb_to_hsi"]
