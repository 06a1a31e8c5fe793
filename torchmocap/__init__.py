"""torchmocap: markerless stereo 3D human motion capture with a batched particle filter.

A reimplementation of Azad, Ude, Asfour, Cheng and Dillmann, "Image-Based Markerless 3d Human
Motion Capture using Multiple Cues": all particles are one tensor ``q[N, D]``.

The public API::

    from torchmocap import Tracker, load_config, open_sequence

    seq = open_sequence("myseq")                        # calib.yaml, left/, right/ (docs/formats.md)
    tracker = Tracker(load_config(), seq.rig, seq.subject, fps=seq.fps)
    for result in tracker.run(seq.frames()):            # one FrameResult per stereo frame
        print(result.index, result.state, result.keypoints_mm[0])   # pelvis, mm, left camera frame

``track_sequence`` (``torchmocap.pipeline``) does the same from a folder to the output files.
"""

from torchmocap._version import __version__
from torchmocap.body import JOINT_NAMES, SubjectMeasurements, load_subject
from torchmocap.geometry import StereoRig, load_calib
from torchmocap.sources import Sequence, open_sequence
from torchmocap.tracking import (BatchTracker, FrameResult, TrackConfig, Tracker, TrackState, load_config,
                                 save_config)

__all__ = ["BatchTracker", "FrameResult", "JOINT_NAMES", "Sequence", "StereoRig", "SubjectMeasurements", "TrackConfig",
           "TrackState", "Tracker", "__version__", "load_calib", "load_config", "load_subject", "open_sequence",
           "save_config", "track_sequence"]


def __getattr__(name):
    # track_sequence writes files and draws overlays: imported on first use, so that importing the
    # library does not import the output and plotting layers (and the layering stays one-way)
    if name == "track_sequence":
        from torchmocap.pipeline import track_sequence

        return track_sequence
    raise AttributeError(f"module 'torchmocap' has no attribute {name!r}")
