"""The tracker: one step over composed parts, for one sequence (``Tracker``) and batched
(``BatchTracker``, ``q[S, N, D]``), and its configuration."""

from torchmocap.tracking.batch import BatchTracker, batch_key
from torchmocap.tracking.blob_search import BlobSearch, merge_blobs
from torchmocap.tracking.compute import resolve_device
from torchmocap.tracking.config import (BlobSearchConfig, ComputeConfig, TrackConfig, TrackerConfig, load_config,
                                        save_config)
from torchmocap.tracking.edge_levels import EdgeLevels
from torchmocap.tracking.evidence import CamerasSwapped, ShirtNotFound
from torchmocap.tracking.hand_proposal import HandProposal
from torchmocap.tracking.initialiser import Initialiser
from torchmocap.tracking.likelihood import LikelihoodFactory
from torchmocap.tracking.state import STATES, TrackState
from torchmocap.tracking.tracker import STAGES, FrameResult, Tracker

__all__ = ["BatchTracker", "BlobSearch", "BlobSearchConfig", "CamerasSwapped", "ComputeConfig", "EdgeLevels", "FrameResult",
           "HandProposal", "Initialiser", "LikelihoodFactory", "STAGES", "STATES", "ShirtNotFound", "TrackConfig", "TrackState", "Tracker", "TrackerConfig",
           "batch_key", "load_config", "merge_blobs", "resolve_device", "save_config"]
