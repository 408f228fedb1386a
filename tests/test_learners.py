"""Update rules behind one interface: the registry, PPO against A2C, a new rule, old configs."""

import inspect

import pytest
import torch
import yaml

import netmarl.learners as learners
from netmarl.config import ConfigError
from netmarl.learners import A2C, PPO, UpdateRule, update_rule_class
from netmarl.learners.targets import nstep_returns
from netmarl.runconfig import resolve_config, upgrade_saved
from netmarl.runs import RunDir
from netmarl.train import Trainer, train

SMALL = {"num_envs": 2, "a2c.batch_size": 6, "log_test_episodes": False,
         "reuse_rollout_graph": False}
#: PPO with every option at the value that turns it off
PPO_OFF = {"learner": "ppo", "update.gae_lambda": 1.0, "update.epochs": 1,
           "update.minibatches": 1, "update.clip_ratio": 0.0, "update.value_clip": 0.0,
           "update.advantage_norm": False}


def _parameters_after(over, iterations=2, algo="neurcomm"):
    tr = Trainer(resolve_config("cacc_catchup", algo, {**SMALL, **over}))
    for _ in range(iterations):
        tr.iteration()
    return tr, {k: v.detach().clone() for k, v in tr.policy.state_dict().items()}


def test_every_update_rule_is_registered():
    """A rule class defined in netmarl.learners without its registry line fails here."""
    defined = {cls for module in (learners.a2c, learners.ppo) for _, cls in
               inspect.getmembers(module, inspect.isclass)
               if issubclass(cls, UpdateRule) and cls is not UpdateRule
               and cls.__module__ == module.__name__}
    assert defined == set(learners.UPDATE_RULES.values())
    assert update_rule_class("a2c") is A2C and update_rule_class("ppo") is PPO
    with pytest.raises(ValueError, match="valid: a2c, ppo"):
        update_rule_class("sgd")


@pytest.mark.parametrize("algo", ["neurcomm", "imagcomm", "ia2c_cu"])
def test_ppo_turned_off_is_a2c(algo):
    """With every PPO option off, two updates give A2C's parameters to the bit."""
    a2c, want = _parameters_after({}, algo=algo)
    ppo, got = _parameters_after(PPO_OFF, algo=algo)
    assert isinstance(a2c.learner, A2C) and isinstance(ppo.learner, PPO)
    assert want.keys() == got.keys()
    for k in want:
        assert torch.equal(want[k], got[k]), k


def test_ppo_defaults_train_differently_from_a2c():
    _, a2c = _parameters_after({})
    tr, ppo = _parameters_after({"learner": "ppo"})
    assert tr.learner.steps_per_batch(tr.learner.options) == 4
    assert any(not torch.equal(a2c[k], ppo[k]) for k in a2c)


class OneStepTD(UpdateRule):
    """A rule written against the interface alone: one-step TD targets, A2C's losses."""

    def targets(self, batch, rewards):
        T = rewards.shape[0]
        next_values = torch.cat([batch.values[1:], batch.bootstrap[None]])  # [T, B, N]
        keep = (~batch.done).to(rewards.dtype)[..., None]
        returns = rewards + self.gamma * keep * next_values
        assert returns.shape[0] == T
        return returns - batch.values, returns


def test_a_new_update_rule_needs_only_its_targets_and_a_registry_line(monkeypatch):
    monkeypatch.setitem(learners.UPDATE_RULES, "td0", OneStepTD)
    tr = Trainer(resolve_config("cacc_catchup", "ia2c", {**SMALL, "learner": "td0"}))
    tr.collect()
    batch = tr.buffer.batch(tr._bootstrap, tr._start_state)
    rewards = torch.randn_like(batch.rewards)
    adv, ret = tr.learner.targets(batch, rewards)
    # a one-step target equals the n-step return of a one-step batch bootstrapped on V_{t+1}
    torch.testing.assert_close(ret[-1], nstep_returns(rewards[-1:], batch.done[-1:],
                                                      batch.bootstrap, tr.learner.gamma)[0])
    before = {k: v.clone() for k, v in tr.policy.state_dict().items()}
    logs = tr.learner.update(batch, tr.env_steps)
    assert {"policy_loss", "value_loss", "entropy_loss", "grad_norm"} <= logs.keys()
    assert any(not torch.equal(before[k], v) for k, v in tr.policy.state_dict().items())


def test_a_rule_without_targets_fails_loudly(monkeypatch):
    monkeypatch.setitem(learners.UPDATE_RULES, "empty", type("Empty", (UpdateRule,), {}))
    tr = Trainer(resolve_config("cacc_catchup", "ia2c", {**SMALL, "learner": "empty"}))
    with pytest.raises(NotImplementedError, match="Empty must define targets"):
        tr.iteration()


@pytest.mark.parametrize("over, message", [
    ({"a2c.epochs": 4}, "a2c.epochs: this key is now update.epochs with learner=ppo"),
    ({"a2c.hidden": 32}, "a2c.hidden: this key is now model.hidden"),
    ({"update.epochs": 4}, "learner=a2c has no settings of its own.*set learner=ppo"),
    ({"learner": "ppo", "update.epoch": 4},
     "update.epoch: unknown key; did you mean update.epochs"),
    ({"learner": "sgd"}, "unknown learner 'sgd'; valid: a2c, ppo"),
])
def test_learner_settings_are_checked_in_one_line(over, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config("cacc_catchup", "ia2c", over)


def test_old_saved_configs_are_read_with_their_meaning():
    old_ppo = {"scenario": "cacc_catchup", "algo": "ia2c",
               "a2c": {"lr": 1e-3, "hidden": 32, "init_gain": 1.5, "epochs": 4,
                       "minibatches": 2, "clip_ratio": 0.2, "gae_lambda": 0.95,
                       "advantage_norm": True, "value_clip": 0.0}}
    new = upgrade_saved(old_ppo)
    assert new["learner"] == "ppo"
    assert new["update"] == {"gae_lambda": 0.95, "epochs": 4, "minibatches": 2,
                             "clip_ratio": 0.2, "value_clip": 0.0, "advantage_norm": True}
    assert new["model"] == {"hidden": 32, "init_gain": 1.5}
    assert new["a2c"] == {"lr": 1e-3}
    old_a2c = {"scenario": "cacc_catchup", "algo": "ia2c",
               "a2c": {"epochs": 1, "minibatches": 1, "clip_ratio": 0.0, "gae_lambda": 1.0,
                       "advantage_norm": False, "value_clip": 0.0}}
    assert "learner" not in upgrade_saved(old_a2c) and upgrade_saved(old_a2c)["a2c"] == {}
    assert old_ppo["a2c"]["epochs"] == 4  # the input is left as it was


def test_a_run_written_with_the_old_keys_resumes(tmp_path):
    """A tuned (PPO) run folder whose config.yaml still spells the update rule in a2c: and
    the model there resumes under the new keys and trains on."""
    cfg = resolve_config("cacc_catchup", "ia2c", {**SMALL, "learner": "ppo",
                                                   "update.minibatches": 2, "model.hidden": 16,
                                                   "total_steps": 12})
    train(cfg, tmp_path / "run", progress=False)
    path = tmp_path / "run" / "config.yaml"
    data = yaml.safe_load(path.read_text())
    model = data.pop("model")  # the keys that lived in a2c: (share_weights came later)
    data["a2c"].update(data.pop("update"), **{k: model[k] for k in ("hidden", "init_gain",
                                                                    "lstm_biases")})
    del data["learner"]
    path.write_text(yaml.safe_dump(data))
    train(cfg.model_copy(update={"total_steps": 24}), tmp_path / "run", progress=False)
    newest = RunDir(tmp_path / "run").load_latest_valid()
    assert newest is not None and newest.state["counters"]["env_steps"] == 24  # it trained on
    assert yaml.safe_load(path.read_text())["learner"] == "ppo"  # rewritten in the new keys


def test_protocols_name_their_metrics_and_the_trainer_logs_what_it_is_given():
    from pathlib import Path

    from netmarl.algos import algorithm_names, protocol_class, protocol_metrics
    from netmarl.train import train_fields

    # the layout every run's train.csv has had, so that older runs resume and read the same
    assert train_fields() == [
        "episode", "env_steps", "updates", "seed", "episode_steps", "train_reward",
        "train_reward_std", "test_reward", "test_reward_std", "collided", "policy_loss",
        "value_loss", "entropy_loss", "entropy", "imag_loss", "imag_rmse", "imag_target_var",
        "grad_norm", "lr", "steps_per_s", "wall_s", "env_restarts"]
    for algo in algorithm_names():
        metrics = protocol_class(algo).metrics
        if metrics:  # each declared column is a value the protocol's update really logs
            tr = Trainer(resolve_config("cacc_catchup", algo, SMALL))
            tr.iteration()
            assert set(metrics) <= set(tr._loss_columns())
    # the generic trainer and update rules name no protocol's metric
    src = Path(learners.__file__).parent
    for path in [src.parent / "train.py", *src.glob("*.py")]:
        text = path.read_text(encoding="utf-8")
        assert not [m for m in protocol_metrics() if m in text], path
