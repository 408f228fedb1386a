"""Training: the rollout/update loop of one run, its logs, checkpoints and resume.

One :class:`Trainer` owns one run: ``B`` env copies, the networked policy, the update rule, the
run folder. Its loop (docs/algorithms.md, "Training loop") is: collect ``T_B`` control steps
from every copy, one update, log the episodes that ended, checkpoint every ``checkpoint_every``
updates. The stop on SIGINT / SIGTERM is :mod:`netmarl.stopping`; moving a step's arrays to
the training device and a checkpoint's to the host is :mod:`netmarl.transfer`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from netmarl.algos import protocol_metrics
from netmarl.algos.policy import Evaluated, State
from netmarl.envs.base import SimulatorError
from netmarl.learners import RolloutBuffer
from netmarl.rollout import run_episodes, uniform_fingerprints
from netmarl.runconfig import (
    RESUMABLE_KEYS,
    TrainConfig,
    default_run_dir,
    make_env,
    make_learner,
    make_policy,
    resolve_device,
    run_identity,
    saved_config,
)
from netmarl.runs import CheckpointError, CsvLog, RunDir, RunDirError, ScalarLog, upgrade_csv_header
from netmarl.stopping import StopOnSignal, TrainingInterrupted, stop_message
from netmarl.transfer import host_arrays, on_cpu, padded_bytes, to_numpy, to_tensors, unpack

__all__ = ["Trainer", "train", "TrainingInterrupted", "load_policy_state", "train_fields"]

#: the learner's columns of train.csv before and after the protocols' own (protocol_metrics)
LOSS_COLUMNS = ("policy_loss", "value_loss", "entropy_loss", "entropy")
UPDATE_COLUMNS = ("grad_norm", "lr")


def train_fields() -> list[str]:
    """The columns of ``train.csv``, one row per finished training episode: the episode's
    counters and rewards, the learner's losses, every registered protocol's metrics
    (:func:`netmarl.algos.protocol_metrics`; empty in a run of another protocol), and the
    update's gradient norm, rate and timing."""
    return ["episode", "env_steps", "updates", "seed", "episode_steps", "train_reward",
            "train_reward_std", "test_reward", "test_reward_std", "collided", *LOSS_COLUMNS,
            *protocol_metrics(), *UPDATE_COLUMNS, "steps_per_s", "wall_s", "env_restarts"]


def _stack_tracked(steps: list[Evaluated]) -> Evaluated:
    """Per-step ``[N, B]`` terms -> batch terms ``[N, T*B]`` (row ``t * B + b``)."""
    def cat(xs: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat(xs, dim=1)

    aux = {k: torch.stack([s.aux[k] for s in steps]) for k in steps[0].aux}
    return Evaluated(cat([s.log_prob for s in steps]), cat([s.entropy for s in steps]),
                     cat([s.value for s in steps]), aux)


@contextmanager
def _intra_op_threads(n: int) -> Iterator[None]:
    """Run the block on ``n`` torch intra-op threads, then restore the process's count.

    Compiled code takes its thread count when it is generated, so a graph first run inside the
    block keeps ``n`` threads for good and one first run outside keeps the outer count.
    """
    outer = torch.get_num_threads()
    if n == outer:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(outer)


class Trainer:
    """Train one (scenario, algorithm, seed) run.

    The trainer itself writes nothing; :func:`train` adds the run folder, logs and checkpoints.

    Args:
        config: the resolved :class:`TrainConfig`.
        progress: show a progress bar (read by :func:`train`).
    """

    def __init__(self, config: TrainConfig, progress: bool = False):
        self.config = cfg = config
        torch.set_num_threads(cfg.torch_threads)
        self._update_threads = cfg.update_threads or cfg.torch_threads
        if cfg.compile and max(cfg.torch_threads, self._update_threads) > 1:
            # inductor writes a scatter-add (the backward of the neighbour gathers) with atomic
            # adds in a parallel loop, so with several threads the update's sums come in
            # another order every run (ATSC Grid: parameters differed after the first update).
            # Deterministic algorithms make inductor keep those writes in order. Process-wide,
            # like the thread count.
            torch.use_deterministic_algorithms(True)
        self.progress = progress
        self.device = resolve_device(cfg.device)
        B = cfg.num_envs
        self.env = make_env(cfg, B, "train", self.device)
        spec = self.env.spec
        self.policy = make_policy(cfg, self.env).to(self.device)
        self.learner = make_learner(cfg, self.policy, self.env)
        if cfg.compile:
            self.policy.enable_compile()
            self.learner.enable_compile()
        self.buffer = RolloutBuffer(cfg.a2c.batch_size, B, spec.n_agents, spec.obs_dim,
                                    spec.n_actions, device=self.device)
        self.generator = torch.Generator().manual_seed(cfg.seed + 7919)
        self.env_steps = self.updates = self.episodes = self.env_restarts = 0
        self.wall_s = 0.0
        self._last_logs: dict[str, float] = {}
        self._start_rollout()

    # ------------------------------------------------------------------ rollout state
    def _start_rollout(self, seeds: int | list[int] | None = None) -> None:
        B = self.config.num_envs
        seeds = self.config.first_episode_seed if seeds is None else seeds
        (self.obs,) = self._upload(self.env.reset(seed=seeds))
        self._uniform_fp = uniform_fingerprints(self.env.spec, B).to(self.device)  # [B, N, A]
        self.fp = self._uniform_fp.clone()
        self.first = torch.ones(B, dtype=torch.bool, device=self.device)
        self.state = self.policy.initial_state(B)
        #: with a2c.batch_boundary=double_step, the next update's start state (the reference
        #: recomputes from its last recomputation's final state, quirk Q2); else None
        self.train_start: State | None = None
        self.ep_return = np.zeros(B)
        self.ep_sq = np.zeros(B)
        self.ep_len = np.zeros(B, dtype=np.int64)

    def collect(self) -> list[dict[str, Any]]:
        """Fill the buffer with ``T_B`` steps; returns the training episodes that ended."""
        self.state = (self.state[0].detach(), self.state[1].detach())  # truncate BPTT here
        start_state = self.state if self.train_start is None else self.train_start
        buf, ended = self.buffer, []
        tracked = []
        for t in range(buf.T):
            if self.config.reuses_rollout_graph:
                out, ev = self.policy.act_tracked(self.obs, self.fp, self.first, self.state,
                                                  self.generator)
                tracked.append(ev)
            else:
                out = self.policy.act(self.obs, self.fp, self.first, self.state, self.generator)
            buf.obs[t], buf.fingerprints[t], buf.first[t] = self.obs, self.fp, self.first
            buf.actions[t], buf.values[t], buf.log_probs[t] = out.actions, out.value, out.log_prob
            actions = out.actions if self.env.tensors else out.actions.cpu().numpy()
            obs, reward, done, info = self.env.step(actions)
            self.obs, buf.next_obs[t], buf.rewards[t], self.first = self._upload(
                obs, info["final_obs"], reward, done)
            buf.done[t] = self.first
            self.state, self.fp = out.state, out.probs
            host = host_arrays(info, done)
            if host["done"].any():
                self.fp = torch.where(self.first[:, None, None], self._uniform_fp, out.probs)
            ended += self._account(host)
        # control steps over all copies (a held decision covers decision_interval of them)
        self.env_steps += buf.T * self.config.num_envs * self.config.decision_interval
        # V(h_{t_B}, fresh a_N) for the step after the batch (ignored where an episode ended)
        boot = self.policy.act(self.obs, self.fp, self.first, self.state, self.generator)
        self._bootstrap = boot.value
        if self.config.a2c.batch_boundary == "double_step":  # the acting state moves on (Q2)
            self.state = boot.state
        self._start_state = start_state
        self._tracked = _stack_tracked(tracked) if tracked else None
        return ended

    def _upload(self, *arrays: Any) -> list[torch.Tensor]:
        """Env arrays as tensors on the training device, in their dtypes.

        On the CPU numpy arrays are wrapped without a copy. For another device, arrays that
        are not already tensors there travel in one host-to-device copy (packed as bytes).
        """
        if self.device.type == "cpu":
            return [x if isinstance(x, torch.Tensor) else torch.from_numpy(np.asarray(x))
                    for x in arrays]
        host = [np.ascontiguousarray(x) for x in arrays if not isinstance(x, torch.Tensor)]
        packed = iter(unpack(torch.from_numpy(np.concatenate(
            [padded_bytes(a) for a in host])).to(self.device, non_blocking=True),
            host) if host else [])
        return [x.to(self.device) if isinstance(x, torch.Tensor) else next(packed)
                for x in arrays]

    def _account(self, info: dict[str, np.ndarray]) -> list[dict[str, Any]]:
        done = info["done"]
        g = info["global_reward"]
        self.ep_return += g
        self.ep_sq += g * g
        self.ep_len += 1
        ended = []
        for b in np.flatnonzero(done):  # only copies that just finished an episode
            n = self.ep_len[b]
            mean = self.ep_return[b] / n
            ended.append({"seed": int(info["episode_seed"][b]),
                          "episode_steps": int(n) * self.config.decision_interval,
                          "train_reward": mean,
                          "train_reward_std": float(np.sqrt(max(self.ep_sq[b] / n - mean ** 2,
                                                                0.0))),
                          "collided": bool(info["collided"][b]) if "collided" in info
                          else False})
            self.ep_return[b] = self.ep_sq[b] = self.ep_len[b] = 0
        return ended

    # ------------------------------------------------------------------ one iteration
    def iteration(self) -> list[dict[str, Any]]:
        """Collect one batch, update once; returns the finished-episode log rows."""
        t0 = time.perf_counter()
        ended = self._collect_with_restarts()
        lr = self.learner.set_progress(self.env_steps)
        batch = self.buffer.batch(self._bootstrap, self._start_state)
        with _intra_op_threads(self._update_threads):
            self._last_logs = self.learner.update(batch, self.env_steps, self._tracked)
        self._tracked = None
        if self.config.a2c.batch_boundary == "double_step":
            self.train_start = self.learner.recomputed_state
        self._last_logs["lr"] = lr
        self.updates += 1
        if ended and self.config.log_test_episodes:
            self._test_episodes(ended)
        dt = time.perf_counter() - t0
        self.wall_s += dt
        rows = []
        for row in ended:
            self.episodes += 1
            rows.append({"episode": self.episodes, "env_steps": self.env_steps,
                         "updates": self.updates, **row, **self._loss_columns(),
                         "steps_per_s": self.config.a2c.batch_size * self.config.num_envs
                         * self.config.decision_interval / dt,
                         "wall_s": round(self.wall_s, 3), "env_restarts": self.env_restarts})
        return rows

    # ------------------------------------------------------------------ simulator failures
    def _collect_with_restarts(self) -> list[dict[str, Any]]:
        """:meth:`collect`, restarting the environment after a simulator failure.

        A failed batch is dropped (its steps are not counted), every copy starts its next
        episode, and the batch is collected again; after ``max_env_restarts`` consecutive
        failures the error is raised (docs/reliability.md). Episodes cut short are not logged.
        """
        failures, failed = 0, None
        while True:
            try:
                if failed is not None:
                    self._restart_env(failed)  # a failing restart counts as a failure too
                return self.collect()
            except Exception as err:
                if not _is_simulator_failure(err):
                    raise
                failures, failed = failures + 1, err
                if failures > self.config.max_env_restarts:
                    raise RuntimeError(
                        f"the simulator failed {failures} times in a row at env step "
                        f"{self.env_steps} (max_env_restarts={self.config.max_env_restarts}); "
                        f"last: {err}") from err

    def _restart_env(self, err: Exception) -> None:
        """Close the failed env, build a new one, start every copy's next episode seed."""
        B = self.config.num_envs
        seeds = [int(s) + B for s in self.env.episode_seeds]  # skip the seed that failed
        self.env_restarts += 1
        print(f"netmarl train: note: restarting the environment (restart {self.env_restarts}, "
              f"env step {self.env_steps}) after: {err}", file=sys.stderr)
        try:
            self.env.close()
        except Exception:  # noqa: BLE001 - the failed env may not close cleanly; drop it
            pass
        self.env = make_env(self.config, B, "train", self.device)
        self._start_rollout(seeds)

    def _loss_columns(self) -> dict[str, float]:
        """The last update's ``train.csv`` entries: the learner's and the protocol's own."""
        keys = (*LOSS_COLUMNS, *self.policy.protocol.metrics, *UPDATE_COLUMNS)
        return {k: self._last_logs[k] for k in keys if k in self._last_logs}

    def _test_episodes(self, ended: list[dict[str, Any]]) -> None:
        """Greedy, test-mode episodes on the seeds of the training episodes that just ended
        (the reference CACC learning curve, docs/algorithms.md, "Learning curves"); they do not
        count as steps."""
        seeds = [row["seed"] for row in ended]
        env = make_env(self.config, len(seeds), "test", self.device)
        try:
            results = run_episodes(self.policy, env, seeds, read_out="greedy")
        finally:
            env.close()
        for row, res in zip(ended, results):
            row["test_reward"], row["test_reward_std"] = res.mean_reward, res.std_reward

    # ------------------------------------------------------------------ checkpoints
    def can_checkpoint(self) -> bool:
        """Exact resume needs the simulator state (numpy scenarios) or all copies at an
        episode start (SUMO scenarios, whose episodes all have the same length)."""
        return hasattr(self.env, "state_dict") or bool(self.first.all())

    def state_dict(self) -> dict[str, Any]:
        """The whole training state, every tensor on the CPU (a checkpoint written on one
        device resumes on another)."""
        h, c = (x.detach().cpu() for x in self.state)
        state = {
            "policy": on_cpu(self.policy.state_dict()),
            "optimizer": on_cpu(self.learner.optimizer.state_dict()),
            "counters": {"env_steps": self.env_steps, "updates": self.updates,
                         "episodes": self.episodes, "wall_s": self.wall_s,
                         "env_restarts": self.env_restarts},
            "rollout": {"obs": self.obs.cpu(), "fp": self.fp.cpu(), "first": self.first.cpu(),
                        "h": h, "c": c, **self._train_start_dict(),
                        "ep_return": torch.from_numpy(self.ep_return.copy()),
                        "ep_sq": torch.from_numpy(self.ep_sq.copy()),
                        "ep_len": torch.from_numpy(self.ep_len.copy())},
            "generator": self.generator.get_state(),
            "episode_seeds": torch.from_numpy(self.env.episode_seeds),
            "run": run_identity(self.config),  # checked when evaluated under a run
        }
        if hasattr(self.env, "state_dict"):
            state["env"] = to_tensors(self.env.state_dict())
        return state

    def _train_start_dict(self) -> dict[str, torch.Tensor]:
        if self.train_start is None:
            return {}
        h, c = (x.detach().cpu() for x in self.train_start)
        return {"train_h": h, "train_c": c}

    def load_state_dict(self, state: dict[str, Any], source: Any = "state") -> None:
        load_policy_state(self.policy, state["policy"], source)
        self.learner.optimizer.load_state_dict(state["optimizer"])
        c = state["counters"]
        self.env_steps, self.updates, self.episodes = (int(c["env_steps"]), int(c["updates"]),
                                                       int(c["episodes"]))
        self.wall_s = float(c["wall_s"])
        self.env_restarts = int(c.get("env_restarts", 0))  # absent in older checkpoints
        r = state["rollout"]
        dev = self.device
        self.obs, self.fp, self.first = r["obs"].to(dev), r["fp"].to(dev), r["first"].to(dev)
        self.state = (r["h"].to(dev), r["c"].to(dev))
        self.train_start = ((r["train_h"].to(dev), r["train_c"].to(dev)) if "train_h" in r
                            else None)
        self.ep_return, self.ep_sq = r["ep_return"].numpy().copy(), r["ep_sq"].numpy().copy()
        self.ep_len = r["ep_len"].numpy().copy()
        self.generator.set_state(state["generator"])
        if "env" in state and hasattr(self.env, "load_state_dict"):
            self.env.load_state_dict(to_numpy(state["env"]))
        else:  # all copies were at an episode start: replay those resets exactly
            (self.obs,) = self._upload(self.env.reset(seed=state["episode_seeds"].tolist()))

    def close(self) -> None:
        self.env.close()


def load_policy_state(policy: torch.nn.Module, state: Mapping[str, Any], source: Any) -> None:
    """``policy.load_state_dict(state)``, with a mismatch as one line naming ``source``.

    torch reports missing, unexpected and mis-shaped keys over several lines; a checkpoint from
    another algorithm or size then becomes ``checkpoint F does not fit this run's model: ...``.

    Raises:
        CheckpointError: if the state does not fit the policy.
    """
    try:
        policy.load_state_dict(state)
    except RuntimeError as err:
        raise CheckpointError(f"checkpoint {source} does not fit this run's model: "
                              f"{_one_line(err)}") from None


def _one_line(err: BaseException, limit: int = 300) -> str:
    """The lines of ``err`` after its first, joined with ``; `` and cut at ``limit``."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    text = "; ".join(lines[1:] or lines)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_simulator_failure(err: BaseException) -> bool:
    """True for a failed simulator copy (a SUMO worker died, hung or raised)."""
    return isinstance(err, SimulatorError)


def train(config: TrainConfig, run_dir: str | Path | None = None, fresh: bool = False,
          progress: bool = True, stop_after_updates: int | None = None) -> Path:
    """Train (or resume) the run of ``config`` in ``run_dir``; returns the run folder.

    An existing run folder resumes from its newest loadable checkpoint (its config must match
    except for :data:`RESUMABLE_KEYS`; unreadable newer checkpoints are set aside as
    ``*.unreadable``); ``fresh=True`` wipes it first. A folder with checkpoints but no config is
    refused, never overwritten. Checkpoints are written every ``checkpoint_every`` updates
    (postponed to the next point where resume is exact), at the end, and on SIGINT / SIGTERM
    (then :class:`TrainingInterrupted` is raised). ``stop_after_updates`` stops early, for
    tests and smoke runs.
    """
    run = RunDir(run_dir if run_dir is not None else default_run_dir(config)).create()
    data = config.model_dump(mode="json")
    with run.lock(), StopOnSignal() as stop:  # a stop during set-up is honoured too
        if fresh:
            run.clear()
        else:
            _refuse_orphaned_checkpoints(run)
        trainer = Trainer(config, progress=progress)
        try:
            resumed = _resume(run, trainer, data)
            run.apply_retention(config.keep_checkpoints)  # what a kill left beyond it
            if not resumed:
                print(f"netmarl train: new run in {run.path} ({_budget_text(trainer)})")
            run.write_config(data)
            fields = train_fields()
            upgrade_csv_header(run.train_csv, fields)
            csv = CsvLog.resume(run.train_csv, fields, keep_until=trainer.episodes)
            tb = ScalarLog(run.tb_dir, purge_step=trainer.env_steps if resumed else None)
            try:
                _loop(trainer, run, csv, tb, stop_after_updates, stop)
            finally:
                csv.close()
                tb.close()
        finally:
            trainer.close()
    return run.path


def _budget_text(trainer: Trainer) -> str:
    """The budget in words, with the steps it really ends at where those differ."""
    cfg = trainer.config
    per_update = cfg.a2c.batch_size * cfg.num_envs * cfg.decision_interval
    end = math.ceil(cfg.total_steps / per_update) * per_update
    unit = f"whole updates of {per_update:,}"
    if not hasattr(trainer.env, "state_dict"):  # exact resume only at an episode start
        episode = trainer.env.spec.episode_steps * cfg.decision_interval * cfg.num_envs
        end = math.ceil(cfg.total_steps / math.lcm(per_update, episode)) * math.lcm(
            per_update, episode)
        unit += f" that end on an episode end ({episode:,} steps over the copies)"
    if end == cfg.total_steps:
        return f"{cfg.total_steps:,} control steps"
    return f"{cfg.total_steps:,} control steps, trained to {end:,}: {unit}"


def _refuse_orphaned_checkpoints(run: Any) -> None:
    """A folder with checkpoints but no ``config.yaml`` is someone's run: never restart it.

    Raises:
        RunDirError: naming the folder, its newest checkpoint and the two ways out.
    """
    found = run.checkpoints()
    if run.exists or not found:
        return
    raise RunDirError(f"{run.path} holds {len(found)} checkpoint(s) (newest {found[-1].name}) "
                      "but no config.yaml; restore its config.yaml to resume, or pass --fresh "
                      "to start over (deletes them)")


def _resume(run: Any, trainer: Trainer, data: dict[str, Any]) -> bool:
    """Load the newest readable checkpoint into ``trainer``; False for a new run."""
    if not run.exists:
        return False
    try:
        saved = saved_config(run)
    except RunDirError as err:
        raise RunDirError(f"{err}; repair it to resume, or pass --fresh to start over"
                          ) from None
    run.check_config_matches(data, ignore=RESUMABLE_KEYS, saved=saved)
    loaded = run.load_latest_valid()
    if loaded is None:
        return False
    for path, reason in loaded.skipped:
        aside = run.set_aside(path)
        print(f"netmarl train: note: set aside unreadable checkpoint {path.name} as "
              f"{aside.name}: {reason}", file=sys.stderr)
    try:
        trainer.load_state_dict(loaded.state, loaded.path)
    except KeyError as err:
        raise CheckpointError(f"checkpoint {loaded.path} lacks the entry {err} of a training "
                              "state") from None
    print(f"netmarl train: resumed {run.path} from {loaded.path.name} (step "
          f"{trainer.env_steps:,}; {_budget_text(trainer)})")
    return True


def _loop(trainer: Trainer, run: Any, csv: Any, tb: Any, stop_after: int | None,
          stop: StopOnSignal) -> None:
    from tqdm import tqdm

    cfg = trainer.config
    bar = tqdm(total=cfg.total_steps, initial=min(trainer.env_steps, cfg.total_steps),
               disable=not trainer.progress, unit="step", dynamic_ncols=True,
               mininterval=2.0)
    recent: list[float] = []  # the last 20 episode rewards, for the progress bar
    due, done_updates, waiting = False, 0, False
    try:
        while not (trainer.env_steps >= cfg.total_steps and trainer.can_checkpoint()):
            if stop_after is not None and done_updates >= stop_after:
                break
            if stop.signum is not None and trainer.can_checkpoint():
                _checkpoint_and_stop(trainer, run, stop.signum)
            if stop.signum is not None and not waiting:
                waiting = True
                print("netmarl train: an exact checkpoint needs an episode start; training "
                      "on to the end of this episode", file=sys.stderr)
            rows = trainer.iteration()
            done_updates += 1
            for row in rows:
                csv.write(row)
                recent = (recent + [row.get("test_reward", row["train_reward"])])[-20:]
            tb.scalars(trainer.env_steps, **{f"train/{k}": v for k, v in
                                             trainer._last_logs.items()},
                       **({"train/episode_reward": recent[-1]} if rows else {}),
                       **{"train/env_restarts": trainer.env_restarts})
            bar.update(min(trainer.env_steps, cfg.total_steps) - bar.n)
            if recent:
                bar.set_postfix(reward=f"{np.mean(recent):.1f}", episodes=trainer.episodes)
            due = due or trainer.updates % cfg.checkpoint_every == 0
            if due and trainer.can_checkpoint():
                run.save_checkpoint(trainer.state_dict(), trainer.env_steps,
                                    keep=cfg.keep_checkpoints)
                due = False
        if stop.signum is not None and trainer.can_checkpoint():
            _checkpoint_and_stop(trainer, run, stop.signum)
        if trainer.can_checkpoint():
            run.save_checkpoint(trainer.state_dict(), trainer.env_steps,
                                keep=cfg.keep_checkpoints)
    finally:
        bar.close()


def _checkpoint_and_stop(trainer: Trainer, run: Any, signum: int) -> None:
    """Write the checkpoint of a stop request and raise :class:`TrainingInterrupted`."""
    path = run.save_checkpoint(trainer.state_dict(), trainer.env_steps,
                               keep=trainer.config.keep_checkpoints)
    raise TrainingInterrupted(signum, stop_message(signum, trainer.env_steps, path))
