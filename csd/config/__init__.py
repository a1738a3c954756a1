"""Typed, frozen configuration for every part of csd: the dataclasses (:mod:`csd.config.schema`, and
``csd play``'s in :mod:`csd.config.play`), their dictionaries and files (:mod:`csd.config.serial`), the
command line generated from them (:mod:`csd.config.flags`) and the one step that resolves a run's device and
presets (:mod:`csd.config.resolve`), all importable from here.

A config file's errors name the file; every other error names the offending field.
"""

from csd.config.flags import (add_arguments, command_line, flag, flag_text, from_args, given_fields,
                              report_cpu_defaults)
from csd.config.play import PlayConfig
from csd.config.resolve import (COMMAND_LINE, QUICK_CPU, Resolved, describe, overrides_of, resolve, resolve_device,
                                variant_preset)
from csd.config.robot import robot_values, with_robot_defaults
from csd.config.schema import (METHODS, ControlConfig, EnvConfig, ObjectiveConfig, PPOConfig, SceneConfig, SkillConfig,
                               TrainConfig)
from csd.config.serial import LEGACY, RETIRED, differences, from_dict, load, preset, stated_fields, to_dict

__all__ = [
    "COMMAND_LINE", "LEGACY", "METHODS", "QUICK_CPU", "RETIRED", "ControlConfig", "EnvConfig", "ObjectiveConfig",
    "PPOConfig", "PlayConfig", "Resolved", "SceneConfig", "SkillConfig", "TrainConfig", "add_arguments", "command_line",
    "describe", "differences", "flag", "flag_text", "from_args", "from_dict", "given_fields", "load", "overrides_of",
    "preset", "report_cpu_defaults", "resolve", "resolve_device", "robot_values", "stated_fields", "to_dict",
    "variant_preset", "with_robot_defaults",
]
