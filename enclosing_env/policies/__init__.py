"""Policies: objects with ``act(obs) -> actions`` (physical v, ω), vectorised over leading axes."""

from .base import Policy, actions_to_array, as_action_dict, obs_dict_to_array, policy_action_dict

__all__ = ["Policy", "actions_to_array", "as_action_dict", "obs_dict_to_array", "policy_action_dict"]
