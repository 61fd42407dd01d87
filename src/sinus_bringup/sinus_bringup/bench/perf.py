"""Speed of the teleoperation loop against its floors: DDS, the graph, the cores.

    ./env.sh python -m sinus_bringup.benchmark perf --out DIR [--ring-laps N]
        [--lockstep-duration S] [--realtime-duration S] [--realtime-rate HZ]
        [--core-steps N] [--fuzzy-calls N] [--skfuzzy-calls N]
        [--skip ring|lockstep|realtime|core|fuzzy ...]
    (make bench-perf: the defaults, into bags/bench/perf)

Measures, in this order, and writes DIR/perf.json and DIR/perf.md:

1. `ring_floor_steps_per_s`: five bare rclpy processes in a ring, each subscribing to
   the previous one's topic and republishing what it receives: the slave's 4-joint
   `sensor_msgs/JointState` (stamp, names, position, velocity, effort) with the graph's
   stream QoS. Laps per second over `--ring-laps` laps after a warm-up, each process
   spinning the executor the graph's nodes spin (`node_support.make_executor`; the other
   executor is measured too, `ring_by_executor`). A lock-step cycle passes the state
   over five hops (plant, bridge, diagnosis, controller, bridge, plant), so this is
   what the graph cannot beat on this machine.
2. `lockstep_steps_per_s`: the whole graph (recorder included) in lock-step with the
   adaptive fuzzy OFLC and the T-S fuzzy RFLO, steps per second of wall time while it
   steps (start-up excluded: the rate between the first and the last progress count
   the recorder wrote while stepping), and `lockstep_ratio` = that / the ring floor.
3. `realtime`: the whole graph in real time (`--realtime-rate`, 1 kHz) for
   `--realtime-duration` seconds with the recorder on. Each state on /slave/measured_js
   is paired with the command on /slave/servo_jf that carries its stamp (the controller
   stamps its answer with the state's stamp). Latency = the recorder's receive time of
   the command minus its receive time of the state (both bag log times, the recorder's
   system clock in real time): how long after the state went past on the wire the
   answer went past, the recorder's own queueing largely common to both. A state is
   answered on time when its command came within one period of it; unanswered states
   count as late. Also: the plant's stamp (its sample time, the same system clock) to
   the command's receipt, the plant's achieved rate, messages lost (summary.json) and
   each node process's CPU time (utime + stime from /proc) over the run.
4. `core_step_us`: median wall time of one diagnosis core step (T-S fuzzy RFLO on the
   shipped fuzzy ARX-Laguerre model, built as the node builds it) plus one adaptive
   fuzzy OFLC step, four joints, in-process, on a closed loop with the simulated plant
   (the plant's step not timed): the inputs the graph gives the two nodes. Also their
   CPU time (`core_step_cpu_us`), which waiting for a core on a busy machine leaves out.
5. `fuzzy_speedup_vs_skfuzzy`: Table 4's Mamdani system in `sinus_fdi_observer.fuzzy`
   against the same system built with scikit-fuzzy (test-only dependency), on the same
   inputs (samples of skfuzzy's antecedent universe, where its fuzzification is exact),
   the outputs checked equal within 5e-5 of the output range. Per single evaluation and
   per evaluation of the four joints at once (one control step, the headline).

Timings depend on the machine and on what else runs on it: perf.json records the
machine's load average before and after each measurement (the graph's own six processes
raise it by 3-5 on two cores). The nodes spin the executor $SINUS_ROS_EXECUTOR names
(`sinus_common.node.make_executor`; set it for the whole benchmark). The runs
of 2 and 3 go to DIR/runs/ and are made afresh every time (a measurement is never
reused).

Targets (reported, never asserted): lockstep_ratio >= 0.8; real time at 1 kHz on time
>= 0.995 with p99 latency < 1 ms and nothing lost; core_step_us <= 50;
fuzzy_speedup_vs_skfuzzy >= 100.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import shutil
import signal
import statistics
import sys
import threading
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from sinus_bringup.reports.cells import cell
from sinus_bringup.run.graph import LAYOUTS
from sinus_fdi_observer.fuzzy_reference import ANTECEDENT_SAMPLES, skfuzzy_system

FloatArray = npt.NDArray[np.float64]

RING_SIZE = 5
RING_TOPIC = "/perf/ring_{index}"
#: Outputs of the two fuzzy engines agree within this fraction of the output range
#: (test_fuzzy.py's tolerance for generic inputs: the engines' centroid discretisations
#: differ by up to ~1e-5 of the range where a clip level meets no output sample).
FUZZY_TOLERANCE = 5e-5
SECTIONS = ("ring", "lockstep", "realtime", "ftc", "core", "fuzzy", "batch")
#: The FDI and FTC benchmarks' matrix, as the batch section runs it.
BATCH_SCENARIOS = ("normal", "actuator", "sensor", "actuator_sensor")
BATCH_CONTROLLERS = ("flc", "oflc", "adaptive")

#: The real-time FTC check (issue 14): this scenario under the adaptive law.
FTC_SCENARIO = "actuator_sensor"
FTC_TIP_RATIO = 1.5  # real-time tip error mean / lock-step's, at most
#: Real time holds at 500 Hz when on time >= this, latency p99 <= this, nothing lost.
HOLD_ON_TIME, HOLD_P99_MS = 0.99, 2.0

#: The headline figures (dotted paths into perf.json) and their targets (None: none).
FIGURES: dict[str, tuple[str, float] | None] = {
    "ring_floor_steps_per_s": None,
    "layouts.per-node.lockstep.steps_per_s": (">=", 500.0),
    "layouts.per-node.lockstep.ratio": (">=", 0.8),
    "layouts.composed.lockstep.steps_per_s": (">=", 2000.0),
    "layouts.per-node.realtime.500.on_time_fraction": (">=", HOLD_ON_TIME),
    "layouts.per-node.realtime.500.latency_ms.p99": ("<=", HOLD_P99_MS),
    "layouts.per-node.realtime.500.lost": ("==", 0),
    "layouts.composed.realtime.500.on_time_fraction": (">=", HOLD_ON_TIME),
    "layouts.composed.realtime.500.latency_ms.p99": ("<=", HOLD_P99_MS),
    "layouts.composed.realtime.500.lost": ("==", 0),
    "layouts.composed.realtime.1000.on_time_fraction": (">=", 0.995),
    "layouts.composed.realtime.1000.latency_ms.p99": ("<", 1.0),
    "layouts.composed.realtime.1000.lost": ("==", 0),
    "layouts.per-node.realtime.1000.on_time_fraction": None,
    "layouts.per-node.ftc_check.tip_ratio": ("<=", FTC_TIP_RATIO),
    "layouts.per-node.ftc_check.faults_as_lockstep": ("==", 1),
    "layouts.composed.ftc_check.tip_ratio": ("<=", FTC_TIP_RATIO),
    "layouts.composed.ftc_check.faults_as_lockstep": ("==", 1),
    # issue 14 is resolved when this lists a layout
    "realtime_500_holds_in": None,
    "core_step_us": ("<=", 50.0),
    "core.core_step_cpu_us": None,
    "plant_step_us": ("<=", 100.0),
    "fuzzy_speedup_vs_skfuzzy": (">=", 100.0),
    "fuzzy.single.speedup": None,
    "batch.batch_matrix_wall_s": ("<=", 60.0),
    "batch.batch_matches_ros": ("==", 1),
}


# --- pure parts: latency, on-time, progress rate, agreement ---------------------------


def rate_from_progress(samples: Sequence[tuple[int, int]], final: int) -> float | None:
    """Steps per second from (wall time ns, step count) samples of a lock-step run.

    Only samples strictly between the start (count 0) and the end (count `final`) are
    used, so neither the start-up nor the stop is in the rate: (last count - first count)
    / (last time - first time) over the distinct samples. None with fewer than two.
    """
    inner = sorted({(t, c) for t, c in samples if 0 < c < final})
    if len(inner) < 2 or inner[-1][0] <= inner[0][0] or inner[-1][1] <= inner[0][1]:
        return None
    (t0, c0), (t1, c1) = inner[0], inner[-1]
    return (c1 - c0) / ((t1 - t0) * 1e-9)


def outputs_agree(
    ours: npt.ArrayLike, theirs: npt.ArrayLike, output_range: float, tolerance: float
) -> tuple[bool, float]:
    """(all within `tolerance` x `output_range`, the largest difference / output_range).

    Shapes must match; a NaN on either side is a disagreement.
    """
    a = np.asarray(ours, dtype=np.float64)
    b = np.asarray(theirs, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"fuzzy outputs: shapes differ, {a.shape} and {b.shape}")
    if a.size == 0:
        return True, 0.0
    diff = np.abs(a - b) / output_range
    worst = float(np.max(diff)) if np.all(np.isfinite(diff)) else math.inf
    return worst <= tolerance, worst


def target_met(value: Any, op: str, bound: float) -> bool | None:
    """Whether `value op bound` holds; None when there is no value."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return None
    v = float(value)
    if op == ">=":
        return v >= bound
    if op == "<=":
        return v <= bound
    if op == "<":
        return v < bound
    if op == "==":
        return v == bound
    raise ValueError(f"unknown comparison {op}")


def lookup(report: Mapping[str, Any], dotted: str) -> Any:
    """report["a"]["b"] for "a.b", None when any part is missing."""
    node: Any = report
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def cpu_seconds(pid: int) -> float | None:
    """utime + stime of a process (all its threads) [s], None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    # Fields after the name: state is field 3, utime 14 and stime 15 (proc(5)).
    ticks = int(fields[11]) + int(fields[12])
    return ticks / os.sysconf("SC_CLK_TCK")


def _load() -> float:
    return os.getloadavg()[0]


def _executors() -> tuple[str, ...]:
    """The executors a node can spin, the one the graph's nodes spin here first."""
    from sinus_common.node import EXECUTOR_ENV, EXECUTORS

    nodes = os.environ.get(EXECUTOR_ENV) or EXECUTORS[0]
    return (nodes, *(k for k in EXECUTORS if k != nodes))


# --- 1. the ring floor ----------------------------------------------------------------


def _ring_message() -> Any:
    from sinus_common.conversions import joint_state

    return joint_state(
        0,
        np.array([0.002, 0.0, 0.05, 0.9]),
        np.array([1e-4, 2e-3, -3e-3, 0.0]),
        np.array([1e-4, 2e-5, 3e-5, -1e-5]),
    )


def lap_report(lap_ns: Sequence[int], warmup: int, laps: int) -> dict[str, Any]:
    """The ring's timing: `laps` laps after `warmup`, from the lap times [ns] of process 0."""
    timed = np.diff(np.asarray(lap_ns[warmup : warmup + laps + 1], dtype=np.int64))
    seconds = float(timed.sum()) * 1e-9
    return {
        "laps": laps,
        "warmup_laps": warmup,
        "seconds": seconds,
        "laps_per_s": laps / seconds,
        "lap_ms": {
            "p50": float(np.percentile(timed, 50)) * 1e-6,
            "p99": float(np.percentile(timed, 99)) * 1e-6,
            "max": float(timed.max()) * 1e-6,
        },
    }


def ring_node(index: int, laps: int, warmup: int, result: Path | None, executor_kind: str) -> int:
    """One process of the ring: republish what comes in; process 0 also times the laps.

    Process 0 waits until every ring topic has its publisher and subscriber, sends the
    message, and counts a lap each time it comes back; after `warmup` laps it times
    `laps` more and writes {"laps", "seconds", "laps_per_s", "lap_ms"} to `result`.
    The others run until SIGINT or SIGTERM. Each spins the executor the graph's nodes
    spin (`node_support.make_executor`, `executor_kind`).
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState

    from sinus_common import contract
    from sinus_common.node import make_executor

    stop = threading.Event()

    def request_stop(_signum: int, _frame: object) -> None:
        stop.set()

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node = rclpy.create_node(f"ring_{index}")
    publisher = node.create_publisher(
        JointState, RING_TOPIC.format(index=index), contract.qos_profile(contract.STREAM)
    )
    previous = RING_TOPIC.format(index=(index - 1) % RING_SIZE)
    lap_ns: list[int] = []

    if index == 0:

        def on_message(msg: JointState) -> None:
            lap_ns.append(time.perf_counter_ns())
            if len(lap_ns) <= warmup + laps:
                publisher.publish(msg)
            else:
                stop.set()

    else:

        def on_message(msg: JointState) -> None:
            publisher.publish(msg)

    node.create_subscription(
        JointState, previous, on_message, contract.qos_profile(contract.STREAM)
    )
    executor = make_executor(executor_kind)
    executor.add_node(node)
    try:
        if index == 0:
            topics = [RING_TOPIC.format(index=i) for i in range(RING_SIZE)]
            deadline = time.monotonic() + 60.0
            while not stop.is_set() and not all(
                node.count_publishers(t) >= 1 and node.count_subscribers(t) >= 1 for t in topics
            ):
                if time.monotonic() > deadline:
                    print("ring: not connected within 60 s", flush=True)
                    return 1
                executor.spin_once(timeout_sec=0.05)
            lap_ns.append(time.perf_counter_ns())
            publisher.publish(_ring_message())
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        if index == 0 and result is not None and len(lap_ns) > warmup + laps:
            result.write_text(json.dumps(lap_report(lap_ns, warmup, laps), indent=2) + "\n")
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def measure_ring(
    work: Path, laps: int, executor_kind: str, warmup: int | None = None
) -> dict[str, Any]:
    """Five ring processes in a domain of their own; laps per second (see `ring_node`)."""
    from sinus_bringup.run.processes import (
        NodeProcess,
        OrchestrationError,
        isolated_domain,
        ros_environment,
    )

    warm = warmup if warmup is not None else max(20, laps // 10)
    if work.exists():
        shutil.rmtree(work)
    (work / "logs").mkdir(parents=True)
    result = work / "ring.json"
    load_before = _load()
    procs: list[NodeProcess] = []
    with isolated_domain() as domain:
        env = ros_environment(domain)
        try:
            for i in reversed(range(RING_SIZE)):  # the leader last: the others are there
                command = [
                    sys.executable,
                    "-m",
                    "sinus_bringup.bench.perf",
                    "ring-node",
                    "--index",
                    str(i),
                    "--laps",
                    str(laps),
                    "--warmup",
                    str(warm),
                    "--executor",
                    executor_kind,
                ]
                if i == 0:
                    command += ["--result", str(result)]
                proc = NodeProcess(f"ring_{i}", command, work / "logs" / f"ring_{i}.log", env)
                proc.start()
                procs.append(proc)
            leader = procs[-1]
            code = leader.wait(120.0 + laps * 0.05)
            if code != 0 or not result.is_file():
                raise OrchestrationError(
                    f"ring leader exited with {code}; its log ends:\n{leader.log_tail()}"
                )
            for proc in procs[:-1]:
                proc.interrupt()
            for proc in procs[:-1]:
                proc.wait(10.0)
        finally:
            for proc in procs:
                proc.kill()
    data = dict(json.loads(result.read_text()))
    data.update(
        processes=RING_SIZE,
        executor=executor_kind,
        message="sensor_msgs/JointState, 4 joints, position/velocity/effort",
        qos="sinus_common.contract.STREAM (reliable, transient-local, depth 1000)",
        ros_domain_id=domain,
        load_1min_before=load_before,
        load_1min_after=_load(),
    )
    return data


# --- 2 and 3. the graph, lock-step and real time ---------------------------------------


def _measured_run_class() -> type:
    """scenario.Run with the stepping phase timed and each node's CPU time sampled.

    Built on first use so that `ring-node` processes need not import the orchestration.
    """
    from sinus_bringup.run.coordinator import Run
    from sinus_common import contract

    class MeasuredRun(Run):
        """A Run that also records (wall ns, /clock count) progress and CPU seconds."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.stepping = False
            self.progress: list[tuple[int, int]] = []
            self.phase_s = 0.0
            self.cpu_start: dict[str, float | None] = {}
            self.cpu_end: dict[str, float | None] = {}

        def cpu_now(self) -> dict[str, float | None]:
            return {
                p.name: cpu_seconds(p.process.pid) if p.process is not None else None
                for p in self.processes
            }

        def recorded(self) -> dict[str, int]:
            path = self.dir / "stats" / "recorder.json"
            try:
                with path.open() as handle:  # the file's time and content from one inode
                    mtime_ns = os.fstat(handle.fileno()).st_mtime_ns
                    data = json.loads(handle.read())
            except (OSError, ValueError):
                return {}
            counts = dict(data.get("published", {}))
            if self.stepping:
                self.progress.append((mtime_ns, int(counts.get(contract.CLOCK.name, 0))))
            return counts

        def timed(self, phase: Callable[[], None]) -> None:
            self.cpu_start = self.cpu_now()
            self.stepping = True
            start = time.monotonic()
            try:
                phase()
            finally:
                self.phase_s = time.monotonic() - start
                self.stepping = False
                self.cpu_end = self.cpu_now()

        def wait_lockstep_done(self) -> None:
            self.timed(super().wait_lockstep_done)

        def wait_realtime(self) -> None:
            self.timed(super().wait_realtime)

    return MeasuredRun


def _cpu_report(run: Any) -> dict[str, dict[str, float | None]]:
    out: dict[str, dict[str, float | None]] = {}
    for name, end in run.cpu_end.items():
        start = run.cpu_start.get(name)
        during = end - start if end is not None and start is not None else None
        out[name] = {
            "cpu_s_total": end,
            "cpu_s_run": during,
            "cpu_fraction_run": during / run.phase_s
            if during is not None and run.phase_s
            else None,
        }
    return out


def _graph_run(
    out: Path,
    mode: str,
    duration_s: float,
    rate_hz: float,
    controller: str,
    observer: str,
    *,
    layout: str = "per-node",
    scenario: str = "normal",
    seed: int = 0,
) -> tuple[Any, dict[str, Any]]:
    """A quiet run into `out` (emptied first): (the run, its summary)."""
    from sinus_bringup.run.options import RunOptions

    if out.exists():
        shutil.rmtree(out)
    opts = RunOptions(
        scenario=scenario,
        controller=controller,
        duration_s=duration_s,
        out=out,
        mode=mode,
        observer=observer,
        seed=seed,
        rate_hz=rate_hz,
        quiet=True,
        layout=layout,
    )
    run = _measured_run_class()(opts)
    summary = run.execute()
    return run, summary


def measure_lockstep(
    out: Path,
    duration_s: float,
    *,
    controller: str,
    observer: str,
    rate_hz: float = 500.0,
    layout: str = "per-node",
) -> dict[str, Any]:
    """The whole graph in lock-step; steps per second while stepping (see the module)."""
    load_before = _load()
    run, summary = _graph_run(
        out, "lockstep", duration_s, rate_hz, controller, observer, layout=layout
    )
    final = run.steps + 1
    rate = rate_from_progress(run.progress, final)
    method = "recorder progress counts while stepping"
    if rate is None:  # too short for two progress samples: the whole stepping phase
        rate = final / run.phase_s if run.phase_s > 0 else None
        method = "steps / stepping phase (too short for progress samples)"
    return {
        "steps_per_s": rate,
        "method": method,
        "steps": run.steps,
        "stepping_wall_s": run.phase_s,
        "run_wall_s": summary["wall_time_s"],
        "progress_samples": len(run.progress),
        "controller": controller,
        "observer": observer,
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "layout": layout,
        "lost": summary["lost"],
        "tip_error_rms_mm": summary["tip_error_mm"]["rms"],
        "cpu": _cpu_report(run),
        "run": str(out),
        "load_1min_before": load_before,
        "load_1min_after": _load(),
    }


def measure_realtime(
    out: Path,
    duration_s: float,
    rate_hz: float,
    *,
    controller: str,
    observer: str,
    layout: str = "per-node",
) -> dict[str, Any]:
    """The whole graph in real time; on-time answers, latency, losses, CPU (see module)."""
    load_before = _load()
    run, summary = _graph_run(
        out, "realtime", duration_s, rate_hz, controller, observer, layout=layout
    )
    return {
        **summary["realtime"],
        "layout": layout,
        "duration_s": duration_s,
        "controller": controller,
        "observer": observer,
        "lost": summary["lost"],
        "lost_per_topic": summary["lost_per_topic"],
        "messages": sum(summary["messages"].values()),
        "tip_error_rms_mm": summary["tip_error_mm"]["rms"],
        "cpu": _cpu_report(run),
        "run": str(out),
        "load_1min_before": load_before,
        "load_1min_after": _load(),
    }


def _faults(summary: Mapping[str, Any]) -> list[tuple[str, str, str | None, str | None]]:
    """Each injected fault of a run: (kind, joint, identified as, on joint)."""
    return [
        (f["kind"], f["joint"], f.get("identified_as"), f.get("identified_joint"))
        for f in summary.get("faults", [])
    ]


def measure_ftc_check(
    out: Path, duration_s: float, rate_hz: float, *, seed: int, layout: str
) -> dict[str, Any]:
    """The real-time FTC check: actuator_sensor under the adaptive law at `rate_hz`, in
    real time and in lock-step with the same seed: the tip error means, their ratio
    (target <= 1.5) and whether every fault was identified as in lock-step."""
    common = ("adaptive", "ts_rflo")
    _, lock = _graph_run(
        out / "lockstep", "lockstep", duration_s, rate_hz, *common,
        layout=layout, scenario=FTC_SCENARIO, seed=seed,
    )  # fmt: skip
    _, rt = _graph_run(
        out / "realtime", "realtime", duration_s, rate_hz, *common,
        layout=layout, scenario=FTC_SCENARIO, seed=seed,
    )  # fmt: skip
    lock_mm, rt_mm = lock["tip_error_mm"]["mean"], rt["tip_error_mm"]["mean"]
    same = _faults(rt) == _faults(lock)
    return {
        "scenario": FTC_SCENARIO,
        "controller": "adaptive",
        "seed": seed,
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "layout": layout,
        "lockstep_tip_mean_mm": lock_mm,
        "realtime_tip_mean_mm": rt_mm,
        "tip_ratio": rt_mm / lock_mm if lock_mm else None,
        "faults_lockstep": _faults(lock),
        "faults_realtime": _faults(rt),
        "faults_as_lockstep": same,
        "realtime_on_time_fraction": rt["realtime"]["on_time_fraction"],
        "realtime_lost": rt["lost"],
        "passed": bool(same and lock_mm and rt_mm / lock_mm <= FTC_TIP_RATIO),
    }


# --- 4. the cores ----------------------------------------------------------------------


def measure_core(steps: int, *, seed: int = 0, rate_hz: float = 500.0) -> dict[str, Any]:
    """Median cost of one diagnosis core step plus one adaptive OFLC step, in-process.

    The batch engine's lock-step step (`engine.step.TimedRing`: the perturbed plant of
    `seed`, sensor noise, the sinus-access manoeuvre of scenario normal as setpoint, the
    core's estimates fed to the controller), its diagnosis and controller parts timed,
    the rest of the ring (plant, bridge, master) not.
    """
    from sinus_bringup import scenario_files
    from sinus_bringup.engine import nodes
    from sinus_bringup.engine.step import TimedRing

    load_before = _load()
    sc = scenario_files.load("normal")
    run = {"controller": "adaptive", "observer": "ts_rflo", "seed": seed, "rate_hz": rate_hz}
    p = nodes.node_parameters(sc=sc, **run)
    ring = nodes.build_ring(sc, p, steps / rate_hz, ring=TimedRing)
    assert isinstance(ring, TimedRing)
    for k in range(steps):
        ring.step(k)
    observer_ns, controller_ns, cpu_ns = ring.observer_ns, ring.controller_ns, ring.cpu_ns
    total = np.asarray(observer_ns) + np.asarray(controller_ns)
    return {
        "core_step_us": float(np.median(total)) * 1e-3,
        "core_step_us_p90": float(np.percentile(total, 90)) * 1e-3,
        # CPU time of this thread over the same two calls: what the step costs whatever
        # else the machine runs (wall time also holds the waits for a core).
        "core_step_cpu_us": float(np.median(cpu_ns)) * 1e-3,
        "observer_step_us": float(np.median(observer_ns)) * 1e-3,
        "controller_step_us": float(np.median(controller_ns)) * 1e-3,
        "steps": steps,
        "observer": "ts_rflo on the shipped fuzzy ARX-Laguerre model (pipeline.build_core)",
        "controller": "adaptive fuzzy OFLC (oflc.AdaptiveFuzzyOflc, node defaults)",
        "load_1min_before": load_before,
        "load_1min_after": _load(),
    }


def measure_plant(steps: int, *, seed: int = 0, dt: float = 0.002) -> dict[str, Any]:
    """Cost of one SlavePlant.step (the default plant: 10 RK4 substeps of a 2 ms period).

    The seeded slave of `seed` (the node's defaults) under torques redrawn every step,
    uniform within half the controller's saturation, so it moves as in a run; 200 steps
    of warm-up, then `steps` timed, each alone (wall and this thread's CPU time).
    """
    from sinus_robot_sim.dynamics import load_plant_params
    from sinus_robot_sim.slave import DEFAULT_SUBSTEPS, default_plant_path, seeded_slave

    load_before = _load()
    plant, _ = seeded_slave(load_plant_params(default_plant_path()), seed)
    rng = np.random.default_rng([seed, 0x57E9])
    torques = rng.uniform(-0.5, 0.5, (200 + steps, 4)) * plant.params.max_torque
    wall_ns, cpu_ns = [], []
    for k, tau in enumerate(torques):
        wall0, cpu0 = time.perf_counter_ns(), time.thread_time_ns()
        plant.step(tau, dt)
        cpu, wall = time.thread_time_ns() - cpu0, time.perf_counter_ns() - wall0
        if k >= 200:
            wall_ns.append(wall)
            cpu_ns.append(cpu)
    return {
        "plant_step_us": float(np.median(wall_ns)) * 1e-3,
        "plant_step_us_p90": float(np.percentile(wall_ns, 90)) * 1e-3,
        "plant_step_cpu_us": float(np.median(cpu_ns)) * 1e-3,
        "steps": steps,
        "substeps": DEFAULT_SUBSTEPS,
        "load_1min_before": load_before,
        "load_1min_after": _load(),
    }


def _skfuzzy_table4(system: Any) -> Any:
    """Table 4 built with skfuzzy.control (the reference of test_fuzzy.py)."""
    from skfuzzy import control as ctrl

    control, e_universe, de_universe = skfuzzy_system(system)
    # skfuzzy's defaults; its cache answers repeated inputs only, and no input repeats
    # here (array inputs switch it off by themselves).
    simulation = ctrl.ControlSystemSimulation(control, clip_to_bounds=True)
    return simulation, (e_universe, de_universe)


def _time_calls(call: Callable[[int], Any], count: int) -> tuple[list[Any], list[int]]:
    results, costs = [], []
    clock = time.perf_counter_ns
    for i in range(count):
        t0 = clock()
        results.append(call(i))
        costs.append(clock() - t0)
    return results, costs


def measure_fuzzy(
    single: int, batches: int, reference_calls: int, *, seed: int = 5
) -> dict[str, Any]:
    """Table 4: this engine against scikit-fuzzy on the same inputs (see the module)."""
    from sinus_fdi_observer.fuzzy import table4_system

    load_before = _load()
    system = table4_system()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            sim, (e_universe, de_universe) = _skfuzzy_table4(system)
    except ImportError as exc:
        return {"error": f"scikit-fuzzy not installed ({exc}); pip install scikit-fuzzy"}
    rng = np.random.default_rng(seed)
    n = single + 4 * batches
    # Distinct grid points of the two antecedent universes, so no input repeats.
    cells = rng.choice(ANTECEDENT_SAMPLES**2, size=n, replace=n > ANTECEDENT_SAMPLES**2)
    e_all = e_universe[cells // ANTECEDENT_SAMPLES]
    de_all = de_universe[cells % ANTECEDENT_SAMPLES]
    e1, de1 = e_all[:single], de_all[:single]
    e4 = e_all[single:].reshape(batches, 4)
    de4 = de_all[single:].reshape(batches, 4)

    def theirs(e: Any, de: Any) -> FloatArray:
        sim.input["e"] = e
        sim.input["de"] = de
        sim.compute()
        return np.asarray(sim.output["out"], dtype=np.float64)

    for i in range(min(20, single)):  # warm-up: first calls allocate
        system.evaluate(e1[i], de1[i])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        ours_1, ours_1_ns = _time_calls(lambda i: system.evaluate(e1[i], de1[i]), single)
        ours_4, ours_4_ns = _time_calls(lambda i: system.evaluate(e4[i], de4[i]), batches)
        ref_count_1 = max(1, min(single, reference_calls))
        ref_count_4 = max(1, min(batches, reference_calls))
        ref_1, ref_1_ns = _time_calls(lambda i: theirs(e1[i], de1[i]), ref_count_1)
        ref_4, ref_4_ns = _time_calls(lambda i: theirs(e4[i], de4[i]), ref_count_4)
    span = system.output_sets.high - system.output_sets.low
    ok_1, worst_1 = outputs_agree(
        np.array(ours_1[:ref_count_1]), np.array(ref_1), span, FUZZY_TOLERANCE
    )
    ok_4, worst_4 = outputs_agree(
        np.array(ours_4[:ref_count_4]), np.array(ref_4), span, FUZZY_TOLERANCE
    )
    ours_single_us = statistics.median(ours_1_ns) * 1e-3
    ours_batch_us = statistics.median(ours_4_ns) * 1e-3
    ref_single_us = statistics.median(ref_1_ns) * 1e-3
    ref_batch_us = statistics.median(ref_4_ns) * 1e-3
    return {
        "system": "Table 4 (fuzzy.table4_system): 7 x 7 rules, 201 output samples, centroid",
        "reference": "scikit-fuzzy control.ControlSystemSimulation, clip_to_bounds, no cache",
        "single": {
            "ours_us": ours_single_us,
            "skfuzzy_us": ref_single_us,
            "speedup": ref_single_us / ours_single_us,
            "calls_ours": single,
            "calls_skfuzzy": ref_count_1,
            "outputs_equal": ok_1,
            "max_difference_of_range": worst_1,
        },
        "batch_of_4": {
            "ours_us": ours_batch_us,
            "skfuzzy_us": ref_batch_us,
            "speedup": ref_batch_us / ours_batch_us,
            "calls_ours": batches,
            "calls_skfuzzy": ref_count_4,
            "outputs_equal": ok_4,
            "max_difference_of_range": worst_4,
        },
        "tolerance_of_range": FUZZY_TOLERANCE,
        "outputs_equal": ok_1 and ok_4,
        "load_1min_before": load_before,
        "load_1min_after": _load(),
    }


# --- the report ------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 3) -> str:
    return cell(value, digits, general=True)


def _graph_lines(report: Mapping[str, Any]) -> list[str]:
    """perf.md's lines on the ring floor, the lock-step and real-time graph, CPU shares."""
    lines: list[str] = []
    ring = report.get("ring")
    if ring:
        others = ", ".join(
            f"{kind} executor {_fmt(rate)}"
            for kind, rate in report.get("ring_by_executor", {}).items()
            if kind != ring["executor"]
        )
        lines += [
            f"- ring floor: {_fmt(ring['laps_per_s'])} laps/s over {ring['laps']} laps "
            f"(lap p50 {_fmt(ring['lap_ms']['p50'])} ms, p99 {_fmt(ring['lap_ms']['p99'])} ms), "
            f"{ring['processes']} processes, {ring['executor']} executor (the nodes'; "
            f"{others or 'no other measured'}); load {_fmt(ring['load_1min_before'])}",
        ]
    for layout, section in report.get("layouts", {}).items():
        lines += _layout_lines(layout, section)
    holds = report.get("realtime_500_holds_in")
    if holds is not None:
        lines += [
            "",
            "Real time at 500 Hz holds (on time >= 0.99, p99 <= 2 ms, 0 lost, the FTC "
            f"check passed) in: {', '.join(holds) if holds else 'no layout'}",
        ]
    return lines


def _layout_lines(layout: str, section: Mapping[str, Any]) -> list[str]:
    """perf.md's lines of one process layout: lock-step, real time, FTC check, CPU."""
    lines = ["", f"Layout {layout}:", ""]
    lock = section.get("lockstep")
    if lock:
        lines += [
            f"- lock-step ({lock['controller']}, {lock['observer']}): "
            f"{_fmt(lock['steps_per_s'])} steps/s, {_fmt(lock['ratio'])} of the ring floor "
            f"({lock['steps']} steps, {_fmt(lock['stepping_wall_s'])} s stepping; "
            f"{lock['method']}); lost {lock['lost']}; load {_fmt(lock['load_1min_before'])}",
        ]
    for rt in section.get("realtime", {}).values():
        lat, smp = rt["latency_ms"], rt["from_sample"]["latency_ms"]
        lines += [
            f"- real time at {_fmt(rt['rate_hz'])} Hz for {_fmt(rt['duration_s'])} s: "
            f"{rt['states']} states, {rt['answered']} answered, {rt['on_time']} on time "
            f"({_fmt(rt['on_time_fraction'])}); latency p50 {_fmt(lat['p50'])} ms, p99 "
            f"{_fmt(lat['p99'])} ms, max {_fmt(lat['max'])} ms; from the plant's sample: "
            f"on time {_fmt(rt['from_sample']['on_time_fraction'])}, p50 {_fmt(smp['p50'])} "
            f"ms, p99 {_fmt(smp['p99'])} ms; plant {_fmt(rt['plant']['steps_per_s'])} "
            f"steps/s; lost {rt['lost']} of {rt['messages']}; tip error rms "
            f"{_fmt(rt['tip_error_rms_mm'])} mm; load {_fmt(rt['load_1min_before'])}",
        ]
    ftc = section.get("ftc_check")
    if ftc:
        lines += [
            f"- real-time FTC check ({ftc['scenario']}, adaptive, seed {ftc['seed']}, "
            f"{_fmt(ftc['rate_hz'])} Hz, {_fmt(ftc['duration_s'])} s): tip error mean "
            f"{_fmt(ftc['realtime_tip_mean_mm'])} mm in real time against "
            f"{_fmt(ftc['lockstep_tip_mean_mm'])} mm in lock-step (x{_fmt(ftc['tip_ratio'])}, "
            f"at most x{FTC_TIP_RATIO:g}); faults identified as in lock-step: "
            f"{ftc['faults_as_lockstep']}; {'passed' if ftc['passed'] else 'failed'}",
        ]
    runs = [("lock-step", lock)] + [
        (f"real time {_fmt(rt['rate_hz'])} Hz", rt) for rt in section.get("realtime", {}).values()
    ]
    for title, run in runs:
        if run and run.get("cpu"):
            lines += ["", f"CPU per process, {title} (share of one core over the run):", ""]
            lines += [
                "| process | CPU s (run) | share | CPU s (total) |",
                "| --- | --- | --- | --- |",
            ]
            for name, cpu in run["cpu"].items():
                lines.append(
                    f"| {name} | {_fmt(cpu['cpu_s_run'])} | {_fmt(cpu['cpu_fraction_run'])} "
                    f"| {_fmt(cpu['cpu_s_total'])} |"
                )
    return lines


def _core_lines(report: Mapping[str, Any]) -> list[str]:
    """perf.md's lines on the cores, the fuzzy engines and the batch engine."""
    lines: list[str] = []
    core = report.get("core")
    lines.append("")
    if core:
        lines.append(
            f"- core step: {_fmt(core['core_step_us'])} us median (observer "
            f"{_fmt(core['observer_step_us'])} + controller {_fmt(core['controller_step_us'])}; "
            f"p90 {_fmt(core['core_step_us_p90'])}) over {core['steps']} steps; load "
            f"{_fmt(core['load_1min_before'])}"
        )
    plant = report.get("plant")
    if plant:
        lines.append(
            f"- plant step (SlavePlant.step, {plant['substeps']} RK4 substeps): "
            f"{_fmt(plant['plant_step_us'])} us median, p90 {_fmt(plant['plant_step_us_p90'])}, "
            f"CPU {_fmt(plant['plant_step_cpu_us'])} us, over {plant['steps']} steps; load "
            f"{_fmt(plant['load_1min_before'])}"
        )
    fz = report.get("fuzzy")
    if fz and "error" not in fz:
        for key, title in (("batch_of_4", "four joints"), ("single", "one evaluation")):
            f = fz[key]
            lines.append(
                f"- fuzzy, {title}: ours {_fmt(f['ours_us'])} us, skfuzzy "
                f"{_fmt(f['skfuzzy_us'])} us, speedup {_fmt(f['speedup'])}; outputs equal "
                f"{_fmt(f['outputs_equal'])} (max difference {_fmt(f['max_difference_of_range'])}"
                " of the range)"
            )
    elif fz:
        lines.append(f"- fuzzy: {fz['error']}")
    bt = report.get("batch")
    if bt:
        m = bt["match"]
        lines.append(
            f"- batch engine: {bt['runs']} runs ({len(bt['scenarios'])} scenarios x "
            f"{len(bt['controllers'])} controllers x {bt['seeds']} seeds x "
            f"{_fmt(bt['duration_s'])} s at 500 Hz) in {_fmt(bt['batch_matrix_wall_s'])} s "
            f"on {bt['jobs']} processes ({_fmt(bt['wall_s_per_run'])} s a run); against the "
            f"lock-step graph ({m['scenario']}, {m['controller']}, seed {m['seed']}, "
            f"{_fmt(m['duration_s'])} s): max difference {_fmt(m['max_abs_diff'])}, bit "
            f"identical {m['all_bit_identical']}, diagnoses equal {m['diagnosis_equal']}"
        )
    return lines


def markdown(report: Mapping[str, Any]) -> str:
    machine = report["machine"]
    lines = [
        "# Speed (benchmark perf)",
        "",
        f"{machine['started_utc']}, {machine['cpus']} CPUs, load average (1 min) "
        f"{_fmt(machine['load_1min_start'])} at the start, {_fmt(machine['load_1min_end'])} "
        f"at the end; the nodes spin the {machine['executor']} executor "
        "($SINUS_ROS_EXECUTOR). Timings depend on what else runs on the machine.",
        "",
        "| figure | measured | target | met |",
        "| --- | --- | --- | --- |",
    ]
    for target in report["targets"]:
        bound = "" if target["op"] is None else f"{target['op']} {_fmt(target['bound'])}"
        lines.append(
            f"| {target['name']} | {_fmt(target['value'])} | {bound} | {_fmt(target['met'])} |"
        )
    lines.append("")
    lines += _graph_lines(report) + _core_lines(report)
    return "\n".join(lines) + "\n"


def measure_batch(
    out: Path,
    seeds: int,
    duration_s: float,
    match_duration_s: float,
    say: Callable[[str], None],
) -> dict[str, Any]:
    """The batch engine over the benchmarks' matrix on both cores (wall time), and one
    lock-step graph run against the engine's run of the same scenario and seed."""
    import shutil

    from sinus_bringup.engine import batch
    from sinus_bringup.engine.compare import compare_with_bag
    from sinus_bringup.run.coordinator import run_scenario
    from sinus_bringup.run.options import RunOptions

    specs = [
        batch.RunSpec(scenario=sc, controller=c, observer="ts_rflo", seed=k, duration_s=duration_s)
        for sc in BATCH_SCENARIOS
        for c in BATCH_CONTROLLERS
        for k in range(seeds)
    ]
    jobs = batch.default_jobs()
    done = [0]

    def progress(_i: int, spec: Any, _result: Any) -> None:
        done[0] += 1
        if done[0] % 10 == 0 or done[0] == len(specs):
            say(
                f"batch {done[0]}/{len(specs)} ({spec.scenario} {spec.controller} seed {spec.seed})"
            )

    start = time.monotonic()
    results = batch.run_many(specs, jobs, on_done=progress)
    wall = time.monotonic() - start
    tips = [r.summary.get("tip_error_mm", {}).get("mean") for r in results]
    run_dir = out / "runs" / "batch_match"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    say(f"graph run for the match ({match_duration_s:g} s, actuator_sensor, adaptive, seed 0)")
    run_scenario(
        RunOptions(
            scenario="actuator_sensor",
            controller="adaptive",
            observer="ts_rflo",
            duration_s=match_duration_s,
            out=run_dir,
            seed=0,
            quiet=True,
        )
    )
    engine = batch.run("actuator_sensor", "adaptive", "ts_rflo", 0, match_duration_s)
    compared = compare_with_bag(engine, run_dir / "bag")
    diff = float(compared["max_abs_diff_all"])
    matches = diff <= 1e-9 and bool(compared["diagnosis"]["equal"])
    return {
        "runs": len(specs),
        "scenarios": list(BATCH_SCENARIOS),
        "controllers": list(BATCH_CONTROLLERS),
        "seeds": seeds,
        "duration_s": duration_s,
        "jobs": jobs,
        "batch_matrix_wall_s": wall,
        "wall_s_per_run": wall * jobs / max(1, len(specs)),
        "tip_error_mean_mm_over_runs": float(np.mean([t for t in tips if t is not None])),
        "match": {
            "scenario": "actuator_sensor",
            "controller": "adaptive",
            "seed": 0,
            "duration_s": match_duration_s,
            "max_abs_diff": diff,
            "all_bit_identical": bool(compared["all_bit_identical"]),
            "diagnosis_equal": bool(compared["diagnosis"]["equal"]),
            "graph_fallback_steps": compared.get("graph_fallback_steps"),
        },
        "batch_matches_ros": int(matches),
        "load_1min_before": _load(),
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The `perf` subcommand's options (benchmark.py registers the subcommand)."""
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--ring-laps", type=int, default=2000, help="timed laps of the ring")
    parser.add_argument(
        "--lockstep-duration", type=float, default=10.0, help="simulated seconds (default 10)"
    )
    parser.add_argument(
        "--realtime-duration", type=float, default=20.0, help="seconds of real time (default 20)"
    )
    parser.add_argument(
        "--realtime-rates",
        type=float,
        nargs="+",
        default=[500.0, 1000.0],
        help="[Hz] (default 500 1000)",
    )
    parser.add_argument(
        "--layouts",
        nargs="+",
        default=list(LAYOUTS),
        choices=tuple(LAYOUTS),
        help="process layouts to measure the graph in (default: all)",
    )
    parser.add_argument(
        "--ftc-duration", type=float, default=10.0, help="simulated s of the FTC check"
    )
    parser.add_argument("--ftc-seed", type=int, default=5, help="seed of the FTC check")
    parser.add_argument("--core-steps", type=int, default=3000, help="in-process steps")
    parser.add_argument("--fuzzy-calls", type=int, default=2000, help="our evaluations per kind")
    parser.add_argument(
        "--skfuzzy-calls", type=int, default=20, help="scikit-fuzzy's per kind (slow: ~0.1 s)"
    )
    parser.add_argument("--controller", default="adaptive", help="of the graph runs")
    parser.add_argument("--observer", default="ts_rflo", help="of the graph runs")
    parser.add_argument(
        "--batch-seeds", type=int, default=10, help="seeds of the batch matrix (default 10)"
    )
    parser.add_argument(
        "--batch-duration", type=float, default=20.0, help="simulated s per batch run"
    )
    parser.add_argument(
        "--match-duration", type=float, default=3.0, help="simulated s of the graph match run"
    )
    parser.add_argument("--skip", nargs="*", default=[], choices=SECTIONS)
    parser.add_argument(
        "--live-view",
        type=int,
        nargs="?",
        const=3,
        default=0,
        metavar="N",
        help="also lock-step with the live view off and on, N runs each (default 3; "
        "bench.live_cost)",
    )


def _say(text: str) -> None:
    print(f"[perf] {text}", file=sys.stderr, flush=True)


def _measure_graph(args: argparse.Namespace, report: dict[str, Any]) -> None:
    """Sections 1-3 of `benchmark_perf` into `report`: the ring floor, then per layout
    the graph in lock-step, in real time at each rate, and the real-time FTC check."""
    out: Path = args.out
    skip = set(args.skip)
    if "ring" not in skip:
        # The floor with the executor the graph's nodes spin, and with the others.
        for kind in _executors():
            _say(f"ring of {RING_SIZE} processes, {args.ring_laps} laps, {kind} executor")
            ring = measure_ring(out / "runs" / f"ring_{kind}", args.ring_laps, kind)
            report.setdefault("ring", ring)
            report.setdefault("ring_by_executor", {})[kind] = ring["laps_per_s"]
        report["ring_floor_steps_per_s"] = report["ring"]["laps_per_s"]
    floor = report.get("ring_floor_steps_per_s")
    common = {"controller": args.controller, "observer": args.observer}
    for layout in args.layouts:
        runs = out / "runs" / layout
        section: dict[str, Any] = report.setdefault("layouts", {}).setdefault(layout, {})
        if "lockstep" not in skip:
            _say(f"[{layout}] lock-step graph, {args.lockstep_duration:g} s simulated")
            lock = measure_lockstep(
                runs / "lockstep", args.lockstep_duration, layout=layout, **common
            )
            rate = lock["steps_per_s"]
            lock["ratio"] = rate / floor if floor and rate else None
            section["lockstep"] = lock
        if "realtime" not in skip:
            for hz in args.realtime_rates:
                _say(f"[{layout}] real-time graph at {hz:g} Hz, {args.realtime_duration:g} s")
                section.setdefault("realtime", {})[f"{hz:g}"] = measure_realtime(
                    runs / f"realtime_{hz:g}", args.realtime_duration, hz, layout=layout, **common
                )
        if "ftc" not in skip:
            _say(f"[{layout}] real-time FTC check at 500 Hz, {args.ftc_duration:g} s")
            section["ftc_check"] = measure_ftc_check(
                runs / "ftc", args.ftc_duration, 500.0, seed=args.ftc_seed, layout=layout
            )
    layouts = report.get("layouts", {})
    if "per-node" in layouts and "lockstep" in layouts["per-node"]:  # the former headline
        report["lockstep_steps_per_s"] = layouts["per-node"]["lockstep"]["steps_per_s"]
        report["lockstep_ratio"] = layouts["per-node"]["lockstep"]["ratio"]
    report["realtime_500_holds_in"] = [
        layout for layout, section in layouts.items() if realtime_holds(section)
    ]


def realtime_holds(section: Mapping[str, Any]) -> bool:
    """Issue 14's "resolved": in this layout real time at 500 Hz is on time (>= 0.99),
    its latency p99 <= 2 ms, nothing was lost, and the real-time FTC check passed."""
    rt = section.get("realtime", {}).get("500")
    ftc = section.get("ftc_check")
    if not rt or not ftc:
        return False
    p99 = rt["latency_ms"]["p99"]
    return bool(
        rt["on_time_fraction"] >= HOLD_ON_TIME
        and p99 is not None
        and p99 <= HOLD_P99_MS
        and rt["lost"] == 0
        and ftc["passed"]
    )


def _measure_cores(args: argparse.Namespace, report: dict[str, Any]) -> None:
    """Sections 4-6 of `benchmark_perf` into `report`: the cores, fuzzy, batch engine."""
    out: Path = args.out
    skip = set(args.skip)
    if "core" not in skip:
        _say(f"core step, {args.core_steps} steps in-process")
        report["core"] = measure_core(args.core_steps)
        report["core_step_us"] = report["core"]["core_step_us"]
        _say(f"plant step, {args.core_steps} steps in-process")
        report["plant"] = measure_plant(args.core_steps)
        report["plant_step_us"] = report["plant"]["plant_step_us"]
    if "fuzzy" not in skip:
        _say(f"fuzzy engine against scikit-fuzzy, {args.fuzzy_calls} calls")
        report["fuzzy"] = measure_fuzzy(args.fuzzy_calls, args.fuzzy_calls, args.skfuzzy_calls)
        batch = report["fuzzy"].get("batch_of_4")
        report["fuzzy_speedup_vs_skfuzzy"] = batch["speedup"] if batch else None
    if "batch" not in skip:
        _say(
            f"batch engine, {len(BATCH_SCENARIOS) * len(BATCH_CONTROLLERS) * args.batch_seeds}"
            f" runs of {args.batch_duration:g} s on both cores"
        )
        report["batch"] = measure_batch(
            out, args.batch_seeds, args.batch_duration, args.match_duration, _say
        )
        report["batch_matrix_wall_s"] = report["batch"]["batch_matrix_wall_s"]
        report["batch_matches_ros"] = bool(report["batch"]["batch_matches_ros"])


def benchmark_perf(args: argparse.Namespace) -> int:
    """Run the measurements not skipped, write DIR/perf.json and DIR/perf.md."""
    for name in ("ring_laps", "core_steps", "fuzzy_calls", "skfuzzy_calls"):
        if getattr(args, name) < 1:
            print(f"error: --{name.replace('_', '-')} must be >= 1", file=sys.stderr)
            return 2
    if min(args.lockstep_duration, args.realtime_duration, args.ftc_duration) <= 0:
        print("error: durations must be positive", file=sys.stderr)
        return 2
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {
        "machine": {
            "started_utc": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
            "cpus": os.cpu_count(),
            "load_1min_start": _load(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            # what every node spins (sinus_common.node.make_executor)
            "executor": _executors()[0],
        },
        "options": {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()},
    }

    from sinus_bringup.run.processes import OrchestrationError

    try:
        _measure_graph(args, report)
        if args.live_view:
            from sinus_bringup.bench import live_cost

            report["live_view"] = live_cost.measure_live_view(
                out / "runs" / "live_view",
                args.lockstep_duration,
                controller=args.controller,
                observer=args.observer,
                repeats=args.live_view,
                say=_say,
            )
        _measure_cores(args, report)
    except OrchestrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    report["machine"]["load_1min_end"] = _load()
    report["targets"] = [
        {
            "name": name,
            "value": lookup(report, name),
            "op": target[0] if target else None,
            "bound": target[1] if target else None,
            "met": target_met(lookup(report, name), *target) if target else None,
        }
        for name, target in FIGURES.items()
    ]
    (out / "perf.json").write_text(json.dumps(report, indent=2) + "\n")
    text = markdown(report)
    if "live_view" in report:
        from sinus_bringup.bench.live_cost import markdown_lines

        text += "\n".join(markdown_lines(report["live_view"])) + "\n"
    (out / "perf.md").write_text(text)
    print((out / "perf.md").read_text())
    print(f"[perf] wrote {out / 'perf.json'} and {out / 'perf.md'}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Internal entry: `python -m sinus_bringup.bench.perf ring-node ...` (a ring process)."""
    parser = argparse.ArgumentParser(prog="python -m sinus_bringup.bench.perf")
    sub = parser.add_subparsers(dest="which", required=True)
    node = sub.add_parser("ring-node", help="one process of the ring (started by `perf`)")
    node.add_argument("--index", type=int, required=True)
    node.add_argument("--laps", type=int, required=True)
    node.add_argument("--warmup", type=int, default=20)
    node.add_argument("--result", type=Path, default=None)
    node.add_argument("--executor", default="events", help="node_support.EXECUTORS")
    args = parser.parse_args(argv)
    with contextlib.suppress(KeyboardInterrupt):
        return ring_node(args.index, args.laps, args.warmup, args.result, args.executor)
    return 130


if __name__ == "__main__":
    raise SystemExit(main())
