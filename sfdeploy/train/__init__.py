"""Training: PPO with the SimpleFlight recipe on the batched simulator (``sfdeploy train``)."""

from .config import TrainConfig, load_config
from .env import TrainEnv
from .ppo import PPO
from .runner import Trainer

__all__ = ["PPO", "TrainConfig", "TrainEnv", "Trainer", "load_config"]
