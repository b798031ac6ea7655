"""LeRobot policy plugin `resetbc`: a small CNN + MLP behaviour-cloning policy for the pick-up reset."""

from .configuration_resetbc import ResetBCConfig
from .modeling_resetbc import ResetBCPolicy
from .processor_resetbc import make_resetbc_pre_post_processors

__all__ = ["ResetBCConfig", "ResetBCPolicy", "make_resetbc_pre_post_processors"]
