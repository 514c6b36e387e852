"""Each episode of a reach suite, for paired comparisons between policies.

Two policies evaluated on the same suite (``swarm eval --suite reach --seed S --episodes N``)
meet identical episode starts, so their outcomes can be paired episode by episode: which
failures one policy shares with the other, and which the other solved. ``swarm eval
--episodes-out FILE.csv`` writes a run's table (:meth:`ReachEpisodes.write_csv`), and
``--paired-with A.csv,B.csv`` compares the run with earlier ones (:func:`paired_figures`).

CSV columns: ``episode`` (0-based), ``start_distance_m`` (initial follower-to-target
distance [m]), ``outcome`` (``success``, ``collision`` or ``timeout``), ``steps`` (control
steps until the episode ended), ``closest_m`` (closest approach to the target [m]),
``reachable`` (1 unless not even a robot knowing the leader's future could have reached the
target in time: :func:`swarm.learn.evaluate.run_reach`), ``foresight_step`` (with ``swarm
eval --foresight``, for each time-out: the first step at which a robot that knew the leader's
future, going round the bodies, could have reached the target, -1 if at none; empty for the
other episodes, and in tables written without ``--foresight``). Tables written before
``foresight_step`` are read as well.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from swarm.config import ConfigError

OUTCOMES = ("success", "collision", "timeout")
"""Outcome names, indexed by outcome code - 1 (the code 0 is a running episode)."""

UNKNOWN = -2
"""``foresight_step`` of an episode for which it was not computed (an empty CSV cell)."""

COLUMNS = (
    "episode",
    "start_distance_m",
    "outcome",
    "steps",
    "closest_m",
    "reachable",
    "foresight_step",
)
"""The CSV header of :meth:`ReachEpisodes.write_csv` (tables without the last column, from
before it, are read too)."""


@dataclass(frozen=True)
class ReachEpisodes:
    """One row per episode of a reach suite (arrays of equal length)."""

    start_m: NDArray[np.float64]
    """Initial distance from the follower to its target [m]."""
    outcome: NDArray[np.int8]
    """1 success, 2 collision, 3 timeout."""
    steps: NDArray[np.int64]
    """Control steps until the episode ended [-]."""
    closest_m: NDArray[np.float64]
    """Closest approach to the target over the episode [m]."""
    reachable: NDArray[np.bool_]
    """False where not even a robot knowing the leader's future could have reached in time."""
    foresight_step: NDArray[np.int64]
    """Time-outs: the first step at which a robot knowing the leader's future, round the
    bodies, could have reached the target (:mod:`swarm.learn.foresight`); -1 where at none;
    :data:`UNKNOWN` for the other episodes and where not computed [steps]."""

    def __len__(self) -> int:
        return len(self.outcome)

    @property
    def failed(self) -> NDArray[np.bool_]:
        """Episodes that did not succeed."""
        out: NDArray[np.bool_] = self.outcome != 1
        return out

    def write_csv(self, path: Path) -> None:
        """Write the table with the header :data:`COLUMNS`; the parent directory is made."""
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for i in range(len(self)):
                w.writerow(
                    (
                        i,
                        f"{self.start_m[i]:.6f}",
                        OUTCOMES[int(self.outcome[i]) - 1],
                        int(self.steps[i]),
                        f"{self.closest_m[i]:.6f}",
                        int(bool(self.reachable[i])),
                        "" if self.foresight_step[i] == UNKNOWN else int(self.foresight_step[i]),
                    )
                )

    @staticmethod
    def read_csv(path: Path) -> ReachEpisodes:
        """Read a table written by :meth:`write_csv`; a ``ConfigError`` naming the file if it
        is missing or not such a table."""
        try:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
        except OSError as exc:
            raise ConfigError(f"--paired-with {path}: {exc.strerror or exc}") from None
        try:
            if not rows or tuple(rows[0]) not in (COLUMNS, COLUMNS[:-1]):
                raise ValueError(f"not an episodes table (header {','.join(COLUMNS)})")
            if [int(r["episode"]) for r in rows] != list(range(len(rows))):
                raise ValueError("episodes not numbered 0, 1, ...")
            bad = sorted({r["outcome"] for r in rows} - set(OUTCOMES))
            if bad:
                raise ValueError(f"unknown outcome {bad[0]!r}")
            table = ReachEpisodes(
                start_m=np.array([float(r["start_distance_m"]) for r in rows]),
                outcome=np.array([OUTCOMES.index(r["outcome"]) + 1 for r in rows], np.int8),
                steps=np.array([int(r["steps"]) for r in rows], np.int64),
                closest_m=np.array([float(r["closest_m"]) for r in rows]),
                reachable=np.array([r["reachable"] == "1" for r in rows]),
                foresight_step=np.array(
                    [int(r.get("foresight_step") or UNKNOWN) for r in rows], np.int64
                ),
            )
            if not np.isfinite(table.start_m).all():
                raise ValueError("a start distance is not finite")
        except (ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"--paired-with {path}: {exc}") from None
        return table


def paired_figures(this: ReachEpisodes, others: dict[str, ReachEpisodes]) -> dict[str, float]:
    """This run's failures against those of other runs on the same episodes.

    ``others``: name (the CSV path) -> table. Every table must hold the same episodes: the same
    count and the same start distances (to 1 um), else ``ConfigError`` naming the file.

    Returns rates over the episodes: ``failed_by_all_rate`` (failed here and in every other
    run), ``failed_here_solved_elsewhere_rate`` (failed here, succeeded in at least one other)
    and ``solved_here_failed_elsewhere_rate`` (succeeded here, failed in at least one other).
    ``1 - failed_by_all_rate`` is the success of the best choice among the runs, episode by
    episode: what a policy that did as well as the best of them everywhere would score.
    """
    if not others:
        raise ValueError("paired_figures needs at least one other run")
    for name, other in others.items():
        same = len(other) == len(this) and bool(
            np.allclose(this.start_m, other.start_m, rtol=0.0, atol=1e-6)
        )
        if not same:
            raise ConfigError(
                f"--paired-with {name}: not the same episodes as this run (the suite, --seed "
                "and --episodes must match)"
            )
    failed_elsewhere = np.stack([o.failed for o in others.values()])
    failed_by_all_others = failed_elsewhere.all(axis=0)
    n = len(this)
    return {
        "failed_by_all_rate": float((this.failed & failed_by_all_others).sum() / n),
        "failed_here_solved_elsewhere_rate": float((this.failed & ~failed_by_all_others).sum() / n),
        "solved_here_failed_elsewhere_rate": float(
            (~this.failed & failed_elsewhere.any(axis=0)).sum() / n
        ),
    }
