"""``swarm bench security``: what the secure profile costs, and what fuzzing a live run does.

1. **Plain vs mTLS+ACL**: ``swarm up`` on plain TCP, then on the secure profile (a fresh one in
   ``out``), same seed, formation and duration, ``pairs`` times in turn: sense-to-command latency
   p50/p99 (followers and leader) and formation error of each run.
2. **Fuzzing**: ``swarm fuzz`` against a running simulated formation, a formation through the
   bridge and emulated Spheros, and a training run (each as ``swarm up``/``swarm train`` and
   ``swarm fuzz`` processes): payloads sent per key and case, the drops each process should have
   counted against what it counted, the processes that crashed, their memory growth, and the
   formation error under fuzzing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm.bus import Bus, Subscription
from swarm.config import BusConfig, ConfigError, opt
from swarm.launch.local import child_env
from swarm.launch.supervisor import rss_mib
from swarm.launch.up import UpConfig, run_up
from swarm.messages import Status
from swarm.runtime.fuzz import CASES
from swarm.security import make


@dataclass(frozen=True)
class SecurityBenchConfig:
    """swarm bench security: latency and formation error plain vs mTLS+ACL, and fuzzed runs."""

    followers: int = opt(3, "followers of every formation run")
    duration: float = opt(40.0, "length of each plain/secure formation run [s]")
    pairs: int = opt(2, "plain/secure pairs, run in turn; 0: skip them")
    seed: int = opt(0, "seed of the formation runs")
    fuzz_seconds: float = opt(10.0, "fuzzing of each fuzzed run [s]; 0: skip the fuzzed runs")
    fuzz_rate_hz: float = opt(150.0, "fuzz payloads per second")
    train: bool = opt(True, "also fuzz a short training run")
    port: int = opt(7471, "loopback port of the routers")
    out: str = opt("runs/bench", "directory of security.json and the runs")

    def __post_init__(self) -> None:
        if not 1 <= self.followers <= 50:
            raise ConfigError(f"--followers must be in 1..50, got {self.followers}")
        if not 0 <= self.pairs <= 20:
            raise ConfigError(f"--pairs must be in 0..20, got {self.pairs}")
        for name in ("duration", "fuzz_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"--{name.replace('_', '-')} must be positive, got {v}")
        if not (math.isfinite(self.fuzz_seconds) and self.fuzz_seconds >= 0):
            raise ConfigError(f"--fuzz-seconds must be >= 0, got {self.fuzz_seconds}")


def _figures(m: dict[str, Any]) -> dict[str, Any]:
    return {
        "ok": m.get("ok"),
        "problems": m.get("problems"),
        "formation_error_m": m.get("formation_error_m"),
        "collisions": m.get("collisions"),
        "latency_ms": m.get("latency_ms"),
        "leader_latency_ms": m.get("leader_latency_ms"),
        "missed_ticks": m.get("missed_ticks"),
        "ticks": m.get("ticks"),
        "dropped_messages": m.get("dropped_messages"),
    }


def run_pairs(
    cfg: SecurityBenchConfig, profile: Path, out: Path, stop: threading.Event
) -> list[dict[str, Any]]:
    """The plain/secure pairs of formation runs: one row of figures per run."""
    base = UpConfig(
        followers=cfg.followers,
        duration=cfg.duration,
        seed=cfg.seed,
        listen=f"tcp/127.0.0.1:{cfg.port}",
        quiet=True,
    )
    rows: list[dict[str, Any]] = []
    for i in range(cfg.pairs):
        for profile_name in ("plain", "secure"):
            if stop.is_set():
                return rows
            print(f"swarm bench security: pair {i + 1}, {profile_name} ...", file=sys.stderr)
            up = dataclasses.replace(
                base,
                out=str(out / f"up-{profile_name}-{i}"),
                secure=str(profile) if profile_name == "secure" else "",
            )
            rows.append({"profile": profile_name, "pair": i, **_figures(run_up(up, stop).metrics)})
    return rows


def _rss(pids: dict[str, int]) -> dict[str, float]:
    """Resident memory [MiB] of each process, NaN for one that is gone."""
    out = {}
    for name, pid in pids.items():
        mib = rss_mib(pid)
        out[name] = math.nan if mib is None else mib
    return out


def _wait_file(path: Path, proc: subprocess.Popen[bytes], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def fuzz_run(
    cfg: SecurityBenchConfig, kind: str, out: Path, port: int, serve_port: int | None = None
) -> dict[str, Any]:
    """One run of ``kind`` (``sim``, ``emulated`` or ``train``) fuzzed in its middle, its router
    on ``port`` (and, ``emulated``, the emulated Spheros on ``serve_port``, default port + 1)."""
    endpoint = f"tcp/127.0.0.1:{port}"
    run_dir = out / f"fuzz-{kind}"
    py = [sys.executable, "-m", "swarm"]
    if kind == "train":
        argv = [*py, "train", "--model", "reach", "--actors", "2", "--n-envs", "32"]
        argv += ["--learning-starts", "2000", "--eval-every-s", "3", "--eval-episodes", "20"]
        argv += ["--replay-capacity", "20000", "--minutes", "10"]  # until the drops are counted
        argv += ["--out", str(run_dir), "--listen", endpoint]
    else:
        argv = [*py, "up", "--followers", str(cfg.followers), "--quiet", "--seed", str(cfg.seed)]
        argv += ["--duration", f"{cfg.fuzz_seconds + 17:g}", "--out", str(run_dir)]
        argv += ["--listen", endpoint, "--robots", kind]
        if kind == "emulated":
            serve = serve_port if serve_port is not None else port + 1
            argv += ["--emulator-serve", f"127.0.0.1:{serve}"]
    run_dir.mkdir(parents=True, exist_ok=True)
    with (run_dir / "launcher.log").open("wb") as log:
        proc = subprocess.Popen(
            argv, stdout=log, stderr=subprocess.STDOUT, env=child_env(), start_new_session=True
        )
    result: dict[str, Any] = {"kind": kind}
    try:
        if not _wait_file(run_dir / "processes.json", proc, 120):
            result["error"] = f"the run never started: see {run_dir / 'launcher.log'}"
            return result
        pids: dict[str, int] = json.loads((run_dir / "processes.json").read_text())
        with contextlib.ExitStack() as stack:
            statuses = None
            if kind == "train":  # a training run's drops: from its processes' statuses
                observer = stack.enter_context(
                    Bus(BusConfig(connect=(endpoint,)), "inspect", "bench")
                )
                statuses = observer.subscribe(observer.keys.status(), Status)
            report = _fuzz_halves(cfg, endpoint, run_dir, pids, result)
            if report is None:
                return result
            if statuses is not None:
                result["counted_drops"] = _status_drops(statuses, report["expected_drops"])
                os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C: the learner exports and leaves
        rc = proc.wait(timeout=300 if kind == "train" else cfg.fuzz_seconds + 120)
        result["returncode"] = rc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if kind != "train":
        m = json.loads((run_dir / "metrics.json").read_text())
        result.update(_figures(m))
        result["counted_drops"] = {
            p: m["dropped_by_process"].get(p) for p in result["expected_drops"]
        }
        result["crashed"] = sorted(
            n for n, e in m["processes"].items() if e.get("unexpected") or e["returncode"] != 0
        )
        result["cmd_refused"] = m.get("cmd_refused")
    else:
        summary = json.loads((run_dir / "summary.json").read_text())
        result["env_steps"] = summary.get("env_steps")
        result["crashed"] = [] if rc == 0 else ["swarm train exited " + str(rc)]
    return result


def _fuzz_halves(
    cfg: SecurityBenchConfig,
    endpoint: str,
    run_dir: Path,
    pids: dict[str, int],
    result: dict[str, Any],
) -> dict[str, Any] | None:
    """``swarm fuzz`` twice, ``cfg.fuzz_seconds / 2`` each, 3 s into the run, each process's
    memory read before and after each half (memory that stops growing is bounded); fills
    ``result`` and returns the merged report, None (and ``result["error"]``) if one failed."""
    time.sleep(3.0)
    rss = [_rss(pids)]
    reports = []
    for half in (1, 2):
        report_path = run_dir / f"fuzz-{half}.json"
        argv = [sys.executable, "-m", "swarm", "fuzz", "--connect", endpoint]
        argv += ["--duration", f"{cfg.fuzz_seconds / 2:g}", "--rate-hz", f"{cfg.fuzz_rate_hz:g}"]
        argv += ["--seed", str(cfg.seed + half), "--report", str(report_path)]
        fz = subprocess.run(
            argv, capture_output=True, text=True, timeout=cfg.fuzz_seconds + 60, env=child_env()
        )
        if fz.returncode != 0:
            result["error"] = f"swarm fuzz failed: {fz.stderr.strip()[-500:]}"
            return None
        reports.append(json.loads(report_path.read_text()))
        rss.append(_rss(pids))
    report = _merge(reports)
    result["rss_growth_mib"] = {n: rss[2][n] - rss[0][n] for n in pids}
    result["rss_growth_second_half_mib"] = {n: rss[2][n] - rss[1][n] for n in pids}
    result["sent"] = report["sent"]
    result["sent_total"] = report["sent_total"]
    result["expected_drops"] = report["expected_drops"]
    return report


def _merge(reports: list[dict[str, Any]]) -> dict[str, Any]:
    """One fuzz report of several: payloads and expected drops added up."""
    sent: dict[str, dict[str, int]] = {}
    expected: dict[str, int] = {}
    for r in reports:
        for key, cases in r["sent"].items():
            row = sent.setdefault(key, {})
            for case, n in cases.items():
                row[case] = row.get(case, 0) + n
        for proc, n in r["expected_drops"].items():
            expected[proc] = expected.get(proc, 0) + n
    return {
        "sent": sent,
        "sent_total": sum(r["sent_total"] for r in reports),
        "expected_drops": expected,
    }


def _status_drops(statuses: Subscription[Status], expected: dict[str, int]) -> dict[str, int]:
    """Each learner's and actor's newest ``dropped`` counter, waiting (30 s at most) until
    they reach ``expected`` (statuses come about once a second; a learner on a loaded machine
    may decode its backlog of experience for seconds)."""
    wanted = {p for p in expected if p.split("/", 1)[0] in ("learner", "actor")}
    newest: dict[str, int] = {}
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and any(newest.get(p) != expected[p] for p in wanted):
        for _, st in statuses.drain():
            newest[f"{st.role}/{st.id}"] = int(st.counters.get("dropped", 0))
        time.sleep(0.2)
    return {p: newest.get(p, 0) for p in sorted(wanted)}


def run_security_bench(
    cfg: SecurityBenchConfig, stop: threading.Event | None = None
) -> dict[str, Any]:
    """Both parts of the module's doc; the summary, also in ``cfg.out/security.json``."""
    stop = stop if stop is not None else threading.Event()
    out = Path(cfg.out) / "security"
    out.mkdir(parents=True, exist_ok=True)
    profile = out / "profile"
    make.init(profile, make.default_identities(followers=cfg.followers), force=True)
    summary: dict[str, Any] = {"bench": "security", "config": dataclasses.asdict(cfg)}
    rows = run_pairs(cfg, profile, out, stop)
    summary["pairs"] = rows
    summary["p99_delta_ms"] = _p99_delta(rows)
    fuzzed = []
    if cfg.fuzz_seconds > 0:
        kinds = ["sim", "emulated", *(["train"] if cfg.train else [])]
        for i, kind in enumerate(kinds):
            if stop.is_set():
                break
            print(f"swarm bench security: fuzzing a {kind} run ...", file=sys.stderr)
            fuzzed.append(fuzz_run(cfg, kind, out, cfg.port + 10 + 2 * i))
    summary["fuzz"] = fuzzed
    (Path(cfg.out) / "security.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _p99_delta(rows: list[dict[str, Any]]) -> float | None:
    """Mean over pairs of (secure p99 - plain p99) of the followers' latency [ms]."""
    deltas = []
    for plain, secure in zip(rows[0::2], rows[1::2], strict=False):
        a = (plain.get("latency_ms") or {}).get("p99")
        b = (secure.get("latency_ms") or {}).get("p99")
        if a is not None and b is not None:
            deltas.append(b - a)
    return sum(deltas) / len(deltas) if deltas else None


def security_table(summary: dict[str, Any]) -> str:
    """The summary as the Markdown tables of docs/security.md."""

    def f(x: Any, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    lines = [
        "| run | profile | latency p50 [ms] | p99 [ms] | leader p99 [ms] | error mean [m] "
        "| error p95 [m] | collisions | ok |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary["pairs"]:
        lat, lead = r["latency_ms"] or {}, r["leader_latency_ms"] or {}
        err = r["formation_error_m"] or {}
        lines.append(
            f"| {r['pair'] + 1} | {r['profile']} | {f(lat.get('p50'), '.1f')} "
            f"| {f(lat.get('p99'), '.1f')} | {f(lead.get('p99'), '.1f')} "
            f"| {f(err.get('mean'), '.4f')} | {f(err.get('p95'), '.4f')} | {r['collisions']} "
            f"| {r['ok']} |"
        )
    lines.append(
        f"\nsecure - plain follower p99, mean over pairs: "
        f"{f(summary.get('p99_delta_ms'), '+.1f')} ms"
    )
    for r in summary.get("fuzz", []):
        lines += ["", f"Fuzzed {r['kind']} run:"]
        if "error" in r:
            lines.append(f"error: {r['error']}")
            continue
        lines += [
            "",
            "| key | " + " | ".join(_CASE_HEADS) + " | total |",
            "|---|" + "---|" * (len(_CASE_HEADS) + 1),
        ]
        for key, cases in sorted(r["sent"].items()):
            row = [str(cases.get(c, 0)) for c in CASES]
            lines.append(
                f"| `{key.split('/', 2)[2]}` | " + " | ".join(row) + f" | {sum(cases.values())} |"
            )
        exp, got = r["expected_drops"], r.get("counted_drops")
        if r["kind"] == "train" and got is not None:
            exp = {p: n for p, n in exp.items() if p in got}
        lines.append("")
        lines.append(
            f"sent {r['sent_total']}; crashed: {', '.join(r['crashed']) or 'none'}; largest "
            f"memory growth {max(r['rss_growth_mib'].values()):.1f} MiB, of which "
            f"{max(r['rss_growth_second_half_mib'].values()):.1f} MiB in the second half"
        )
        if got is not None:
            counts = ", ".join(f"{p} {got.get(p)}/{exp[p]}" for p in sorted(exp))
            lines.append(f"drops counted as expected: {got == exp} ({counts})")
        if r["kind"] != "train":
            err = r["formation_error_m"] or {}
            lines.append(
                f"formation error mean {f(err.get('mean'), '.4f')} m, collisions "
                f"{r['collisions']}, ok {r['ok']}"
            )
    return "\n".join(lines)


_CASE_HEADS = (
    "bytes",
    "trunc",
    "over",
    "type",
    "nan",
    "deep",
    "huge",
    "future",
    "past",
    "unknown",
    "misaddr",
    "version",
    "family",
)
"""Short column heads of :data:`swarm.runtime.fuzz.CASES`, in order."""
