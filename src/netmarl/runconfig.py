"""The run config: its schema, how it is resolved from a preset and overrides, and what it
builds (the run's env, its device, its default folder).

``resolve_config(scenario, algo, overrides, preset)`` is the one way a run config is made: the
preset's keys (:mod:`netmarl.presets`), then dotted overrides (``{"a2c.lr": 1e-3}``), validated
with every nested section (scenario, protocol options) and the checks across them, before any
simulator starts. Unknown keys and out-of-range values are one-line :class:`ConfigError` s.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from difflib import get_close_matches
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import Field, model_validator

from netmarl.algos import ModelConfig, algorithm_names, build_policy
from netmarl.algos.policy import NetworkedPolicy
from netmarl.config import ConfigError, StrictModel, build
from netmarl.envs import check_env_memory, env_config, env_keys, make, scenario_names
from netmarl.envs.base import MAX_SEED
from netmarl.envs.hold import HeldActions
from netmarl.learners import A2CConfig, UpdateRule, update_rule_class, update_rule_names
from netmarl.presets import PAPER, load_preset

__all__ = ["TrainConfig", "RESUMABLE_KEYS", "SECTIONS", "resolve_config", "resolve_device",
           "make_env", "make_policy", "make_learner", "default_run_dir", "saved_config",
           "upgrade_saved", "MOVED_KEYS", "run_identity", "override_keys", "check_override_keys",
           "env_overrides"]

#: config keys a resumed run may change: the budget, fault tolerance, and settings that change
#: neither the training data nor its random streams (test-episode logging, compilation)
RESUMABLE_KEYS = frozenset({"total_steps", "max_env_restarts", "log_test_episodes", "compile",
                            "device", "traci_listen_all"})


class TrainConfig(StrictModel):
    """Everything that defines a training run (written to ``config.yaml``)."""

    scenario: str
    algo: str
    preset: str = Field(PAPER, description="the preset these settings started from")
    seed: int = Field(0, ge=0, description="seeds weights, sampling and episode seeds")
    total_steps: int = Field(1_000_000, ge=1, description="control steps to train for")
    num_envs: int = Field(1, ge=1, description="B env copies stepped together")
    env: dict[str, Any] = Field(default_factory=dict, description="scenario config overrides")
    model: ModelConfig = Field(default_factory=ModelConfig)
    learner: str = Field("a2c", description="the update rule (netmarl.learners): a2c (the "
                         "paper's) or ppo")
    a2c: A2CConfig = Field(default_factory=A2CConfig)
    update: dict[str, Any] = Field(default_factory=dict, description="the update rule's own "
                                   "settings (ppo: gae_lambda, epochs, minibatches, ...)")
    protocol: dict[str, Any] = Field(default_factory=dict, description="protocol options")
    log_test_episodes: bool = Field(False, description="greedy test episode per train episode")
    checkpoint_every: int = Field(100, ge=1, description="updates between checkpoints")
    keep_checkpoints: int = Field(3, ge=1)
    max_env_restarts: int = Field(
        3, ge=0, description="consecutive simulator failures (a SUMO worker died) survived by "
        "restarting every copy's episode; one more stops training (0: stop at the first)")
    torch_threads: int = Field(1, ge=1, description="torch intra-op threads (with compile and "
                               "more than one, torch's deterministic algorithms are turned on "
                               "for the process, so that runs repeat)")
    update_threads: int | None = Field(
        None, ge=1, description="intra-op threads for the update alone (None: torch_threads); "
        "acting is a chain of small products that more threads slow down, the update a large "
        "batched pass that they speed up; the deterministic switch counts these threads too")
    episode_seed_start: int | None = Field(None, ge=0, description="first training episode seed")
    decision_interval: int = Field(
        1, ge=1, description="control steps each decision is held for (the env keeps its own "
        "steps and rewards; the policy decides every k of them, is credited with the sum of "
        "the k rewards and discounted by a2c.gamma ** k); evaluation holds actions the same "
        "way")
    reuse_rollout_graph: bool | None = Field(
        None, description="train on the rollout's own autograd graph instead of recomputing the "
        "batch (same gradients); None: only when num_envs >= 4, where it is faster")
    device: Literal["cpu", "cuda", "auto"] = Field(
        "cpu", description="where the networks train (auto: a GPU if torch sees one); a "
        "torch-native simulator (CACC env.backend=torch) runs there too, SUMO on the CPU")
    compile: bool = Field(
        False, description="compile the rollout step, the update and the optimiser step "
        "(torch.compile; acting without autograd ahead of time with AOTInductor; needs a C++ "
        "compiler): faster per step at small B, about a minute of compilation at start; "
        "results equal eager up to float rounding")

    @model_validator(mode="before")
    @classmethod
    def _write_out_update(cls, data: Any) -> Any:
        """The ``update:`` section with every setting of the learner written out (as ``a2c:``
        is), so that run folders compare whole sections."""
        if not isinstance(data, Mapping) or data.get("learner", "a2c") not in update_rule_names():
            return data  # the checks below name what is wrong
        rule = update_rule_class(data.get("learner", "a2c"))
        update = data.get("update") or {}
        if not isinstance(update, Mapping) or (update and not rule.Options.model_fields):
            return data
        return {**data, "update": build(rule.Options, update, where="update").model_dump(
            mode="json")}

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        if self.scenario not in scenario_names():
            raise ValueError(f"unknown scenario {self.scenario!r}; valid: "
                             f"{', '.join(scenario_names())}")
        if self.algo not in algorithm_names():
            raise ValueError(f"unknown algorithm {self.algo!r}; valid: "
                             f"{', '.join(algorithm_names())}")
        if self.learner not in update_rule_names():
            raise ValueError(f"unknown learner {self.learner!r}; valid: "
                             f"{', '.join(update_rule_names())}")
        rule, options = self.update_rule, self.update_options
        rule.check_run(options, self.num_envs)
        # episodes take seeds first_episode_seed + 0, 1, ...: at most one per step, plus B
        last = self.first_episode_seed + self.total_steps + self.num_envs
        if last > MAX_SEED:
            start = (f"episode_seed_start={self.episode_seed_start}"
                     if self.episode_seed_start is not None else f"seed={self.seed}")
            raise ValueError(f"{start}: training episode seeds could reach {last:,}, above the "
                             f"largest episode seed {MAX_SEED:,} (SUMO's --seed is a C int)")
        single = rule.steps_per_batch(options) == 1
        if self.reuse_rollout_graph and not single:
            raise ValueError("reuse_rollout_graph=true needs one optimiser step per batch "
                             f"(learner={self.learner} takes {rule.steps_per_batch(options)})")
        if self.a2c.batch_boundary == "double_step":
            if not single:
                raise ValueError("a2c.batch_boundary=double_step needs one optimiser step per "
                                 f"batch (learner={self.learner} takes "
                                 f"{rule.steps_per_batch(options)})")
            if self.reuse_rollout_graph:
                raise ValueError("a2c.batch_boundary=double_step recomputes every batch from "
                                 "the last update's state; it cannot reuse the rollout graph")
        return self

    @property
    def update_rule(self) -> type[UpdateRule]:
        return update_rule_class(self.learner)

    @property
    def update_options(self) -> StrictModel:
        """The ``update:`` section validated by the learner's own ``Options``."""
        if self.update and not self.update_rule.Options.model_fields:
            raise ValueError(f"learner={self.learner} has no settings of its own (got update."
                             f"{next(iter(self.update))}); update.* keys are PPO's: set "
                             "learner=ppo")
        return build(self.update_rule.Options, self.update, where=f"update ({self.learner})")

    @property
    def reuses_rollout_graph(self) -> bool:
        if self.reuse_rollout_graph is None:
            return (self.num_envs >= 4 and self.a2c.batch_boundary == "single_step"
                    and self.update_rule.steps_per_batch(self.update_options) == 1)
        return self.reuse_rollout_graph

    @property
    def first_episode_seed(self) -> int:
        """Training seeds ``100000 (seed + 1) + k``: disjoint from evaluation seeds 2000-2490."""
        return (self.episode_seed_start if self.episode_seed_start is not None
                else 100_000 * (self.seed + 1))


#: keys that moved to another section, old spelling -> new (refused with this hint; a run
#: folder written with the old ones is read by :func:`upgrade_saved`)
MOVED_KEYS = {
    **{f"a2c.{k}": f"model.{k}" for k in ("hidden", "init_gain", "lstm_biases")},
    **{f"a2c.{k}": f"update.{k} with learner=ppo" for k in (
        "gae_lambda", "epochs", "minibatches", "clip_ratio", "value_clip", "advantage_norm")},
}

#: what the update-rule keys of the ``a2c:`` section meant when they were there: A2C
_OLD_A2C_UPDATE = {"gae_lambda": 1.0, "epochs": 1, "minibatches": 1, "clip_ratio": 0.0,
                   "value_clip": 0.0, "advantage_norm": False}


def upgrade_saved(raw: Mapping[str, Any]) -> dict[str, Any]:
    """A config read from a run folder, with keys of :data:`MOVED_KEYS` in their new places.

    The network's settings go to ``model:``; the update-rule keys of ``a2c:`` become
    ``learner: ppo`` with all six in ``update:`` when any departs from A2C, and are dropped
    when none does (they meant A2C's update), so an older run resumes and evaluates as it
    trained.
    """
    data = dict(raw)
    a2c = dict(data.get("a2c") or {})
    model = dict(data.get("model") or {})
    for key in ("hidden", "init_gain", "lstm_biases"):
        if key in a2c:
            model.setdefault(key, a2c.pop(key))
    old = {k: a2c.pop(k) for k in list(a2c) if k in _OLD_A2C_UPDATE}
    if any(old[k] != _OLD_A2C_UPDATE[k] for k in old):
        data.setdefault("learner", "ppo")
        data.setdefault("update", {**_OLD_A2C_UPDATE, **old})
    if "a2c" in data:
        data["a2c"] = a2c
    if model:
        data["model"] = model
    return data


def _set_dotted(data: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"--set {key}: {p!r} is not a section")
    node[parts[-1]] = value


#: the config sections ``--set`` reaches into with a dotted key (``env.n_vehicles``)
SECTIONS = ("env", "a2c", "model", "update", "protocol")
#: top-level config keys that their own command-line flags choose, never ``--set``
FLAG_KEYS = ("scenario", "algo", "preset")


def override_keys(scenario: str, algo: str | None = None) -> dict[str, list[str]]:
    """The keys ``--set`` takes, by section: ``""`` (the top-level keys), then ``env``, ``a2c``,
    ``model``, ``update`` and (with ``algo``) ``protocol``, each key spelt as on the command line
    (``env.n_vehicles``).

    Raises:
        ValueError: an unknown scenario or algorithm (one line).
    """
    out = {"": [key for key in TrainConfig.model_fields if key not in FLAG_KEYS],
           "env": [f"env.{key}" for key in env_keys(scenario)],
           "a2c": [f"a2c.{key}" for key in A2CConfig.model_fields],
           "model": [f"model.{key}" for key in ModelConfig.model_fields],
           # every rule's own keys: whether the chosen learner takes one is TrainConfig's check
           "update": sorted({f"update.{key}" for name in update_rule_names()
                             for key in update_rule_class(name).Options.model_fields})}
    if algo is not None:
        from netmarl.algos import protocol_class

        out["protocol"] = [f"protocol.{key}" for key in protocol_class(algo).Options.model_fields]
    return out


def check_override_keys(keys: Iterable[str], scenario: str, algo: str | None = None,
                        sections: Sequence[str] = ("", *SECTIONS), command: str | None = None
                        ) -> None:
    """Refuse any ``--set`` key that ``command`` does not take, before a value is looked at.

    Every command spells keys the same way: top-level keys bare (``seed``), the others dotted
    with their section (``env.flow_rate``, ``a2c.lr``, ``protocol.imag_weight``). ``sections``
    are those ``command`` takes (``""``: the top-level keys); evaluation takes ``env`` alone.
    ``command`` names the command in the message (default: none).

    Raises:
        ConfigError: one line naming the key, a near spelling (``did you mean
            env.net_file?``) and the valid keys in the command line's spelling.
    """
    known = override_keys(scenario, algo if "protocol" in sections else None)
    valid = [key for section in sections for key in known.get(section, [])]
    for key in keys:
        head = _head(key)
        if head not in valid:
            where = f"{command} --set {key}" if command else f"--set {key}"
            raise ConfigError(f"{where}: " + _refusal(key, head, known, sections, valid, algo,
                                                       command or "this command"))


def _head(key: str) -> str:
    """The part of a ``--set`` key that names a config field: ``env.neighbors`` of
    ``env.neighbors.nt1``, the key itself where it starts with no section."""
    section, _, rest = key.partition(".")
    return f"{section}.{rest.partition('.')[0]}" if section in SECTIONS and rest else key


def _refusal(key: str, head: str, known: dict[str, list[str]], sections: Sequence[str],
             valid: list[str], algo: str | None, command: str) -> str:
    """Why ``key`` is refused, with the nearest valid spelling (one line)."""
    section = head.partition(".")[0] if "." in head else ""
    if key in FLAG_KEYS:
        return f"{key} is chosen with --{key}, not with --set"
    if any(head in keys for keys in known.values()) or section in set(SECTIONS) - set(sections):
        return (f"{command} takes {_spelling(sections)} only ({head} is a training setting, "
                "which a trained run keeps)")
    if section == "protocol" and algo is not None and not known.get("protocol"):
        return f"protocol ({algo}) takes no options"
    dotted = [k for k in valid if k.rpartition(".")[2] == key]
    if dotted:
        return f"unknown key; did you mean {' or '.join(dotted)}?"
    if section in SECTIONS:
        listed = known[section]
    elif "" in sections:
        listed = known[""] + [f"{s}.KEY" for s in sections if s]
    else:
        listed = valid
    fields = {k.rpartition(".")[2]: k for k in listed}
    near = get_close_matches(head.rpartition(".")[2], list(fields), n=1)
    hint = f"did you mean {fields[near[0]]}? " if near else ""
    return f"unknown key; {hint}valid: {', '.join(listed)}"


def _spelling(sections: Sequence[str]) -> str:
    return ", ".join(f"{s}.KEY" if s else "top-level keys" for s in sections)


def env_overrides(overrides: Mapping[str, Any], scenario: str, command: str = "evaluate"
                  ) -> dict[str, Any]:
    """Dotted ``env.KEY`` overrides (``{"env.flow_rate": 500}``) as the scenario's own keys
    (``{"flow_rate": 500}``), after :func:`check_override_keys` with ``env`` alone."""
    check_override_keys(overrides, scenario, sections=("env",), command=command)
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        _set_dotted(nested, key, value)
    return dict(nested.get("env", {}))


def resolve_config(scenario: str, algo: str, overrides: Mapping[str, Any] | None = None,
                   preset: str = PAPER) -> TrainConfig:
    """Preset + dotted overrides (``{"a2c.lr": 1e-3, "protocol.imag_weight": 10}``), validated.

    Unknown keys anywhere (including scenario and protocol options) are one-line errors.
    """
    data = load_preset(scenario, algo, preset)
    if "preset" in (overrides or {}):
        raise ConfigError("'preset' names where the settings came from; choose it with "
                          "--preset (resolve_config(..., preset=...)), not as an override")
    for key in overrides or {}:
        if key in MOVED_KEYS:
            raise ConfigError(f"--set {key}: this key is now {MOVED_KEYS[key]}")
    check_override_keys(overrides or {}, scenario, algo)
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value)
    cfg = build(TrainConfig, data, where="train config")
    # validate the nested free-form sections now, before any simulator starts
    from netmarl.algos import protocol_class

    build(protocol_class(algo).Options, cfg.protocol, where=f"protocol ({algo})")
    env_cfg = env_config(scenario, **cfg.env)
    _check_decision_interval(cfg.decision_interval, env_cfg)
    # before any run folder or simulator: num_envs copies must fit in memory
    check_env_memory(scenario, env_cfg, cfg.num_envs, resolve_device(cfg.device))
    _check_written_paths(cfg.env)
    return cfg


def _check_decision_interval(k: int, env_cfg: Any) -> None:
    """Every episode must end on a decision boundary (:mod:`netmarl.envs.hold`).

    Raises:
        ConfigError: naming the episode length or CACC's collision granularity that ``k`` does
            not divide.
    """
    if env_cfg.episode_steps % k:
        raise ConfigError(f"decision_interval={k} must divide the episode's "
                          f"{env_cfg.episode_steps} control steps")
    granularity = getattr(env_cfg, "done_granularity", None)
    if granularity is not None and granularity % k:
        raise ConfigError(f"decision_interval={k} must divide env.done_granularity="
                          f"{granularity} (collided episodes end on its multiples)")


def resolve_device(name: str) -> torch.device:
    """``cpu``, ``cuda`` (refused where torch sees no GPU) or ``auto`` (a GPU if there is
    one) as a :class:`torch.device`.

    Raises:
        ConfigError: ``cuda`` without a CUDA device (one line).
    """
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda: torch sees no CUDA device here (torch "
                          f"{torch.__version__}); use device=cpu or auto")
    return torch.device(name)


def make_env(config: TrainConfig, num_envs: int, mode: str,
             device: torch.device | None = None) -> Any:
    """The run's batched env: the scenario's copies, with actions held for
    ``decision_interval`` control steps where it is above 1. ``device`` is where a
    torch-native simulator keeps its state (CPU simulators ignore it)."""
    env = make(config.scenario, num_envs=num_envs, mode=mode, device=device, **config.env)
    return HeldActions(env, config.decision_interval) if config.decision_interval > 1 else env


def make_policy(config: TrainConfig, env: Any) -> NetworkedPolicy:
    """The run's networked actor-critic for ``env``'s spec and graph, on the CPU (training and
    evaluation build it here, so a checkpoint always meets the structure it was written from)."""
    model = config.model
    return build_policy(config.algo, env.spec, env.graph, hidden=model.hidden,
                        options=config.protocol, seed=config.seed, init_gain=model.init_gain,
                        lstm_biases=model.lstm_biases, rollout_value=config.a2c.rollout_value,
                        share_weights=model.share_weights)


def make_learner(config: TrainConfig, policy: NetworkedPolicy, env: Any) -> UpdateRule:
    """The run's update rule (``learner``, with its ``update:`` options) for ``policy``."""
    return config.update_rule(policy, config.a2c, env.graph.distances, config.total_steps,
                              seed=config.seed, steps_per_decision=config.decision_interval,
                              options=config.update_options)


#: env keys naming folders the environment writes into (ATSC network cache, SUMO temp files)
WRITTEN_PATH_KEYS = ("cache_dir", "work_dir")


def _check_written_paths(env: Mapping[str, Any]) -> None:
    """Refuse ``..`` components in the folders an environment writes into (docs/reliability.md).

    An absolute path is the user's explicit choice and is allowed; what is refused is a path that
    climbs out of where it appears to point (``runs/../../etc``).

    Raises:
        ConfigError: naming the key and the value.
    """
    for key in WRITTEN_PATH_KEYS:
        value = env.get(key)
        if isinstance(value, str) and ".." in Path(value).parts:
            raise ConfigError(f"env.{key}={value!r}: a folder that is written into may not "
                              "contain '..' components")


def default_run_dir(config: TrainConfig, root: str | Path = "runs") -> Path:
    """``runs/<scenario>/<algo>/seed<k>/``, the layout :mod:`netmarl.runs` describes."""
    return Path(root) / config.scenario / config.algo / f"seed{config.seed}"


def saved_config(run: Any) -> dict[str, Any]:
    """A run folder's config read with the current schema: moved keys in their new places
    (:func:`upgrade_saved`) and keys added to :class:`TrainConfig` since the run was written
    at their defaults, so an older run still resumes."""
    raw = upgrade_saved(run.read_config())
    try:
        return TrainConfig.model_validate(raw).model_dump(mode="json")
    except ValueError:  # not valid any more: compare as written, the check names the keys
        return raw


def run_identity(config: TrainConfig) -> dict[str, Any]:
    """What a checkpoint must share with a run to be filed under it: the scenario, the
    algorithm and its protocol settings (defaults filled in, so a default given explicitly
    matches one left out). Written into every checkpoint as ``run``; the parameter shapes
    are checked against the model itself (:func:`netmarl.evaluate.load_run`)."""
    from netmarl.algos import protocol_class

    options = build(protocol_class(config.algo).Options, config.protocol,
                    where=f"protocol ({config.algo})")
    return {"scenario": config.scenario, "algo": config.algo,
            "protocol": options.model_dump(mode="json")}
