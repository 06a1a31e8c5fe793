"""Body model: subject measurements -> URDF -> pytorch-kinematics chain -> batched FK and edges."""

from .edge_grid import EdgeGrid, GridPoints
from .edges import EdgeSamples, SilhouetteEdges
from .model import BLOB_JOINTS, JOINT_NAMES, BodyModel, BodyPose
from .skeleton import FULL_BODY_25, SKELETONS, UPPER_BODY_17, SkeletonSpec
from .subject import SubjectError, SubjectMeasurements, load_subject, save_subject

__all__ = ["BLOB_JOINTS", "JOINT_NAMES", "BodyModel", "BodyPose", "EdgeGrid", "EdgeSamples", "GridPoints",
           "SilhouetteEdges",
           "FULL_BODY_25", "UPPER_BODY_17", "SKELETONS", "SkeletonSpec", "SubjectError",
           "SubjectMeasurements", "load_subject", "save_subject"]
