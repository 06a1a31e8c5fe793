"""The configuration, for users: ``load_config``, ``TrackConfig`` and friends.

The classes live with their stages (``torchmocap.tracking.config`` nests them); this module is
the short import path.
"""

from torchmocap.tracking.config import (ConfigError, TrackConfig, TrackerConfig, config_from_dict, config_to_dict,
                                        load_config, replace_path, save_config)
from torchmocap.body.config import BodyConfig

__all__ = ["ConfigError", "BodyConfig", "TrackConfig", "TrackerConfig", "load_config", "save_config",
           "config_from_dict", "config_to_dict", "replace_path"]
