"""Skin blobs: maps -> 3-D head and hands (paper §4), and where the shirt is.

``BlobDetector(config, rig)(maps.skin) -> BlobObservation`` finds, matches and triangulates
(``detection``) and labels (``labelling``) the head and hand blobs; ``local_blobs`` searches
each near a prediction; ``SkinBackground`` learns skin-coloured background; ``find_shirt`` /
``attached_to_shirt`` relate blobs to the shirt region; ``split_bare_arms`` cuts a bare arm's
skin region down to its hand.
"""

from torchmocap.blobs.arm_ends import split_bare_arms
from torchmocap.blobs.background import SkinBackground
from torchmocap.blobs.config import BlobConfig
from torchmocap.blobs.detection import (BlobDetector, Blobs, MatchedBlobs, detect_blobs, find_blobs, match_blobs,
                                        matched_blobs)
from torchmocap.blobs.labelling import assign_nearest, label_blobs
from torchmocap.blobs.local_search import local_blobs
from torchmocap.blobs.observation import BLOB_NAMES, BlobObservation
from torchmocap.blobs.shirt import ShirtAnchor, attached_to_shirt, find_shirt

__all__ = ["BLOB_NAMES", "BlobConfig", "BlobDetector", "BlobObservation", "Blobs", "MatchedBlobs", "ShirtAnchor",
           "SkinBackground", "assign_nearest", "attached_to_shirt", "detect_blobs", "find_blobs", "find_shirt",
           "label_blobs", "local_blobs", "match_blobs", "matched_blobs", "split_bare_arms"]
