"""The learners that train a P3 actor, their presets, and their options as command-line flags.

=========  ==========================================  =========================================
learner    config (every option, its default)          agent
=========  ==========================================  =========================================
``ddpg``   :class:`~uav_twin.policies.ddpg.DDPGConfig`  the paper's DDPG (``policies/ddpg``)
``mbpi``   :class:`~uav_twin.policies.mbpi.MBPIConfig`  model-based policy iteration with a DDPG
                                                        actor (``policies/mbpi``, docs/mbpi.md)
=========  ==========================================  =========================================

A preset is a named config: ``table-ii`` (= ``DDPGConfig()``, Table II of the paper) and
``model-pi`` (= ``MBPIConfig()``).  ``uav-twin train`` and ``bench/bench_p3.py`` take ``--preset``
and one flag per option (:func:`add_config_flags`); flags given override the preset's values
(:func:`config_from_flags`).  This module imports no torch: the CLI builds its flags from it.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from uav_twin.policies.common.config import ConfigError, choices
from uav_twin.policies.ddpg.config import TABLE_II, DDPGConfig
from uav_twin.policies.mbpi.config import MODEL_PI, MBPIConfig

if TYPE_CHECKING:
    from uav_twin.policies.ddpg.agent import ClippedDDPG

LEARNERS: dict[str, type[DDPGConfig]] = {"ddpg": DDPGConfig, "mbpi": MBPIConfig}
PRESETS: dict[str, DDPGConfig] = {"table-ii": TABLE_II, "model-pi": MODEL_PI}


def config_from_dict(learner: str, data: Mapping[str, Any]) -> DDPGConfig:
    """The validated config of ``learner`` from its JSON form (``ConfigError`` names a bad field)."""
    if learner not in LEARNERS:
        raise ConfigError("learner", f"expected one of {', '.join(LEARNERS)}, got {learner!r}")
    return LEARNERS[learner].from_dict(data)


def agent_class(config: DDPGConfig) -> type[ClippedDDPG]:
    """The SB3 agent class that trains with ``config``."""
    if isinstance(config, MBPIConfig):
        from uav_twin.policies.mbpi.agent import ModelBasedPI

        return ModelBasedPI
    from uav_twin.policies.ddpg.agent import ClippedDDPG

    return ClippedDDPG


def _all_fields() -> list[dataclasses.Field]:
    """Every option of every learner, each once, in declaration order."""
    seen: dict[str, dataclasses.Field] = {}
    for cls in LEARNERS.values():
        for f in dataclasses.fields(cls):
            seen.setdefault(f.name, f)
    return list(seen.values())


def _int_list(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected integers separated by commas, got {text!r}") from None


def flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _preset_values(name: str) -> str:
    vals = []
    for preset, cfg in PRESETS.items():
        v = getattr(cfg, name, None)
        v = ",".join(map(str, v)) if isinstance(v, tuple) else v
        vals.append(f"{preset}: {v}" if v is not None else f"not in {preset}")
    return "; ".join(vals)


def add_config_flags(parser: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """One flag per learner option (``--sil-weight`` for ``sil_weight``), all unset by default."""
    hints: dict[str, Any] = {}
    for cls in LEARNERS.values():
        hints.update(typing.get_type_hints(cls))
    for f in _all_fields():
        hint = hints[f.name]
        kw: dict[str, Any] = {"dest": f.name, "default": None}
        kw["help"] = f"{f.metadata['doc']} ({_preset_values(f.name)})".replace("%", "%%")
        if hint is bool:
            kw["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(hint) is tuple:
            kw.update(type=_int_list, metavar="W,W")
        else:
            kw["type"] = hint
            if choices(f):
                kw["choices"] = choices(f)
        parser.add_argument(flag(f.name), **kw)


def config_from_flags(preset: str, args: argparse.Namespace) -> DDPGConfig:
    """``preset``'s config with the option flags given in ``args``; a ``ConfigError`` names the flag."""
    base = PRESETS[preset]
    own = {f.name for f in dataclasses.fields(base)}
    given = {f.name: getattr(args, f.name) for f in _all_fields() if getattr(args, f.name, None) is not None}
    for name in given:
        if name not in own:
            other = [p for p, c in PRESETS.items() if hasattr(c, name)]
            raise ConfigError(
                flag(name),
                f"not an option of the {base.NAME} learner (--preset {preset}); use --preset {other[0]}",
            )
    try:
        return base.replace(**given)
    except ConfigError as err:
        raise err.renamed(flag(err.field)) from None
