"""Update rules: how a rollout batch becomes optimiser steps, one small class per rule on the
shared actor-critic machinery of :mod:`netmarl.learners.base`.

The run config chooses one with ``learner`` (``a2c``, the paper's, or ``ppo``); the rule's own
settings are its ``update:`` section, the settings every rule shares the ``a2c:`` section.

Example:
    >>> from netmarl.learners import update_rule_class, update_rule_names
    >>> update_rule_names()
    ['a2c', 'ppo']
    >>> update_rule_class("ppo").Options().epochs
    4
"""

from __future__ import annotations

from netmarl.learners.a2c import A2C
from netmarl.learners.base import A2CConfig, NoOptions, NumericalError, UpdateRule
from netmarl.learners.batch import Batch, RolloutBuffer
from netmarl.learners.ppo import PPO, PPOOptions

__all__ = ["UPDATE_RULES", "update_rule_names", "update_rule_class", "UpdateRule", "A2C", "PPO",
           "A2CConfig", "PPOOptions", "NoOptions", "NumericalError", "Batch", "RolloutBuffer"]

#: learner key -> its update rule
UPDATE_RULES: dict[str, type[UpdateRule]] = {"a2c": A2C, "ppo": PPO}


def update_rule_names() -> list[str]:
    return list(UPDATE_RULES)


def update_rule_class(name: str) -> type[UpdateRule]:
    """The update rule registered as ``name``; an unknown name lists the valid ones."""
    if name not in UPDATE_RULES:
        raise ValueError(f"unknown learner {name!r}; valid: {', '.join(UPDATE_RULES)}")
    return UPDATE_RULES[name]
