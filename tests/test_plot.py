"""swarm plot on a training run's directory: the validation rows drawn, bad input one line."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import matplotlib.image
import numpy as np
import pytest

from swarm.cli import main


def _scalars(run: Path, rows: list[dict[str, float]]) -> None:
    run.mkdir(parents=True, exist_ok=True)
    fields = ["time_s", "env_steps", "updates", "success_rate", "collision_rate"]
    with open(run / "scalars.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def test_a_training_run_is_drawn(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "train"
    _scalars(
        run,
        [
            {
                "time_s": 30.0 * k,
                "env_steps": 50_000 * k,
                "updates": 400 * k,
                "success_rate": min(0.98, 0.2 * k),
                "collision_rate": 0.05 / (k + 1),
            }
            for k in range(1, 8)
        ],
    )
    assert main(["plot", str(run)]) == 0
    out = run / "training.png"
    assert capsys.readouterr().out.strip() == str(out)
    image = matplotlib.image.imread(out)
    assert image.shape[1] > 800 and image[..., :3].std() > 0.05
    other = tmp_path / "elsewhere.png"
    assert main(["plot", str(run), "--output", str(other)]) == 0 and other.exists()


def test_bad_run_directories_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty-train"
    _scalars(empty, [])
    assert main(["plot", str(empty)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no validation row" in err, err
    assert main(["plot", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "not a run directory" in err, err


def test_training_rows_add_the_loss_panel(tmp_path: Path) -> None:
    run = tmp_path / "train"
    _scalars(run, [{"time_s": 60.0, "env_steps": 1e5, "updates": 900.0, "success_rate": 0.5}])
    fields = ["time_s", "env_steps", "updates", "replay_size", "window_updates", "loss"]
    fields += ["q_mean", "env_steps_per_s", "updates_per_s"]
    with open(run / "train.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        for k in range(1, 13):
            w.writerow([5 * k, 8000 * k, 75 * k, 8000 * k, 75, 1.0 / k, 0.1 * k, 1600, 15])
        w.writerow([65, 104000, 975, 104000, 0, "nan", "nan", 1600, 15])  # no update in it
    two = tmp_path / "two.png"
    assert main(["plot", str(tmp_path / "train"), "--output", str(tmp_path / "three.png")]) == 0
    (run / "train.csv").rename(run / "train.csv.off")
    assert main(["plot", str(run), "--output", str(two)]) == 0
    wide = matplotlib.image.imread(tmp_path / "three.png").shape[1]
    assert wide > 1.4 * matplotlib.image.imread(two).shape[1]


def test_a_run_is_animated(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    from PIL import Image

    from swarm import formations
    from swarm.metrics import Recording

    run = tmp_path / "up"
    run.mkdir()
    form = formations.builtin("line", 2)
    rows = [
        (k / 20, robot, 1.0 + 0.2 * i + 0.01 * k, 1.0)
        for k in range(60)  # 3 s at 20 Hz
        for i, robot in enumerate(("leader", *form.ids))
    ]
    Recording.from_rows(rows, ("leader", *form.ids)).save(run / "truth.npz")
    (run / "formation.json").write_text(json.dumps(formations.to_dict(form)))
    arena = {"arena_width": 2.5, "arena_height": 2.0, "obstacles": "0.5,0.5,0.1"}
    (run / "metrics.json").write_text(json.dumps({"config": {"arena": arena}}))
    assert main(["plot", str(run), "--animate"]) == 0
    out = run / "run.gif"
    assert capsys.readouterr().out.strip() == str(out)
    with Image.open(out) as gif:
        assert gif.n_frames == 30  # 10 frames per second of run
        first = np.asarray(gif.convert("L"))
        gif.seek(gif.n_frames - 1)
        last = np.asarray(gif.convert("L"))
    assert (first != last).any()  # the robots moved
    mp4 = tmp_path / "run.mp4"
    assert main(["plot", str(run), "--animate", "--output", str(mp4)]) == 0
    capsys.readouterr()
    video = cv2.VideoCapture(str(mp4))
    frames = []
    while (got := video.read())[0]:
        frames.append(got[1])
    video.release()
    assert len(frames) == 30 and frames[0].shape[0] > 200
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 50  # they moved
    assert main(["plot", str(run), "--animate", "--output", str(tmp_path / "x.avi")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "--output" in err and ".mp4" in err, err


def _up_run(run: Path, reach: dict[str, float | None], start: float | None) -> None:
    import json

    from swarm import formations
    from swarm.metrics import Recording

    run.mkdir()
    form = formations.builtin("line", 2)
    rows = [
        (k / 20, robot, 1.0 + 0.2 * i + 0.01 * k, 1.0)
        for k in range(60)
        for i, robot in enumerate(("leader", *form.ids))
    ]
    Recording.from_rows(rows, ("leader", *form.ids)).save(run / "truth.npz")
    (run / "formation.json").write_text(json.dumps(formations.to_dict(form)))
    metrics = {"config": {}, "reach_time_s": reach, "start_sim_time_s": start}
    (run / "metrics.json").write_text(json.dumps(metrics))


def test_a_run_marks_its_reach_times(tmp_path: Path) -> None:
    """The same run drawn with and without its reach times and start differs (the marks)."""
    _up_run(tmp_path / "a", {"f1": 0.5, "f2": None}, 1.0)
    _up_run(tmp_path / "b", {}, None)
    for name in ("a", "b"):
        assert main(["plot", str(tmp_path / name)]) == 0
    marked = matplotlib.image.imread(tmp_path / "a" / "run.png")
    plain = matplotlib.image.imread(tmp_path / "b" / "run.png")
    assert marked.shape == plain.shape and (marked != plain).any()


def test_a_fault_report_is_drawn(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    rows = [
        {
            "fault": "kill:follower",
            "ok": True,
            "noticed_s": 0.1,
            "stop_s": {"f1": 0.3},
            "moving_again_s": {"f1": 1.2},
        },
        {
            "fault": "freeze:tracker",
            "ok": False,
            "noticed_s": 0.2,
            "stop_s": {"f1": 0.4, "f2": 0.9, "f3": None},
            "moving_again_s": {"f1": 2.0, "f2": None},
        },
        {"fault": "oversize:cmd", "ok": True, "noticed_s": None, "stop_s": {}},
    ]
    run = tmp_path / "chaos"
    run.mkdir()
    (run / "chaos.json").write_text(json.dumps({"config": {}, "faults": rows}))
    assert main(["plot", str(run)]) == 0
    out = run / "faults.png"
    assert capsys.readouterr().out.strip() == str(out)
    image = matplotlib.image.imread(out)
    assert image.shape[1] > 800 and image[..., :3].std() > 0.05
    red = (image[..., 0] > 0.7) & (image[..., 1] < 0.5) & (image[..., 2] < 0.5)
    assert red.sum() > 50  # the failed fault's bars
    (run / "chaos.json").write_text(json.dumps({"config": {}, "faults": []}))
    assert main(["plot", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "no fault" in err, err
