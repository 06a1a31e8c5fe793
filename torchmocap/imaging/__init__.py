"""Image processing line and skin blobs (paper §4).

``ImageLine(config)(images) -> ImageMaps`` turns a stereo pair ``[C, 3, H, W]`` into the spread
gradient map of the shirt silhouette and the shirt and skin masks;
``BlobDetector(config, rig)(maps.skin) -> BlobObservation`` finds, matches, triangulates and
labels the head and hand blobs. See the modules for definitions.
"""

from .blobs import (BLOB_NAMES, BlobDetector, BlobObservation, Blobs, MatchedBlobs, assign_nearest, detect_blobs,
                    find_blobs, label_blobs, match_blobs, matched_blobs)
from .config import BlobConfig, ImagingConfig
from .hsi import in_interval, rgb_to_hsi
from .line import ImageLine, ImageMaps
from .local_blobs import local_blobs
from .shirt import ShirtAnchor, attached_to_shirt, find_shirt
from .skin_background import SkinBackground

__all__ = ["ShirtAnchor", "SkinBackground", "attached_to_shirt", "find_shirt", "local_blobs",
    "BLOB_NAMES", "BlobConfig", "BlobDetector", "BlobObservation", "Blobs", "ImageLine", "ImageMaps",
    "ImagingConfig", "MatchedBlobs", "assign_nearest", "detect_blobs", "find_blobs", "in_interval", "label_blobs",
    "match_blobs", "matched_blobs", "rgb_to_hsi",
]
