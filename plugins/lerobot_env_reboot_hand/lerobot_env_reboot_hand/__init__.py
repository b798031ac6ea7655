"""LeRobot plugin entry: importing it registers the `reboot_hand` env type (the simulated tasks,
`lerobot-eval`)."""

from reboot_lerobot.sim.lerobot_env import RebootHandEnv  # noqa: F401  (import registers the config with draccus)
