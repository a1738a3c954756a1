"""Typed, frozen configuration for every part of csd: the dataclasses (:mod:`csd.config.schema`, and
``csd play``'s in :mod:`csd.config.play`), their dictionaries and files (:mod:`csd.config.serial`) and the
command line generated from them (:mod:`csd.config.flags`), all importable from here.

A config file's errors name the file; every other error names the offending field.
"""

from csd.config.flags import (add_arguments, command_line, flag, flag_text, from_args, given_fields,
                              report_cpu_defaults)
from csd.config.play import PlayConfig
from csd.config.robot import robot_values, with_robot_defaults
from csd.config.schema import (METHODS, ControlConfig, EnvConfig, ObjectiveConfig, PPOConfig, SceneConfig, SkillConfig,
                               TrainConfig)
from csd.config.serial import LEGACY, RETIRED, differences, from_dict, load, preset, stated_fields, to_dict

__all__ = [
    "LEGACY", "METHODS", "RETIRED", "ControlConfig", "EnvConfig", "ObjectiveConfig", "PPOConfig", "PlayConfig",
    "SceneConfig", "SkillConfig", "TrainConfig", "add_arguments", "command_line", "differences", "flag", "flag_text",
    "from_args", "from_dict", "given_fields", "load", "preset", "report_cpu_defaults", "robot_values", "stated_fields",
    "to_dict", "with_robot_defaults",
]
