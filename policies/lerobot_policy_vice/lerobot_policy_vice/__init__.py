"""LeRobot reward-model plugin `vice` (`RewardModelConfig` type `vice`): the REBOOT goal-image classifier
whose log-probability is the reward. The distribution keeps its `lerobot_policy_` name because LeRobot 0.6.1
discovers plugins by that prefix (it has no `lerobot_reward_` one)."""

from .configuration_vice import ViceConfig
from .modeling_vice import LABEL_KEY, ViceRewardModel
from .processor_vice import make_vice_pre_post_processors

__all__ = ["LABEL_KEY", "ViceConfig", "ViceRewardModel", "make_vice_pre_post_processors"]
