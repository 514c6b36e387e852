"""The learner side of a training run without any network: ingest, update, evaluate, export.

:class:`TrainingSession` owns a :class:`~swarm.learn.apex.LearnerCore` and everything around it:
the stop criteria (minutes, environment steps), periodic validation that picks the model to
export (never on the test seeds of ``swarm eval``), checkpoints for ``--resume``, a CSV and
TensorBoard log of scalars, and the exported model with its card.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarm.learn.apex import Arrays, LearnerCore
from swarm.learn.checkpoint import CHECKPOINT, checkpoint_file, read_checkpoint, write_checkpoint
from swarm.learn.config import TrainConfig
from swarm.learn.evaluate import VALIDATION_SEED, evaluate
from swarm.learn.setup import learner_config, make_env, model_card_base
from swarm.policy.modelio import save_model
from swarm.robot import RobotSpec

TRAIN_LOG_S = 5.0
"""A row of training figures (loss, Q, replay size, rates) goes to ``train.csv`` and TensorBoard
this often [s]."""


def git_commit() -> str:
    """The commit of the working tree (with ``-dirty``), or ``unknown``."""
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, timeout=5
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (rev + ("-dirty" if dirty else "")) if rev else "unknown"


class TrainingSession:
    """Learner-side state of one run; the process wrapper feeds it and publishes its params."""

    def __init__(
        self, cfg: TrainConfig, robot: RobotSpec | None = None, clock: Any = time.monotonic
    ) -> None:
        self.cfg = cfg
        self.robot = robot if robot is not None else RobotSpec()
        """The robot the model is trained for (recorded in its card)."""
        self.out = Path(cfg.out_dir)
        self.out.mkdir(parents=True, exist_ok=True)
        obs_size = make_env(cfg, 1, 0, robot=self.robot).observation_size
        self.obs_size = obs_size
        """Width of one observation the network takes [-]."""
        self.core = LearnerCore(learner_config(cfg, obs_size))
        self.clock = clock
        self.started = clock()
        self.wall_before = 0.0  # training seconds of earlier sessions (resume)
        self.actor_steps: dict[str, int] = {}
        self.actor_success: dict[str, float] = {}
        self.best: dict[str, Any] | None = None
        self.history: list[dict[str, Any]] = []
        self._next_eval = self.started + cfg.eval_every_s
        self._next_checkpoint = self.started + cfg.checkpoint_every_s
        self._log = self.out / "scalars.csv"
        self._train_log = self.out / "train.csv"
        self._next_train_log = self.started + TRAIN_LOG_S
        self._train_mark = (self.started, 0, 0)  # (time, env steps, updates) of the last row
        self._tb: Any = None
        if cfg.resume and checkpoint_file(self.out) is not None:
            self.load_checkpoint()

    # ---------------------------------------------------------------------------------- data
    def ingest(self, actor: str, arrays: Arrays, env_steps: int, success_rate: float) -> None:
        """A batch from ``actor``, with that actor's cumulative env steps and success rate."""
        self.core.ingest(arrays)
        self.actor_steps[actor] = max(env_steps, self.actor_steps.get(actor, 0))
        self.actor_success[actor] = success_rate

    @property
    def env_steps(self) -> int:
        """Environment steps over all actors (as last reported by each)."""
        return sum(self.actor_steps.values())

    @property
    def elapsed(self) -> float:
        """Training wall time [s], earlier sessions of a resumed run included."""
        return self.wall_before + self.clock() - self.started

    def done(self) -> bool:
        """Whether ``--minutes`` or ``--steps`` is reached."""
        cfg = self.cfg
        if cfg.minutes and self.elapsed >= 60.0 * cfg.minutes:
            return True
        return bool(cfg.steps and self.env_steps >= cfg.steps)

    def train_for(self, seconds: float) -> int:
        """Run updates for up to ``seconds`` (as the replay ratio allows); return how many."""
        end = self.clock() + seconds
        n = 0
        while self.core.can_update() and self.clock() < end:
            self.core.update()
            n += 1
        return n

    # ---------------------------------------------------------------------------- evaluation
    def due(self) -> tuple[bool, bool]:
        """Whether an evaluation, and a checkpoint, are due now."""
        now = self.clock()
        return now >= self._next_eval, now >= self._next_checkpoint

    def validate(self, between: Callable[[], object] | None = None) -> dict[str, Any]:
        """Evaluate the current parameters on the validation set; export if best so far.
        ``between``: called before every step of the validation's rollouts
        (:func:`~swarm.learn.evaluate.evaluate`).

        The next evaluation is due ``eval_every_s`` after this one ends, or as long as this
        one took if that is longer, so that validation never takes more than half of the
        learner's time (a long keeping suite would otherwise starve the training).
        """
        started = self.clock()
        params = self.core.params()
        figures = evaluate(
            self.cfg,
            params,
            self.cfg.eval_episodes,
            VALIDATION_SEED,
            robot=self.robot,
            between=between,
        )
        took = self.clock() - started
        self._next_eval = self.clock() + max(self.cfg.eval_every_s, took)
        row = {
            "time_s": round(self.elapsed, 2),
            "env_steps": self.env_steps,
            "updates": self.core.updates,
            "received": self.core.received,
            **figures,
        }
        self.history.append(row)
        self._write_scalars(row)
        if self.best is None or _better(self.cfg.model, figures, self.best["figures"]):
            self.best = {"figures": figures, **{k: row[k] for k in ("time_s", "env_steps")}}
            self.best["updates"] = self.core.updates
            self.export(params, figures)
        return row

    def warm_up(self) -> None:
        """Run the validation's code once on one episode, discarding the figures: the first
        validation of a process otherwise loads and compiles the env's kernels before its
        first ``between`` call (0.6 s on an idle core, several seconds beside busy actors,
        while a learner's experience channel fills)."""
        evaluate(self.cfg, self.core.params(), 1, VALIDATION_SEED, robot=self.robot)

    def export(self, params: Arrays, figures: dict[str, Any]) -> Path:
        """Write ``out/model.safetensors`` and its card ``out/model.json``."""
        card = {
            **model_card_base(self.cfg, self.robot),
            "train": {k: v for k, v in dataclasses.asdict(self.cfg).items() if k != "resume"},
            "env_steps": self.env_steps,
            "updates": self.core.updates,
            "wall_time_s": round(self.elapsed, 1),
            "validation": {"seed": VALIDATION_SEED, "episodes": self.cfg.eval_episodes, **figures},
            "commit": git_commit(),
        }
        path = self.out / "model.safetensors"
        save_model(path, params, card)
        return path

    def log_training(self, force: bool = False) -> dict[str, float] | None:
        """Every :data:`TRAIN_LOG_S` (or now, with ``force``): one row of training figures to
        ``train.csv`` and TensorBoard (``train/*``): ``time_s``, ``env_steps``, ``updates``,
        ``replay_size``, the mean ``loss`` and ``q_mean`` of the updates since the last row,
        and ``env_steps_per_s``, ``updates_per_s`` over that time. Returns the row, or None
        when it is not due."""
        now = self.clock()
        if not force and now < self._next_train_log:
            return None
        self._next_train_log = now + TRAIN_LOG_S
        then, steps, updates = self._train_mark
        span = now - then
        self._train_mark = (now, self.env_steps, self.core.updates)
        row = {
            "time_s": round(self.elapsed, 2),
            "env_steps": float(self.env_steps),
            "updates": float(self.core.updates),
            "replay_size": float(len(self.core.replay)),
            **self.core.read_window(),
            "env_steps_per_s": (self.env_steps - steps) / span if span > 0 else float("nan"),
            "updates_per_s": (self.core.updates - updates) / span if span > 0 else float("nan"),
        }
        self._log_row(
            self._train_log, "train", {k: v for k, v in row.items() if k != "time_s"}, row
        )
        return row

    def _write_scalars(self, row: dict[str, Any]) -> None:
        flat = {k: v for k, v in row.items() if isinstance(v, int | float)}
        self._log_row(self._log, "validation", flat, flat)

    def _log_row(
        self, path: Path, group: str, scalars: dict[str, Any], row: dict[str, Any]
    ) -> None:
        """Append ``row`` to the CSV ``path`` and ``scalars`` to TensorBoard as ``group/<name>``
        at the current env steps. An existing file keeps its columns (a missing figure stays
        empty, a new one is left out)."""
        new = not path.exists()
        fields = list(row)
        if not new:
            with open(path, newline="") as f:
                fields = next(csv.reader(f), fields)
        with open(path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)
        writer = self._tensorboard()
        if writer is not None:
            for k, v in scalars.items():
                writer.add_scalar(f"{group}/{k}", v, row.get("env_steps", self.env_steps))
            writer.flush()

    def _tensorboard(self) -> Any:
        if self._tb is None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:  # tensorboard not installed: the CSV log remains
                self._tb = False
            else:
                self._tb = SummaryWriter(str(self.out / "tb"))
        return self._tb or None

    # --------------------------------------------------------------------------- checkpoints
    def save_checkpoint(self) -> Path:
        """Write everything needed by ``--resume`` (atomically)."""
        self._next_checkpoint = self.clock() + self.cfg.checkpoint_every_s
        state = {
            "core": self.core.state_dict(),
            "elapsed": self.elapsed,
            "actor_steps": self.actor_steps,
            "best": self.best,
            "history": self.history,
        }
        path = self.out / CHECKPOINT
        write_checkpoint(path, state)
        return path

    def load_checkpoint(self) -> None:
        """Continue from the checkpoint in ``out``
        (:func:`~swarm.learn.checkpoint.checkpoint_file`)."""
        path = checkpoint_file(self.out)
        if path is None:
            raise FileNotFoundError(f"{self.out}: no checkpoint to resume from")
        state = read_checkpoint(path)
        self.core.load_state_dict(state["core"])
        self.wall_before = float(state["elapsed"])
        self.started = self.clock()
        self.actor_steps = dict(state["actor_steps"])
        self.best = state["best"]
        self.history = list(state["history"])

    def summary(self) -> dict[str, Any]:
        """What the run achieved, for ``out/summary.json`` and the console."""
        return {
            "model": self.cfg.model,
            "env_steps": self.env_steps,
            "updates": self.core.updates,
            "received": self.core.received,
            "wall_time_s": round(self.elapsed, 1),
            "best": self.best,
            "history": self.history,
        }

    def write_summary(self, **extra: Any) -> None:
        """:meth:`summary`, and ``extra`` (the learner process adds the batches its experience
        channel overwrote), to ``out/summary.json``."""
        text = json.dumps({**self.summary(), **extra}, indent=2)
        (self.out / "summary.json").write_text(text + "\n")

    def close(self) -> None:
        if self._tb:
            self._tb.close()


def _better(model: str, new: dict[str, Any], old: dict[str, Any]) -> bool:
    if model == "reach":

        def key(f: dict[str, Any]) -> tuple[float, float, float]:
            steps = f["mean_steps_to_reach"]
            return (f["success_rate"], -f["collision_rate"], -(steps if steps is not None else 1e9))

        return key(new) > key(old)
    return (new["collision_rate"], new["keep_error_mean_m"]) < (
        old["collision_rate"],
        old["keep_error_mean_m"],
    )
