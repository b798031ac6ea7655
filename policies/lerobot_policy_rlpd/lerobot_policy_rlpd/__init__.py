"""LeRobot policy plugin `rlpd`: RLPD (Ball et al. 2023) as used by REBOOT."""

from .configuration_rlpd import RLPDConfig
from .modeling_rlpd import RLPDPolicy
from .processor_rlpd import make_rlpd_pre_post_processors

__all__ = ["RLPDConfig", "RLPDPolicy", "make_rlpd_pre_post_processors"]
