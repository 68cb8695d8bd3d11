"""A trained P3 actor on disk: ``actor.pt`` and ``meta.json`` (format ``uav-twin.ddpg/2``).

``actor.pt`` is the actor's torch state dict (Linear/ReLU stack, tanh output, as SB3's
``actor.mu``).  ``meta.json`` holds :class:`ModelMeta`: fleet size, horizon, the learner's name
and its whole config (validated on load), the seed, the scenario it was trained for and the
training figures.  Folders written in the earlier format (``uav-twin.ddpg/1``: the options as
``table_ii`` plus a few top-level keys) are converted on load.  A generalist (trained over a
family of scenarios, :mod:`policies.family`) records its family instead of a scenario; its
``n_uavs`` is the actor's slot count, the family's largest fleet.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uav_twin.policies.actor.learners import config_from_dict
from uav_twin.policies.common.config import ConfigError, flatten
from uav_twin.policies.ddpg.config import DDPGConfig
from uav_twin.policies.mbpi.config import MBPIConfig
from uav_twin.twin.model.errors import UavTwinError
from uav_twin.twin.model.scenario import Scenario

MODEL_FORMAT = "uav-twin.ddpg/2"
V1_FORMAT = "uav-twin.ddpg/1"
# What a uav-twin.ddpg/1 folder meant by an option it does not list: the option was off.
V1_OFF: dict[str, Any] = {
    "preact_l2": 0.0, "preact_margin": 0.0, "store_applied": True, "store_action": None,
    "target_discrete": False, "critic_target": "td", "repair_pull": 0.0, "refresh_every": 2000,
    "actor_share": 1.0, "explore_eps": 0.0, "sil_weight": 0.0, "explore_return": 0.0,
}  # fmt: skip
NOT_PLANNING = ("reward",)  # scenario sections that shape training only, not the day planned


@dataclass(frozen=True)
class ModelMeta:
    """What ``meta.json`` says about a trained actor."""

    config: DDPGConfig  # the learner's options (its name: ``config.NAME``)
    n_uavs: int
    n_hours: int
    seed: int = 0
    scenario: dict[str, Any] | None = None  # ``Scenario.to_dict()`` of the training scenario
    episodes: int | None = None  # training episodes when this actor was kept
    wall_s: float | None = None
    eval: dict[str, Any] | None = None  # the kept actor's evaluation (objective_repair, ...)
    family: dict[str, Any] | None = None  # a generalist's family (``Family.to_dict()``); n_uavs: its slots
    #: [N] Wh: the steady-state start a ``start_battery = steady`` actor was trained from (and to end above)
    steady_start_wh: list[float] | None = None

    @property
    def learner(self) -> str:
        return self.config.NAME

    @property
    def obs_dim(self) -> int:
        if self.family is not None:
            from uav_twin.policies.family.features import obs_dim

            return obs_dim(self.n_uavs, self.n_hours)
        return 2 * self.n_uavs + 1

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in dataclasses.asdict(self).items() if k != "config"}
        return {"format": MODEL_FORMAT, "learner": self.learner, "config": self.config.to_dict(), **d}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelMeta:
        """Validate a ``uav-twin.ddpg/2`` dict (a ``/1`` dict is converted first)."""
        if data.get("format") == V1_FORMAT:
            data = from_v1(data)
        if data.get("format") != MODEL_FORMAT:
            raise ConfigError("format", f"expected '{MODEL_FORMAT}', got {data.get('format')!r}")
        config = config_from_dict(str(data.get("learner")), data.get("config") or {})
        keep = {f.name for f in dataclasses.fields(cls)} - {"config"}
        return cls(config=config, **{k: v for k, v in data.items() if k in keep})


def from_v1(meta: dict[str, Any]) -> dict[str, Any]:
    """A ``uav-twin.ddpg/1`` meta as ``/2``: ``table_ii`` and the top-level training keys become
    one config; it is the ``mbpi`` learner's where any option only that learner has is on."""
    hp = {**V1_OFF, **meta.get("table_ii", {})}
    store_applied = hp.pop("store_applied")
    store = hp.pop("store_action") or ("applied" if store_applied else "raw")
    rep = meta.get("repair", True)
    hp.update(
        store_action=store,
        repair="floor" if rep is True else "none" if rep is False else rep,
        warm_start=meta.get("warm_start") or "none",
        **{k: meta[k] for k in ("order", "reward_scale", "n_envs", "gradient_steps") if k in meta},
    )
    own = {f.name for f in dataclasses.fields(MBPIConfig)} - {f.name for f in dataclasses.fields(DDPGConfig)}
    learner = "mbpi" if any(hp[k] != V1_OFF[k] for k in own) else "ddpg"
    if learner == "ddpg":
        hp = {k: v for k, v in hp.items() if k not in own}
    top = ("n_uavs", "n_hours", "seed", "scenario", "episodes", "wall_s", "eval")
    return {
        "format": MODEL_FORMAT,
        "learner": learner,
        "config": hp,
        **{k: meta[k] for k in top if k in meta},
    }


def scenario_differences(trained: dict[str, Any], asked: Scenario) -> list[str]:
    """``'fleet.n_uavs 17 != 15'`` for each field of the scenario planned for that differs from the
    model's training scenario (the ``reward`` section only shapes training and is not compared).  A
    field the stored scenario lacks (it was saved before the field existed) has its default value."""
    a, b = {**flatten(Scenario().to_dict()), **flatten(trained)}, flatten(asked.to_dict())
    out = []
    for key in sorted(set(a) | set(b)):
        if key.split(".")[0] in NOT_PLANNING or a.get(key) == b.get(key):
            continue
        x, y = a.get(key, "unset"), b.get(key, "unset")
        out.append(f"{key} differs" if isinstance(x, list) or isinstance(y, list) else f"{key} {x} != {y}")
    return out


class ScenarioMismatchError(UavTwinError):
    """A model trained for another scenario than the one planned for; ``preset``: the preset the
    model was trained with, where its config is one."""

    def __init__(
        self,
        model_dir: str | Path,
        differences: list[str],
        *,
        preset: str | None = None,
        fix: str | None = None,
        hint: str = "",
    ):
        self.model_dir, self.differences, self.preset = str(model_dir), differences, preset
        fix = fix or f"uav-twin train{f' --preset {preset}' if preset else ''} ... --out DIR"
        super().__init__(
            f"{model_dir}: the model was trained for another scenario ({', '.join(differences)}); "
            f"train one for this scenario with '{fix}', then plan with '--model DIR'{hint}"
        )


def build_actor(obs_dim: int, n_actions: int, net_arch: list[int] | tuple[int, ...]) -> Any:
    """The actor network exactly as SB3's ``actor.mu`` (Linear/ReLU stack, tanh output)."""
    import torch as th

    layers: list[Any] = []
    last = obs_dim
    for width in net_arch:
        layers += [th.nn.Linear(last, width), th.nn.ReLU()]
        last = width
    layers += [th.nn.Linear(last, n_actions), th.nn.Tanh()]
    return th.nn.Sequential(*layers)


def save_actor(model_dir: str | Path, mu: Any, meta: ModelMeta) -> None:
    """Write ``actor.pt`` and ``meta.json`` atomically."""
    import io

    import torch as th

    from uav_twin.twin.model.io import atomic_write_bytes, atomic_write_text

    d = Path(model_dir)
    buf = io.BytesIO()
    th.save({k: v.detach().cpu().clone() for k, v in mu.state_dict().items()}, buf)
    atomic_write_bytes(d / "actor.pt", buf.getvalue())
    atomic_write_text(d / "meta.json", json.dumps(meta.to_dict(), indent=1) + "\n")


def load_meta(model_dir: str | Path) -> ModelMeta:
    """The folder's :class:`ModelMeta`; one-line errors for a missing, foreign or invalid one."""
    d = Path(model_dir)
    meta_p = d / "meta.json"
    if not meta_p.is_file() or not (d / "actor.pt").is_file():
        raise UavTwinError(
            f"{d}: not a trained DDPG model (needs meta.json and actor.pt; make one with 'uav-twin train')"
        )
    try:
        data = json.loads(meta_p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as err:
        raise UavTwinError(f"{meta_p}: not valid JSON: {err}") from None
    try:
        return ModelMeta.from_dict(data if isinstance(data, dict) else {})
    except ConfigError as err:
        raise UavTwinError(f"{meta_p}: {err}") from None
    except TypeError as err:  # a top-level field of the wrong kind
        raise UavTwinError(f"{meta_p}: {err}") from None


def load_actor(model_dir: str | Path) -> tuple[Any, ModelMeta]:
    """(actor module in eval mode, its meta)."""
    import torch as th

    meta = load_meta(model_dir)
    actor_p = Path(model_dir) / "actor.pt"
    mu = build_actor(meta.obs_dim, meta.n_uavs, meta.config.net_arch)
    try:
        state = th.load(actor_p, map_location="cpu", weights_only=True)
        reads = next(iter(state.values())).shape[-1]
        if reads != meta.obs_dim:
            kind = "conditioned (family)" if meta.family is not None else "plain P3"
            raise UavTwinError(
                f"{actor_p}: the actor reads {reads} observation values, this version's {kind} "
                f"observation has {meta.obs_dim}; train it again with this version ('uav-twin train')"
            )
        mu.load_state_dict(state)
    except UavTwinError:
        raise
    except Exception as err:
        raise UavTwinError(
            f"{actor_p}: cannot load the actor ({type(err).__name__}: {err})".splitlines()[0]
        ) from None
    mu.eval()
    return mu, meta
