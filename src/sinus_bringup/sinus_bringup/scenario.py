"""Run one scenario: every node as its own process, recorded to an MCAP bag.

    ./env.sh python -m sinus_bringup.scenario --scenario normal --controller flc \
        --duration 20 --out bags/normal_flc [--mode lockstep|realtime] [--seed N] [--rate HZ]

Starts the recorder and the nodes (the executables `ros2 run` starts) in a ROS domain of
their own, waits until the graph is connected, runs, stops every process with SIGINT,
checks their exit codes, and writes DIR/bag/ and DIR/summary.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import yaml

from sinus_bringup import scenario_files
from sinus_bringup.bag_io import BagInfo, inspect_bag, read_messages
from sinus_bringup.fdi_score import JointEvents, fault_lines, load_recording, score
from sinus_bringup.injector import PUBLISHING_MESSAGE
from sinus_bringup.processes import (
    NodeProcess,
    OrchestrationError,
    executable,
    isolated_domain,
    network_namespace,
    ros_environment,
    wait_until,
)
from sinus_bringup.summary import bag_metrics, lost_messages
from sinus_common import contract
from sinus_common.joints import JOINT_NAMES
from sinus_common.yaml_errors import describe
from sinus_fdi_observer.observers import OBSERVERS

CONTROLLERS = ("flc", "oflc", "adaptive")  # sinus_ftc_controller.controller_node.CONTROLLERS
MODES = ("lockstep", "realtime")

# (node name, package, executable), in start order: the recorder first, so it is there
# before anything publishes; the plant starts stepping only when asked.
NODES = (
    ("recorder", "sinus_bringup", "recorder"),
    ("plant", "sinus_robot_sim", "plant_node"),
    ("bridge", "sinus_robot_sim", "bridge_node"),
    ("diagnosis", "sinus_fdi_observer", "diagnosis_node"),
    ("controller", "sinus_ftc_controller", "controller_node"),
    ("master", "sinus_master_input", "master_node"),
)

# Nodes --kill may take down, and those --restart-after may start again. The loop is
# built to go on safely without each: the controller falls back to the FLC without the
# observer and holds without the master; the plant brakes without the controller; the
# others report STALE without the plant; a killed recorder leaves a recoverable bag.
# A restarted plant would start the robot over and a restarted recorder would need a
# second bag, so those two stay down.
KILLABLE = ("diagnosis", "controller", "master", "plant", "recorder")
RESTARTABLE = ("diagnosis", "controller", "master")
# Lock-step with the plant killed: /clock stands still, so the run ends this much wall
# time after the kill (the other nodes are watched for crashes meanwhile).
AFTER_PLANT_KILL_S = 6.0
# --inject KIND:TOPIC@T[+D]: the injector node's name per kind (sinus_bringup.injector).
INJECTOR_NAMES = {"rogue": "rogue", "bad": "fuzzer"}

# What "connected" means: per topic, at least this many publishers and subscriptions.
EXPECTED_GRAPH = {
    contract.CLOCK.name: (1, 2),
    contract.MASTER_SETPOINT_JS.name: (1, 2),  # bridge, recorder
    contract.SLAVE_SETPOINT_JS.name: (1, 2),  # bridge -> controller, recorder
    contract.MASTER_SETPOINT_CP.name: (1, 1),
    contract.PLANT_MEASURED_JS.name: (1, 2),
    contract.MEASURED_JS.name: (1, 3),
    contract.SERVO_JF.name: (1, 3),
    contract.PLANT_SERVO_JF.name: (1, 2),
    contract.PLANT_MEASURED_CP.name: (1, 1),
    contract.PLANT_BACKBONE.name: (1, 1),
    contract.DIAGNOSTICS.name: (3, 1),
    contract.FAULT_TRUTH.name: (1, 1),
    contract.FDI_STATE_ESTIMATE.name: (1, 1),
    contract.FDI_SENSOR_FAULT_ESTIMATE.name: (1, 1),
    contract.FDI_RESIDUALS.name: (1, 1),
    contract.FDI_THRESHOLDS.name: (1, 1),
    contract.FTC_GAINS.name: (1, 1),
}


@dataclass(frozen=True)
class RunOptions:
    scenario: str
    controller: str
    duration_s: float | None
    out: Path
    mode: str = "lockstep"
    observer: str = "ts_rflo"
    seed: int = 0
    rate_hz: float = 500.0
    quiet: bool = False
    params_file: Path | None = None  # per-node parameter overrides (YAML)
    master_netns: str | None = None  # run the master console in this network namespace
    kill_node: str | None = None  # SIGKILL this node at kill_at_s of run time
    kill_at_s: float | None = None
    restart_after_s: float | None = None  # and start it again this much later
    # --inject: (kind, topic, at_s, for_s or None) each; see sinus_bringup.injector
    injections: tuple[tuple[str, str, float, float | None], ...] = ()


def node_parameters(
    opts: RunOptions, scenario: scenario_files.Scenario, duration_s: float, run_dir: Path
) -> dict[str, dict[str, Any]]:
    """The parameters of every node, written to DIR/params.yaml and passed to the nodes."""
    lockstep = opts.mode == "lockstep"
    # stop_flush_s: the nodes are stopped sources first and the recorder last, so each may
    # wait longer than a lone node's 1.5 s for the recorder's acknowledgements.
    common = {
        "use_sim_time": lockstep,
        "stats_dir": str(run_dir / "stats"),
        "stop_flush_s": 5.0,
    }
    return {
        "recorder": {**common, "bag_path": str(run_dir / "bag")},
        "plant": {
            **common,
            "rate_hz": opts.rate_hz,
            "seed": opts.seed,
            "duration_s": duration_s if lockstep else 0.0,
        },
        "bridge": {**common, "scenario_file": str(scenario.path), "seed": opts.seed},
        "diagnosis": {
            **common,
            "observer": opts.observer,
            "duration_s": duration_s if lockstep else 0.0,
        },
        "controller": {
            **common,
            "controller": opts.controller,
            "dither_nm": list(scenario.dither_nm),
            "seed": opts.seed,
            "rate_hz": opts.rate_hz,
            "duration_s": duration_s if lockstep else 0.0,
        },
        "master": {
            **common,
            "trajectory": scenario.trajectory,
            "seed": opts.seed,
            "rate_hz": opts.rate_hz,
        },
    }


def _default_files() -> dict[tuple[str, str], Path]:
    """(node, parameter) -> the file that node reads when the parameter is empty."""
    from sinus_fdi_observer.model import default_model_path
    from sinus_fdi_observer.settings import default_settings_path
    from sinus_robot_sim.slave import default_plant_file

    plant = Path(default_plant_file())
    return {
        ("plant", "params_file"): plant,
        ("diagnosis", "model_file"): default_model_path(),
        ("diagnosis", "settings_file"): default_settings_path(),
        ("diagnosis", "params_file"): plant,
        ("controller", "params_file"): plant,
        ("bridge", "scenario_file"): Path(),  # set by node_parameters
    }


def check_config_files(params: dict[str, dict[str, Any]]) -> None:
    """Load every configuration file the nodes will read, before anything starts, so a
    malformed one is reported naming the file the user gave (ScenarioError)."""
    from sinus_fdi_observer.model import load_model
    from sinus_fdi_observer.settings import diagnosis_config
    from sinus_robot_sim.dynamics import load_plant_params

    observer = str(params["diagnosis"].get("observer", "ts_rflo"))
    for (node, param), default in _default_files().items():
        if param == "scenario_file":
            continue  # loaded (and checked) with the scenario
        path = Path(str(params[node].get(param) or default))
        try:
            if param == "model_file":
                if observer != "gmo":
                    load_model(path)
            elif param == "settings_file":
                diagnosis_config(path, observer)
            else:
                load_plant_params(path)
        except (ValueError, OSError) as exc:
            raise scenario_files.ScenarioError(f"{node}.{param}: {exc}") from exc


def snapshot_config_files(params: dict[str, dict[str, Any]], run_dir: Path) -> None:
    """Copy every configuration file the nodes read into RUN_DIR/config/ and point the
    parameters at the copies, so the run directory alone says how the run was made (and
    `reanalyze` reproduces it after the installed files were recalibrated)."""
    target = run_dir / "config"
    target.mkdir(parents=True, exist_ok=True)
    for (node, param), default in _default_files().items():
        source = Path(str(params[node].get(param) or default))
        if not source.is_file():
            continue  # the node says what is wrong with it when it starts
        copy = target / f"{node}.{param}.yaml"
        shutil.copyfile(source, copy)
        params[node][param] = str(copy)


def _is_parameter_value(value: Any) -> bool:
    scalar = (bool, int, float, str)
    if isinstance(value, scalar):
        return True
    if isinstance(value, list) and value:
        kinds = {type(v) for v in value}
        return (len(kinds) == 1 and isinstance(value[0], scalar)) or kinds <= {int, float}
    return False


def load_parameter_overrides(
    path: Path, managed: dict[str, dict[str, Any]]
) -> dict[str, dict[str, Any]]:
    """`--params FILE`: {node: {parameter: value}} (a `ros__parameters` level is allowed),
    checked here for what can be checked before anything starts: the node names, the
    values' kinds, and that no parameter the orchestration sets itself (`managed`) is
    given. Whether each node has the parameter, and its range, the node checks at start.
    """
    try:
        text = path.read_text()
    except OSError as exc:
        raise scenario_files.ScenarioError(f"{path}: cannot read: {exc.strerror}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise scenario_files.ScenarioError(f"{path}: not valid YAML: {describe(exc)}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise scenario_files.ScenarioError(f"{path}: must map node names to their parameters")
    names = [name for name, _, _ in NODES]
    out: dict[str, dict[str, Any]] = {}
    for node, values in data.items():
        if node not in names:
            raise scenario_files.ScenarioError(
                f"{path}: {node}: not a node of the graph (nodes: {', '.join(names)})"
            )
        if isinstance(values, dict) and set(values) == {"ros__parameters"}:
            values = values["ros__parameters"]
        if not isinstance(values, dict):
            raise scenario_files.ScenarioError(
                f"{path}: {node}: must map parameter names to values"
            )
        for key, value in values.items():
            if key in managed.get(node, {}):
                raise scenario_files.ScenarioError(
                    f"{path}: {node}.{key}: set by the orchestration (use its command-line "
                    "option or the scenario file)"
                )
            if not _is_parameter_value(value):
                raise scenario_files.ScenarioError(
                    f"{path}: {node}.{key}: {value!r} is not a parameter value (a number, "
                    "string, bool, or a non-empty list of one kind)"
                )
        out[str(node)] = dict(values)
    return out


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())  # type: ignore[no-any-return]
    except (OSError, ValueError):
        return {}


class Run:
    """One run: its processes, its orchestration node, its files."""

    def __init__(self, opts: RunOptions) -> None:
        self.opts = opts
        self.scenario = scenario_files.load(opts.scenario)
        self.duration_s = opts.duration_s or self.scenario.duration_s
        self.dir = opts.out
        self.processes: list[NodeProcess] = []
        self.graph_snapshot: dict[str, dict[str, list[str]]] = {}
        self.commands: dict[str, list[str]] = {}
        self.env: dict[str, str] = {}
        # --kill / --restart-after: what was done, at what run time [s].
        self.interventions: list[dict[str, Any]] = []
        self._killed = False
        self._restarted = False
        self._killed_wall: float | None = None
        self._injectors: dict[int, NodeProcess] = {}  # index into opts.injections
        self._injectors_done: set[int] = set()
        self._injectors_up: dict[int, float] = {}  # index -> run time it came up
        self._injector_procs: list[NodeProcess] = []
        self.injected: dict[str, dict[str, int]] = {}  # injector -> what it published
        self._realtime_start: float | None = None
        self.clock_watch: ClockWatch | None = None
        self.steps = round(self.duration_s * opts.rate_hz)
        # The parameters of every node; --params checked before anything is created.
        self.params = node_parameters(opts, self.scenario, self.duration_s, self.dir)
        if opts.params_file is not None:
            overrides = load_parameter_overrides(opts.params_file, self.params)
            for node, values in overrides.items():
                self.params[node].update(values)
        check_config_files(self.params)
        self.started = False  # the plant was told to start: from then on the run is kept
        self.namespaces: dict[str, str] = {}  # node -> its network namespace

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
        opts = self.opts
        self.prepare_dir()
        params = self.params
        snapshot_config_files(params, self.dir)
        params_file = self.dir / "params.yaml"
        params_file.write_text(
            yaml.safe_dump(
                {name: {"ros__parameters": values} for name, values in params.items()},
                sort_keys=True,
            )
        )
        wall_start = time.monotonic()
        with isolated_domain() as domain:
            discovery = "LOCALHOST" if opts.master_netns is None else "SUBNET"
            env = self.env = ros_environment(domain, discovery=discovery)
            self.say(
                f"[scenario] {self.scenario.name} / {opts.controller} / {opts.mode}, "
                f"{self.duration_s:g} s at {opts.rate_hz:g} Hz, seed {opts.seed}, "
                f"ROS_DOMAIN_ID {domain}"
            )
            try:
                for name, package, exe in NODES:
                    command = [
                        str(executable(package, exe)),
                        "--ros-args",
                        "-r",
                        f"__node:={name}",
                        "--params-file",
                        str(params_file),
                    ]
                    if name == "master" and opts.master_netns is not None:
                        command = ["ip", "netns", "exec", opts.master_netns, *command]
                    self.commands[name] = command
                    proc = NodeProcess(name, command, self.dir / "logs" / f"{name}.log", env)
                    proc.start()
                    self.processes.append(proc)
                with _Orchestrator(
                    env,
                    lockstep=opts.mode == "lockstep",
                    observer_based=opts.controller in ("oflc", "adaptive"),
                ) as orchestrator:
                    self.wait_connected(orchestrator)
                    self.graph_snapshot = orchestrator.snapshot()
                    if opts.mode == "lockstep":
                        self.clock_watch = orchestrator.watch_clock()
                    self.namespaces = {
                        p.name: network_namespace(p.process.pid)
                        for p in self.processes
                        if p.process is not None
                    }
                    self.started = True
                    if opts.mode == "lockstep":
                        orchestrator.call_start(contract.PLANT_START_SERVICE)
                        self.wait_lockstep_done()
                    else:
                        orchestrator.call_start(contract.MASTER_START_SERVICE)
                        orchestrator.call_start(contract.PLANT_START_SERVICE)
                        self.wait_realtime()
                    self.stop_injectors()
                published = self.stop_nodes()
            finally:
                for proc in [*self.processes, *self._injectors.values()]:
                    proc.kill()
        wall_s = time.monotonic() - wall_start
        return self.summarise(published, wall_s, domain)

    def check_alive(self) -> None:
        for proc in self.processes:
            code = proc.poll()
            if code is None:
                continue
            tail = proc.log_tail()
            errors = [line for line in tail.splitlines() if line.startswith("error: ")]
            if not self.started and errors:
                # A node that refused its configuration (one line, naming what is wrong).
                raise OrchestrationError(f"node '{proc.name}' did not start: {errors[-1][7:]}")
            raise OrchestrationError(
                f"node '{proc.name}' exited early with code {code}; its log "
                f"({proc.log_path}) ends:\n{tail}"
            )

    def intervene(self, t_s: float) -> None:
        """--kill, --restart-after and --inject, at run time t_s (simulated in lock-step)."""
        self.inject(t_s)
        opts = self.opts
        if opts.kill_node is None or opts.kill_at_s is None:
            return
        if not self._killed and t_s >= opts.kill_at_s:
            proc = next(p for p in self.processes if p.name == opts.kill_node)
            proc.kill()
            self.processes.remove(proc)
            self._killed = True
            self._killed_wall = time.monotonic()
            self.interventions.append(
                {"node": proc.name, "action": "SIGKILL", "at_s": t_s, "wall_time": time.time()}
            )
            self.say(f"[scenario] t = {t_s:6.2f} s: killed {proc.name} (SIGKILL)")
        restart = opts.restart_after_s
        due = restart is not None and t_s >= opts.kill_at_s + restart
        if self._killed and not self._restarted and due:
            name = opts.kill_node
            log = self.dir / "logs" / f"{name}.restarted.log"
            proc = NodeProcess(name, self.commands[name], log, self.env)
            proc.start()
            self.processes.append(proc)
            self._restarted = True
            self.interventions.append(
                {"node": name, "action": "restart", "at_s": t_s, "wall_time": time.time()}
            )
            self.say(f"[scenario] t = {t_s:6.2f} s: restarted {name}")

    def injector_command(self, index: int) -> tuple[str, list[str]]:
        kind, topic, _, _ = self.opts.injections[index]
        name = INJECTOR_NAMES[kind]
        if sum(1 for k, *_ in self.opts.injections if k == kind) > 1:
            name = f"{name}{index}"
        lockstep = "true" if self.opts.mode == "lockstep" else "false"
        command = [
            str(executable("sinus_bringup", "injector")),
            *("--kind", kind, "--topic", topic),
            *("--ros-args", "-r", f"__node:={name}"),
            *("-p", f"use_sim_time:={lockstep}"),
            *("-p", f"stats_dir:={self.dir / 'stats'}"),
            *("-p", "stop_flush_s:=5.0"),
        ]
        return name, command

    def inject(self, t_s: float) -> None:
        """Start each --inject's node when its time comes, stop it after its duration."""
        for i, (kind, topic, at_s, for_s) in enumerate(self.opts.injections):
            if i not in self._injectors and i not in self._injectors_done and t_s >= at_s:
                name, command = self.injector_command(i)
                proc = NodeProcess(name, command, self.dir / "logs" / f"{name}.log", self.env)
                proc.start()
                self._injectors[i] = proc
                self._injector_procs.append(proc)
                self.interventions.append(
                    {
                        "node": name,
                        "action": "inject",
                        "kind": kind,
                        "topic": topic,
                        "at_s": t_s,
                        "wall_time": time.time(),
                    }
                )
                self.say(f"[scenario] t = {t_s:6.2f} s: {name} publishes {kind} on {topic}")
            proc = self._injectors.get(i)
            publishing = proc is not None and PUBLISHING_MESSAGE in proc.log_text()
            if proc is not None and i not in self._injectors_up and publishing:
                # It takes the injector a second or two of wall time to come up; its
                # duration counts from its first message.
                self._injectors_up[i] = t_s
                self.interventions.append(
                    {"node": proc.name, "action": "up", "at_s": t_s, "wall_time": time.time()}
                )
            up_s = self._injectors_up.get(i)
            due = for_s is not None and up_s is not None and t_s >= up_s + for_s
            if proc is not None and due:
                self.interventions.append(
                    {"node": proc.name, "action": "stop", "at_s": t_s, "wall_time": time.time()}
                )
                self._stop_injector(i)
                self.interventions.append(
                    {
                        "node": proc.name,
                        "action": "stopped",
                        "at_s": self.run_time_s(),
                        "wall_time": time.time(),
                    }
                )
                self.say(f"[scenario] t = {t_s:6.2f} s: stopped the {kind} injection")

    def _stop_injector(self, index: int) -> None:
        proc = self._injectors.pop(index)
        self._injectors_done.add(index)
        proc.interrupt()
        code = proc.wait(10.0)
        if code != 0:
            raise OrchestrationError(
                f"injector {proc.name} exited with {code} (log {proc.log_path}):\n"
                + proc.log_tail()
            )

    def stop_injectors(self) -> None:
        for index in list(self._injectors):
            self._stop_injector(index)

    def wait_connected(self, orchestrator: _Orchestrator) -> None:
        def connected() -> bool:
            self.check_alive()
            return orchestrator.graph_missing() == []

        if not wait_until(connected, 60.0, 0.1):
            raise OrchestrationError(
                "the graph did not connect within 60 s; missing: "
                + "; ".join(orchestrator.graph_missing())
            )
        self.say("[scenario] graph connected")

    def recorded(self) -> dict[str, int]:
        return dict(_read_json(self.dir / "stats" / "recorder.json").get("published", {}))

    def wait_lockstep_done(self) -> None:
        final = self.steps + 1  # /clock messages from t=0 to t=duration
        next_report = 0.1
        last_count, last_change = -1, time.monotonic()
        while True:
            self.check_alive()
            count = self.lockstep_progress()
            if count >= final:
                return
            self.intervene(max(0, count - 1) / self.opts.rate_hz)  # the newest step's time
            now = time.monotonic()
            if self.plant_gone() and now - (self._killed_wall or now) > AFTER_PLANT_KILL_S:
                self.say(f"[scenario] the plant is gone: ending the run at step {count}")
                return
            if count != last_count:
                last_count, last_change = count, now
            elif now - last_change > 30.0:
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
            time.sleep(0.1)

    def lockstep_progress(self) -> int:
        """/clock messages so far (step + 1): the recorder's count, or the orchestration's
        own view of /clock when that is ahead (or the recorder was killed)."""
        count = self.recorded().get(contract.CLOCK.name, 0)
        if self.clock_watch is not None and self.clock_watch.latest_ns >= 0:
            seen = round(self.clock_watch.latest_ns * 1e-9 * self.opts.rate_hz) + 1
            count = max(count, seen)
        return count

    def plant_gone(self) -> bool:
        return self._killed and self.opts.kill_node == "plant"

    def recorder_gone(self) -> bool:
        return self._killed and self.opts.kill_node == "recorder"

    def run_time_s(self) -> float:
        """The run's time now: simulated in lock-step, since the start in real time."""
        if self.opts.mode == "lockstep":
            return max(0, self.lockstep_progress() - 1) / self.opts.rate_hz
        return 0.0 if self._realtime_start is None else time.monotonic() - self._realtime_start

    def wait_realtime(self) -> None:
        start = self._realtime_start = time.monotonic()
        end = start + self.duration_s
        while time.monotonic() < end:
            self.check_alive()
            self.intervene(time.monotonic() - start)
            time.sleep(min(0.1, max(0.0, end - time.monotonic())))

    def stop_nodes(self) -> dict[str, int]:
        """SIGINT the nodes (sources first), then the recorder once it has all they sent."""
        nodes = [p for p in self.processes if p.name != "recorder"]
        recorder = next((p for p in self.processes if p.name == "recorder"), None)
        failures = []
        for proc in nodes:
            proc.interrupt()
        for proc in nodes:
            code = proc.wait(10.0)
            if code != 0:
                failures.append(f"{proc.name} exited with {code}")
        published: dict[str, int] = {}
        # The injectors' own messages are not the graph's: a rogue gone before the recorder
        # matched it would count as lost. They are reported apart (summary "injected").
        stat_files = [self.dir / "stats" / f"{p.name}.json" for p in nodes]
        for proc in self._injector_procs:
            stats = _read_json(self.dir / "stats" / f"{proc.name}.json")
            self.injected[proc.name] = dict(stats.get("published", {}))
        for path in stat_files:
            stats = _read_json(path)
            for topic, n in stats.get("published", {}).items():
                published[topic] = published.get(topic, 0) + int(n)
        if recorder is None:
            if failures:
                raise OrchestrationError(
                    "unclean stop: " + "; ".join(failures) + f" (logs in {self.dir / 'logs'})"
                )
            return published  # killed: what its bag holds is recovered by summarise

        def drained() -> bool:
            got = self.recorded()
            return all(got.get(t, 0) >= n for t, n in published.items())

        wait_until(drained, 15.0, 0.05)
        recorder.interrupt()
        code = recorder.wait(15.0)
        if code != 0:
            failures.append(f"recorder exited with {code}")
        if failures:
            raise OrchestrationError(
                "unclean stop: " + "; ".join(failures) + f" (logs in {self.dir / 'logs'})"
            )
        return published

    def summarise(self, published: dict[str, int], wall_s: float, domain: int) -> dict[str, Any]:
        recorded = self.recorded()
        recovery: dict[str, Any] | None = None
        if self.recorder_gone():
            info = inspect_bag(self.dir / "bag")
            recorded = dict(info.counts)
            recovery = recovered_record(self.dir / "bag", info, self.opts.rate_hz)
            self.say(f"[scenario] {info.recovery_note or 'the bag was complete'}")
        lost = lost_messages(published, recorded)
        metrics = bag_metrics(self.dir / "bag")
        recording = load_recording(self.dir / "bag")
        fdi = score(
            recording,
            recording.diagnostics or [JointEvents() for _ in JOINT_NAMES],
            recording.estimates,
        )
        summary = {
            "scenario": self.scenario.name,
            "controller": self.opts.controller,
            "observer": self.opts.observer,
            "mode": self.opts.mode,
            "seed": self.opts.seed,
            "rate_hz": self.opts.rate_hz,
            "duration_s": self.duration_s,
            "steps": self.steps,
            "wall_time_s": wall_s,
            "ros_domain_id": domain,
            **metrics,
            **fdi,
            "graph": self.graph_snapshot,
            "published": published,
            "interventions": self.interventions,
            "network_namespaces": self.namespaces,
            "recorder_killed": recovery,
            "injected": self.injected,
            "lost": int(sum(lost.values())),
            "lost_per_topic": lost,
            "bag": str(self.dir / "bag"),
            "options": {
                k: str(v) if isinstance(v, Path) else v for k, v in asdict(self.opts).items()
            },
        }
        (self.dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        return summary


# Streams with one message per step in lock-step (the recovery check counts them).
PER_STEP_TOPICS = (
    contract.CLOCK.name,
    contract.PLANT_MEASURED_JS.name,
    contract.MEASURED_JS.name,
    contract.PLANT_MEASURED_CP.name,
)


def recovered_record(bag: Path, info: BagInfo, rate_hz: float) -> dict[str, Any]:
    """What a killed recorder's bag still holds: messages, the time it reaches, and the
    steps missing before that time on the per-step streams (lost *outside* the last,
    unfinished chunk: must be 0; everything after `recovered_until_s` was in that chunk or
    never reached the recorder)."""
    stamps: dict[str, set[int]] = {t: set() for t in PER_STEP_TOPICS}
    dt_ns = round(1e9 / rate_hz)
    for topic, _log_ns, msg in read_messages(bag, topics=PER_STEP_TOPICS):
        stamp = msg.clock if topic == contract.CLOCK.name else msg.header.stamp
        stamps[topic].add(round((int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)) / dt_ns))
    last = min((max(v) for v in stamps.values() if v), default=-1)
    missing = {
        topic: sum(1 for k in range(last + 1) if k not in steps) for topic, steps in stamps.items()
    }
    return {
        "truncated": info.truncated,
        "recovered_messages": info.message_count,
        "recovered_until_s": last * dt_ns * 1e-9 if last >= 0 else None,
        "missing_before_until": missing,
        "lost_outside_last_chunk": int(sum(missing.values())),
        "note": info.recovery_note,
    }


class ClockWatch:
    """Lock-step: the latest /clock, from a node of the orchestration's own spun in a
    thread. Progress and interventions are timed on it; the recorder's counts (the other
    source) stop when the recorder is killed."""

    def __init__(self, context: Any) -> None:
        import threading

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        self.latest_ns = -1
        self.node = rclpy.create_node("orchestrator_clock", context=context)
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Clock, contract.CLOCK.name, self._on_clock, qos)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, name="clock-watch", daemon=True)
        self.thread.start()

    def _on_clock(self, msg: Any) -> None:
        t = int(msg.clock.sec) * 1_000_000_000 + int(msg.clock.nanosec)
        self.latest_ns = max(self.latest_ns, t)

    def _spin(self) -> None:
        import contextlib

        with contextlib.suppress(Exception):
            while not self._stop.is_set():
                self.executor.spin_once(timeout_sec=0.05)

    def stop(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self.thread.join(timeout=2.0)
        import contextlib

        with contextlib.suppress(Exception):
            self.executor.shutdown()
            self.node.destroy_node()


class _Orchestrator:
    """The run's own rclpy node: reads the graph and calls the plant's start service."""

    def __init__(
        self, env: dict[str, str], *, lockstep: bool, observer_based: bool = False
    ) -> None:
        import os

        self.expected = dict(EXPECTED_GRAPH)
        if not lockstep:
            del self.expected[contract.CLOCK.name]  # real time runs on the system clock
        if observer_based:
            # oflc / adaptive read the estimates: the controller must be matched to them
            # (besides the recorder) before step 0, or it answers step 0 without them.
            for topic in (
                contract.FDI_STATE_ESTIMATE.name,
                contract.FDI_SENSOR_FAULT_ESTIMATE.name,
            ):
                publishers, subscribers = self.expected[topic]
                self.expected[topic] = (publishers, max(subscribers, 2))
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        import rclpy
        from rclpy.context import Context

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("orchestrator", context=self.context)
        self.clock: ClockWatch | None = None

    def __enter__(self) -> _Orchestrator:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.clock is not None:
            self.clock.stop()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)

    def snapshot(self) -> dict[str, dict[str, list[str]]]:
        """Who publishes and who subscribes to every topic of the graph, by node name
        (polled until discovery has told every endpoint's node, up to 10 s)."""
        result: dict[str, dict[str, list[str]]] = {}

        def named() -> bool:
            nonlocal result
            result = self._snapshot_once()
            return not any(
                "_NODE_NAME_UNKNOWN_" in names
                for ends in result.values()
                for names in ends.values()
            )

        wait_until(named, 10.0, 0.05)
        return result

    def _snapshot_once(self) -> dict[str, dict[str, list[str]]]:
        out = {}
        for topic in contract.ALL_TOPICS:
            pubs = self.node.get_publishers_info_by_topic(topic.name)
            subs = self.node.get_subscriptions_info_by_topic(topic.name)
            out[topic.name] = {
                "publishers": sorted(p.node_name for p in pubs),
                "subscribers": sorted(s.node_name for s in subs),
            }
        return out

    def watch_clock(self) -> ClockWatch:
        self.clock = ClockWatch(self.context)
        return self.clock

    def graph_missing(self) -> list[str]:
        missing = []
        for topic, (pubs, subs) in self.expected.items():
            have_pubs = self.node.count_publishers(topic)
            have_subs = self.node.count_subscribers(topic)
            if have_pubs < pubs or have_subs < subs:
                missing.append(
                    f"{topic} has {have_pubs}/{pubs} publishers, {have_subs}/{subs} subscriptions"
                )
        return missing

    def call_start(self, service: str) -> None:
        from std_srvs.srv import Trigger

        client = self.node.create_client(Trigger, service)
        if not client.wait_for_service(timeout_sec=30.0):
            raise OrchestrationError(f"service {service} did not appear")
        future = client.call_async(Trigger.Request())
        from rclpy.executors import SingleThreadedExecutor

        executor = SingleThreadedExecutor(context=self.context)
        executor.add_node(self.node)
        executor.spin_until_future_complete(future, timeout_sec=30.0)
        executor.remove_node(self.node)
        result = future.result()
        if result is None or not result.success:
            raise OrchestrationError(f"{service} failed: {result}")


def parse_args(argv: list[str] | None) -> RunOptions:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_bringup.scenario", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--scenario", required=True, help="catalogued name or a YAML path")
    parser.add_argument("--controller", default="flc", choices=CONTROLLERS)
    parser.add_argument(
        "--observer", default="ts_rflo", choices=OBSERVERS, help="the diagnosis node's observer"
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated seconds (default: the scenario's duration_s)",
    )
    parser.add_argument("--out", type=Path, required=True, help="run directory to create")
    parser.add_argument("--mode", default="lockstep", choices=MODES)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rate", type=float, default=500.0, help="control rate [Hz]")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    parser.add_argument(
        "--params",
        type=Path,
        default=None,
        metavar="FILE",
        help="YAML of per-node parameter overrides, {node: {parameter: value}}",
    )
    parser.add_argument(
        "--master-netns",
        metavar="NS",
        default=None,
        help="run the master console in network namespace NS (ip netns), the rest here; "
        "DDS then discovers over the subnet (see processes.two_hosts)",
    )
    parser.add_argument(
        "--kill",
        metavar="NODE@T",
        default=None,
        help=f"SIGKILL node NODE ({', '.join(KILLABLE)}) at T s of run time "
        "(simulated in lock-step)",
    )
    parser.add_argument(
        "--inject",
        metavar="KIND:TOPIC@T[+D]",
        action="append",
        default=[],
        help="from T s of run time (for D s), a node publishes on TOPIC: KIND rogue "
        "(plausible messages from an unexpected node) or bad (malformed ones); "
        "may be given more than once",
    )
    parser.add_argument(
        "--restart-after",
        metavar="S",
        type=float,
        default=None,
        help="start the killed node again S s of run time after the kill",
    )
    a = parser.parse_args(argv)
    kill_node, kill_at = None, None
    if a.kill is not None:
        name, _, at = a.kill.partition("@")
        if name not in KILLABLE:
            parser.error(
                f"--kill {a.kill}: '{name}' cannot be killed; one of: {', '.join(KILLABLE)}"
            )
        try:
            kill_at = float(at)
        except ValueError:
            parser.error(f"--kill {a.kill}: T must be a number of seconds, e.g. {name}@1.5")
        if not kill_at >= 0.0:
            parser.error(f"--kill {a.kill}: T must not be negative")
        kill_node = name
    if a.restart_after is not None and (kill_node is None or not a.restart_after > 0.0):
        parser.error("--restart-after needs --kill and a positive number of seconds")
    if a.restart_after is not None and kill_node not in RESTARTABLE:
        parser.error(
            f"--restart-after: '{kill_node}' is not restarted (only {', '.join(RESTARTABLE)})"
        )
    injections = tuple(_parse_injection(parser, text) for text in a.inject)
    if a.duration is not None and a.duration <= 0:
        parser.error("--duration must be positive")
    if not 10.0 <= a.rate <= 5000.0:
        parser.error("--rate must be within 10..5000 Hz")
    return RunOptions(
        scenario=a.scenario,
        controller=a.controller,
        observer=a.observer,
        duration_s=a.duration,
        out=a.out,
        mode=a.mode,
        seed=a.seed,
        rate_hz=a.rate,
        quiet=a.quiet,
        params_file=a.params,
        master_netns=a.master_netns,
        kill_node=kill_node,
        kill_at_s=kill_at,
        restart_after_s=a.restart_after,
        injections=injections,
    )


def _parse_injection(
    parser: argparse.ArgumentParser, text: str
) -> tuple[str, str, float, float | None]:
    kind, sep, rest = text.partition(":")
    topic, at_sep, when = rest.partition("@")
    if not sep or not at_sep or kind not in INJECTOR_NAMES:
        parser.error(
            f"--inject {text}: expected KIND:TOPIC@T[+D] with KIND one of "
            f"{', '.join(INJECTOR_NAMES)}, e.g. rogue:/slave/servo_jf@1.0+0.5"
        )
    joints = [t.name for t in contract.ALL_TOPICS if t.msgtype == "sensor_msgs/msg/JointState"]
    if topic not in joints:
        parser.error(f"--inject {text}: {topic} is not a JointState topic ({', '.join(joints)})")
    at_text, plus, for_text = when.partition("+")
    try:
        at_s = float(at_text)
        for_s = float(for_text) if plus else None
    except ValueError:
        parser.error(f"--inject {text}: T and D must be numbers of seconds")
    if not at_s >= 0.0 or (for_s is not None and not for_s > 0.0):
        parser.error(f"--inject {text}: T must not be negative and D must be positive")
    return kind, topic, at_s, for_s


def run_scenario(opts: RunOptions) -> dict[str, Any]:
    return Run(opts).execute()


def _discard(run: Run | None, out: Path, created: bool) -> None:
    """A run that never started leaves no directory behind (it would hold no data)."""
    if created and (run is None or not run.started) and out.exists():
        shutil.rmtree(out, ignore_errors=True)


def _terminate(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    opts = parse_args(argv)
    created = not opts.out.exists()
    # SIGTERM (a benchmark or CI stopping us) takes the same path as Ctrl-C, so the
    # processes of the run are stopped and none is left behind in the run's domain.
    signal.signal(signal.SIGTERM, _terminate)
    run: Run | None = None
    try:
        run = Run(opts)
        summary = run.execute()
    except scenario_files.ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        _discard(run, opts.out, created)
        return 2
    except OrchestrationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        _discard(run, opts.out, created)
        return 2 if run is not None and not run.started else 1
    except KeyboardInterrupt:
        print("interrupted; the processes were stopped", file=sys.stderr)
        _discard(run, opts.out, created)
        return 130
    tip = summary["tip_error_mm"]
    print(
        f"tip error [mm]: min {tip['min']:.3f}  mean {tip['mean']:.3f}  max {tip['max']:.3f}"
        f"  rms {tip['rms']:.3f}; lost {summary['lost']}; bag {summary['bag']}"
    )
    for line in fault_lines(summary):
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
