"""`Run`: one scenario run, coordinated over its pieces.

In order: the node parameters (`parameters`, checked before anything is created), the
run directory, launching the graph in a domain of its own (`launch`), the start and the
stepping loop with its interventions (`interventions`), the stop protocol (`stop`) and
the run summary (`analysis.summary.run_summary`, the assembly the batch engine shares),
written to DIR/summary.json beside DIR/bag/, DIR/params.yaml and DIR/logs/.
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from sinus_bringup import scenario_files
from sinus_bringup.analysis.fdi_score import JointEvents, recording_from_streams, score
from sinus_bringup.analysis.realtime import realtime_figures
from sinus_bringup.analysis.rundir import read_streams
from sinus_bringup.analysis.summary import (
    RunIdentity,
    lost_messages,
    recovered_record,
    run_summary,
    stream_metrics,
)
from sinus_bringup.record.bag_io import inspect_bag
from sinus_bringup.run.graph import expected_graph
from sinus_bringup.run.graph_node import ClockWatch, OrchestratorNode
from sinus_bringup.run.interventions import Interventions
from sinus_bringup.run.launch import Launcher
from sinus_bringup.run.options import RunOptions
from sinus_bringup.run.parameters import (
    run_parameters,
    snapshot_config_files,
    write_parameter_file,
)
from sinus_bringup.run.processes import (
    NodeProcess,
    OrchestrationError,
    isolated_domain,
    ros_environment,
)
from sinus_bringup.run.stop import recorder_counts, stop_graph
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES

# Lock-step with the plant killed: /clock stands still, so the run ends this much wall
# time after the kill (the other nodes are watched for crashes meanwhile).
AFTER_PLANT_KILL_S = 6.0
# Lock-step: no new step for this long [s of wall time] is a stalled run.
STALL_S = 30.0
POLL_S = 0.1


class Run:
    """One run: its configuration, its processes and interventions, its files."""

    def __init__(self, opts: RunOptions) -> None:
        self.opts = opts
        self.scenario = scenario_files.load(opts.scenario)
        self.duration_s = opts.duration_s or self.scenario.duration_s
        self.dir = opts.out
        self.steps = round(self.duration_s * opts.rate_hz)
        # The parameters of every node; --params checked before anything is created.
        self.params = run_parameters(opts, self.scenario, self.duration_s, self.dir)
        self.launcher = Launcher(self.dir / "logs", opts.layout, opts.effective_rt_priority)
        self.interventions = Interventions(opts, self.launcher, self.dir, self.say, self.run_time_s)
        self.graph_snapshot: dict[str, dict[str, list[str]]] = {}
        self.namespaces: dict[str, str] = {}  # node -> its network namespace
        self.injected: dict[str, dict[str, int]] = {}  # injector -> what it published
        self.clock_watch: ClockWatch | None = None
        self._realtime_start: float | None = None
        self.started = False  # the plant was told to start: from then on the run is kept

    @property
    def processes(self) -> list[NodeProcess]:
        """The graph's node processes running now (a killed node is not one of them)."""
        return self.launcher.processes

    def say(self, text: str) -> None:
        if not self.opts.quiet:
            print(text, file=sys.stderr, flush=True)

    def prepare_dir(self) -> None:
        if self.dir.exists() and any(self.dir.iterdir()):
            raise OrchestrationError(
                f"--out {self.dir}: exists and is not empty; runs are never overwritten"
            )
        for sub in ("stats", "logs"):
            (self.dir / sub).mkdir(parents=True, exist_ok=True)

    def execute(self) -> dict[str, Any]:
        """Run it: launch, start, step, stop; the summary (also DIR/summary.json)."""
        opts = self.opts
        self.prepare_dir()
        snapshot_config_files(self.params, self.dir)
        params_file = write_parameter_file(self.params, self.dir / "params.yaml")
        wall_start = time.monotonic()
        with isolated_domain() as domain:
            discovery = "LOCALHOST" if opts.master_netns is None else "SUBNET"
            env = ros_environment(domain, discovery=discovery)
            self.say(
                f"[scenario] {self.scenario.name} / {opts.controller} / {opts.mode}, "
                f"{self.duration_s:g} s at {opts.rate_hz:g} Hz, seed {opts.seed}, "
                f"layout {opts.layout}, ROS_DOMAIN_ID {domain}"
            )
            try:
                self.launcher.start_graph(env, params_file, opts.master_netns)
                expected = expected_graph(
                    lockstep=opts.lockstep,
                    observer_based=opts.observer_based,
                    layout=opts.layout,
                )
                with OrchestratorNode(env, expected) as node:
                    self.connect_and_run(node)
                published, self.injected = stop_graph(
                    self.processes, self.interventions.injectors, self.dir, self.recorded
                )
            finally:
                self.launcher.kill_all()
                self.interventions.kill_all()
        return self.summarise(published, time.monotonic() - wall_start, domain)

    def connect_and_run(self, node: OrchestratorNode) -> None:
        """Wait for the graph, note who is matched to whom, start the plant (and in real
        time the master), and step to the end of the run."""
        self.launcher.wait_connected(node, self.say)
        self.graph_snapshot = node.snapshot()
        if self.opts.lockstep:
            self.clock_watch = node.watch_clock()
        self.namespaces = self.launcher.namespaces()
        self.started = True
        if self.opts.lockstep:
            node.call_start(contract.PLANT_START_SERVICE)
            self.wait_lockstep_done()
        else:
            node.call_start(contract.MASTER_START_SERVICE)
            node.call_start(contract.PLANT_START_SERVICE)
            self.wait_realtime()
        self.interventions.stop_injectors()

    def check_alive(self) -> None:
        self.launcher.check_alive(self.started)

    def recorded(self) -> dict[str, int]:
        """What the recorder has recorded so far, per topic."""
        return recorder_counts(self.dir / "stats")

    # --- stepping -------------------------------------------------------------------------

    def wait_lockstep_done(self) -> None:
        final = self.steps + 1  # /clock messages from t=0 to t=duration
        next_report = 0.1
        last_count, last_change = -1, time.monotonic()
        while True:
            self.check_alive()
            count = self.lockstep_progress()
            if count >= final:
                return
            self.interventions.apply(max(0, count - 1) / self.opts.rate_hz)  # newest step
            now = time.monotonic()
            killed_wall = self.interventions.killed_wall or now
            if self.interventions.plant_gone() and now - killed_wall > AFTER_PLANT_KILL_S:
                self.say(f"[scenario] the plant is gone: ending the run at step {count}")
                return
            if count != last_count:
                last_count, last_change = count, now
            elif now - last_change > STALL_S:
                raise OrchestrationError(
                    f"lock-step stalled at step {count} of {final}: no progress for 30 s "
                    f"(see {self.dir / 'logs'})"
                )
            if count / final >= next_report:
                self.say(
                    f"[scenario] t = {count / self.opts.rate_hz:6.2f} / "
                    f"{self.duration_s:g} s ({100 * count / final:3.0f} %)"
                )
                next_report += 0.1
            time.sleep(POLL_S)

    def lockstep_progress(self) -> int:
        """/clock messages so far (step + 1): the recorder's count, or the orchestration's
        own view of /clock when that is ahead (or the recorder was killed)."""
        count = self.recorded().get(contract.CLOCK.name, 0)
        if self.clock_watch is not None and self.clock_watch.latest_ns >= 0:
            seen = round(self.clock_watch.latest_ns * 1e-9 * self.opts.rate_hz) + 1
            count = max(count, seen)
        return count

    def run_time_s(self) -> float:
        """The run's time now: simulated in lock-step, since the start in real time."""
        if self.opts.lockstep:
            return max(0, self.lockstep_progress() - 1) / self.opts.rate_hz
        return 0.0 if self._realtime_start is None else time.monotonic() - self._realtime_start

    def wait_realtime(self) -> None:
        start = self._realtime_start = time.monotonic()
        end = start + self.duration_s
        while time.monotonic() < end:
            self.check_alive()
            self.interventions.apply(time.monotonic() - start)
            time.sleep(min(POLL_S, max(0.0, end - time.monotonic())))

    # --- the summary ----------------------------------------------------------------------

    def summarise(self, published: dict[str, int], wall_s: float, domain: int) -> dict[str, Any]:
        """summary.json: what the bag holds, scored, with what was lost and done."""
        bag = self.dir / "bag"
        recorded = self.recorded()
        recovery: dict[str, Any] | None = None
        if self.interventions.recorder_gone():
            info = inspect_bag(bag)
            recorded = dict(info.counts)
            recovery = recovered_record(bag, info, self.opts.rate_hz)
            self.say(f"[scenario] {info.recovery_note or 'the bag was complete'}")
        lost = lost_messages(published, recorded)
        streams = read_streams(bag)
        recording = recording_from_streams(streams)
        fdi = score(
            recording,
            recording.diagnostics or [JointEvents() for _ in JOINT_NAMES],
            recording.estimates,
        )
        summary = run_summary(
            self.identity(),
            wall_time_s=wall_s,
            context={"ros_domain_id": domain},
            metrics=stream_metrics(streams),
            fdi=fdi,
            extra={
                "graph": self.graph_snapshot,
                "published": published,
                "interventions": self.interventions.log,
                "network_namespaces": self.namespaces,
                "recorder_killed": recovery,
                "injected": self.injected,
                **(
                    {}
                    if self.opts.lockstep
                    else {"realtime": realtime_figures(streams, self.opts.rate_hz)}
                ),
                "lost": int(sum(lost.values())),
                "lost_per_topic": lost,
                "bag": str(bag),
                "options": {
                    k: str(v) if isinstance(v, Path) else v for k, v in asdict(self.opts).items()
                },
            },
        )
        (self.dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary

    def identity(self) -> RunIdentity:
        o = self.opts
        scenario, steps = self.scenario.name, self.steps
        return RunIdentity(
            scenario, o.controller, o.observer, o.mode, o.seed, o.rate_hz, self.duration_s, steps
        )


def run_scenario(opts: RunOptions) -> dict[str, Any]:
    return Run(opts).execute()


def discard_unstarted(run: Run | None, out: Path, created: bool) -> None:
    """A run that never started leaves no directory behind (it would hold no data)."""
    if created and (run is None or not run.started) and out.exists():
        shutil.rmtree(out, ignore_errors=True)
