"""Body model: subject measurements -> URDF -> pytorch-kinematics chain -> batched FK and edges."""

from torchmocap.body.edge_grid import EdgeGrid, GridPoints
from torchmocap.body.edges import EdgeSamples, SilhouetteEdges
from torchmocap.body.model import BLOB_JOINTS, JOINT_NAMES, BodyModel, BodyPose
from torchmocap.body.skeleton import FULL_BODY_25, SKELETONS, UPPER_BODY_17, SkeletonSpec
from torchmocap.body.subject import SubjectError, SubjectMeasurements, load_subject, save_subject

__all__ = ["BLOB_JOINTS", "JOINT_NAMES", "BodyModel", "BodyPose", "EdgeGrid", "EdgeSamples", "GridPoints",
           "SilhouetteEdges",
           "FULL_BODY_25", "UPPER_BODY_17", "SKELETONS", "SkeletonSpec", "SubjectError",
           "SubjectMeasurements", "load_subject", "save_subject"]
