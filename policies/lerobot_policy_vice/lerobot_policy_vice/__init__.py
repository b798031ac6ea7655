"""LeRobot policy plugin `vice`: the REBOOT goal-image classifier whose log-probability is the reward."""

from .configuration_vice import ViceConfig
from .modeling_vice import LABEL_KEY, VicePolicy
from .processor_vice import make_vice_pre_post_processors

__all__ = ["LABEL_KEY", "ViceConfig", "VicePolicy", "make_vice_pre_post_processors"]
