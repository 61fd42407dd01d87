"""identify: fit the ARX, ARX-Laguerre and fuzzy ARX-Laguerre models from recorded runs.

    python -m sinus_fdi_observer.identify BAG [BAG ...] --out MODEL.yaml
        [--validation-fraction 0.3] [--orders arx=NA,NB laguerre=NA,NB]
        [--evaluate BAG ...] [--skip 0.5] [--horizon 25] [--quiet]

(also `ros2 run sinus_fdi_observer identify ...`). Each BAG is a rosbag2 directory (or a
run directory holding `bag/`) of a healthy run, e.g. the multisine scenario. From each it
reads `/slave/measured_js` (position = y) and `/slave/servo_jf` (effort = u), pairs them
by header stamp, trains on the first part and holds out the last `--validation-fraction`
of each. `--evaluate` bags are only scored (how the model transfers to another plant).
Writes the model file (see sinus_fdi_observer.model) and prints a progress line per
stage, the chosen orders and poles and the table of validation fits.

Exit status 0 on success, 2 for bad input (a missing or unreadable bag, a bag without the
topics, too few samples), with a one-line message.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sinus_common.joints import JOINT_NAMES
from sinus_fdi_observer.identification import (
    IdentificationError,
    IdentifyOptions,
    Segment,
    evaluate_all,
    evaluation_segments,
    fit_block,
    identify,
    segments_from_streams,
)
from sinus_fdi_observer.model import (
    DEFAULT_HORIZON,
    MODEL_KINDS,
    NRMSE_DEFINITION,
    IdentifiedModel,
    LaguerreParams,
    fit_table,
    save_model,
)

MEASURED_JS = "/slave/measured_js"
SERVO_JF = "/slave/servo_jf"


class InputError(Exception):
    """Bad input: reported as one line, exit status 2."""


def bag_directory(path: Path) -> Path:
    """The rosbag2 directory of `path` (itself, or the `bag/` of a run directory)."""
    if not path.exists():
        raise InputError(f"{path}: no such bag")
    if path.is_dir() and not (path / "metadata.yaml").is_file() and (path / "bag").is_dir():
        return path / "bag"
    return path


def read_messages(bag: Path, topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time, message) of the bag's `topics`, with rosbags (no ROS needed)."""
    from rosbags.highlevel import AnyReader  # imported only when a bag is read
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield conn.topic, t_ns, reader.deserialize(raw, conn.msgtype)


def read_bag(path: Path) -> tuple[list[Segment], int]:
    """The segments of one bag and its step [ns]."""
    bag = bag_directory(path)
    stamps: dict[str, list[int]] = {MEASURED_JS: [], SERVO_JF: []}
    values: dict[str, list[Sequence[float]]] = {MEASURED_JS: [], SERVO_JF: []}
    try:
        for topic, _t, msg in read_messages(bag, [MEASURED_JS, SERVO_JF]):
            field = msg.position if topic == MEASURED_JS else msg.effort
            if len(field) != len(JOINT_NAMES):
                raise InputError(
                    f"{path}: {topic} message has {len(field)} "
                    f"{'positions' if topic == MEASURED_JS else 'efforts'}, need "
                    f"{len(JOINT_NAMES)}"
                )
            stamp = msg.header.stamp
            stamps[topic].append(int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec))
            values[topic].append(field)
    except InputError:
        raise
    except Exception as exc:  # rosbags raises its own errors for non-bags and bad files
        raise InputError(f"{path}: cannot read the bag: {exc}".splitlines()[0]) from None
    for topic in (MEASURED_JS, SERVO_JF):
        if not stamps[topic]:
            raise InputError(
                f"{path}: no {topic} messages in the bag (need {MEASURED_JS} and {SERVO_JF})"
            )
    diffs = np.diff(np.unique(np.array(stamps[MEASURED_JS], dtype=np.int64)))
    if diffs.size == 0:
        raise InputError(f"{path}: too few samples (one {MEASURED_JS} message)")
    dt_ns = int(np.median(diffs))
    segments = segments_from_streams(
        stamps[MEASURED_JS],
        np.array(values[MEASURED_JS], dtype=np.float64),
        stamps[SERVO_JF],
        np.array(values[SERVO_JF], dtype=np.float64),
        dt_ns,
        source=str(path),
    )
    if not segments:
        raise InputError(f"{path}: no step has both a {MEASURED_JS} and a {SERVO_JF} sample")
    return segments, dt_ns


def run_description(path: Path) -> str:
    """What a bag's run was, from the summary.json and params.yaml the orchestration writes
    beside it (empty if there are none)."""
    import json

    import yaml

    run_dir = bag_directory(path).parent
    parts = []
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
        for key in ("scenario", "controller", "mode", "seed", "duration_s"):
            if key in summary:
                parts.append(f"{key} {summary[key]}")
    except (OSError, ValueError):
        pass
    try:
        params = yaml.safe_load((run_dir / "params.yaml").read_text())
        dither = params["controller"]["ros__parameters"].get("dither_nm")
        if dither is not None:
            parts.append(f"torque dither {list(dither)} N*m")
    except (OSError, ValueError, KeyError, TypeError, AttributeError, yaml.YAMLError):
        pass
    return ", ".join(parts)


def _parse_orders(items: Sequence[str] | None) -> dict[str, tuple[int, int]]:
    out: dict[str, tuple[int, int]] = {}
    for item in items or []:
        kind, sep, rest = item.partition("=")
        parts = rest.split(",")
        if (
            not sep
            or kind not in ("arx", "laguerre")
            or len(parts) != 2
            or not all(p.strip().isdigit() and int(p) >= 1 for p in parts)
        ):
            raise InputError(
                f"--orders {item}: expected arx=NA,NB or laguerre=NA,NB with integers >= 1"
            )
        out[kind] = (int(parts[0]), int(parts[1]))
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sinus_fdi_observer.identify",
        description=(
            "Identify ARX, ARX-Laguerre and fuzzy ARX-Laguerre models of the slave (paper "
            "section 2.2) from healthy runs: output = joint position (/slave/measured_js), "
            "inputs = the four motor torque commands (/slave/servo_jf)."
        ),
        epilog=(
            "Validation fits (held-out data, per joint and model): "
            + NRMSE_DEFINITION
            + ". Orders (unless --orders) and Laguerre poles are chosen to minimise the "
            "mean of their squares on the held-out data; the fuzzy corrector is fitted on the "
            "training data and switched off on a joint where it makes either worse."
        ),
    )
    parser.add_argument(
        "bags",
        nargs="+",
        type=Path,
        metavar="BAG",
        help="rosbag2 directories (or run directories with bag/) to train on",
    )
    parser.add_argument(
        "--out", type=Path, required=True, metavar="MODEL.yaml", help="model file to write"
    )
    parser.add_argument(
        "--validation-fraction",
        type=float,
        default=0.3,
        metavar="F",
        help="held-out final fraction of each bag (default 0.3)",
    )
    parser.add_argument(
        "--orders",
        nargs="+",
        metavar="KIND=NA,NB",
        help="fix orders instead of choosing them: arx=NA,NB laguerre=NA,NB",
    )
    parser.add_argument(
        "--evaluate",
        nargs="+",
        type=Path,
        default=[],
        metavar="BAG",
        help="bags only scored with the fitted model (transfer)",
    )
    parser.add_argument(
        "--skip",
        type=float,
        default=0.5,
        metavar="S",
        help="seconds dropped at the start of each bag (default 0.5)",
    )
    parser.add_argument(
        "--horizon",
        type=int,
        default=DEFAULT_HORIZON,
        metavar="H",
        help=f"steps of the nrmse_h prediction (default {DEFAULT_HORIZON})",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    return parser


def _poles_text(params: LaguerreParams) -> list[str]:
    za, zb = params.zeta_a, params.zeta_b
    return [
        f"  {name:<12} zeta_a = {za[j]:.4f}  zeta_b = {zb[j]:.4f}"
        for j, name in enumerate(JOINT_NAMES)
    ]


def _read_training(bags: Sequence[Path], say: Callable[[str], None]) -> tuple[list[Segment], int]:
    """The segments of every training bag and their common step [ns]."""
    segments: list[Segment] = []
    dt_ns = None
    for path in bags:
        segs, step = read_bag(path)
        if dt_ns is not None and step != dt_ns:
            raise InputError(f"{path}: step {step} ns differs from the first bag's {dt_ns} ns")
        dt_ns = step
        segments.extend(segs)
        say(f"read {path}: {sum(len(s) for s in segs)} samples, step {step / 1e6:g} ms")
    assert dt_ns is not None
    return segments, dt_ns


def _transfer(
    bags: Sequence[Path],
    model: IdentifiedModel,
    options: IdentifyOptions,
    dt_ns: int,
    say: Callable[[str], None],
) -> list[dict[str, Any]]:
    """The model's fits on each evaluation bag (validation block "transfer")."""
    transfer = []
    for path in bags:
        segs, step = read_bag(path)
        if step != dt_ns:
            raise InputError(f"{path}: step {step} ns differs from the training bags' {dt_ns} ns")
        splits = evaluation_segments(segs, options.skip, options.warmup)
        if not splits:
            raise InputError(f"{path}: too few samples to evaluate on")
        say(f"evaluating on {path}")
        block = {"bag": str(path), **fit_block(evaluate_all(model, splits, options.horizon))}
        transfer.append(block)
    return transfer


def _print_summary(
    model: IdentifiedModel,
    gains: dict[str, Any],
    args: argparse.Namespace,
    transfer: list[dict[str, Any]],
) -> None:
    """What was identified, on stdout: orders, poles, alpha_F, input gains, fits."""
    arx = model.arx.params
    lag = model.arx_laguerre.params
    assert isinstance(lag, LaguerreParams)
    print(f"ARX orders: na = {arx.na}, nb = {arx.nb}")
    print(f"ARX-Laguerre orders: na = {lag.na}, nb = {lag.nb}; poles:")
    print("\n".join(_poles_text(lag)))
    print(
        "fuzzy alpha_F: "
        + ", ".join(f"{n} {a:.4g}" for n, a in zip(JOINT_NAMES, model.fuzzy.alpha_f, strict=True))
    )
    for name, reason in model.meta.get("fuzzy_disabled", {}).items():
        print(f"  fuzzy corrector off on {name}: {reason}")
    print("input gain d yhat_j(k+2)/d u_j(k) [(m|rad)/(N*m)]:")
    for kind, g in gains.items():
        print(f"  {kind:<14}" + "".join(f"{v:>13.4g}" for v in g))
        bad = [n for n, v in zip(JOINT_NAMES, g, strict=True) if not v > 0.0]
        if bad:
            print(
                f"  warning: {kind} input gain not positive on {', '.join(bad)}: the data "
                "has too little torque excitation independent of the feedback"
            )
    held = model.validation["held_out"]
    print(
        f"validation (held-out last {args.validation_fraction:.0%}, {held['samples']} "
        f"samples, H = {args.horizon}):"
    )
    print(fit_table(held))
    for block in transfer:
        print(f"transfer to {block['bag']} ({block['samples']} samples):")
        print(fit_table(block))


def run(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(argv)
    started = time.perf_counter()

    def say(text: str) -> None:
        if not args.quiet:
            print(f"[identify] {text}", file=sys.stderr, flush=True)

    if not 0.0 < args.validation_fraction < 1.0:
        raise InputError(f"--validation-fraction {args.validation_fraction}: must lie in (0, 1)")
    if args.horizon < 1:
        raise InputError(f"--horizon {args.horizon}: must be >= 1")
    if args.skip < 0.0:
        raise InputError(f"--skip {args.skip}: must be >= 0")
    orders = _parse_orders(args.orders)
    for path in (*args.bags, *args.evaluate):
        bag_directory(path)  # fail early on a missing bag

    segments, dt_ns = _read_training(args.bags, say)
    dt = dt_ns / 1e9
    options = IdentifyOptions(
        dt=dt,
        validation_fraction=args.validation_fraction,
        skip_s=args.skip,
        horizon=args.horizon,
        arx_orders=orders.get("arx"),
        laguerre_orders=orders.get("laguerre"),
    )
    result = identify(segments, options, say)
    model = result.model

    transfer = _transfer(args.evaluate, model, options, dt_ns, say)
    model.validation["transfer"] = transfer

    gains = {kind: getattr(model, kind).input_gain() for kind in ("arx", "arx_laguerre")}
    model.meta.update(
        {
            "command": "python -m sinus_fdi_observer.identify " + shlex.join(argv),
            "source_bags": [str(p) for p in args.bags],
            "source_runs": [run_description(p) for p in args.bags],
            "transfer_runs": [run_description(p) for p in args.evaluate],
            "source_samples": [len(s) for s in segments],
            "transfer_bags": [str(p) for p in args.evaluate],
            "input_gain_k2": {
                kind: {n: float(g[j]) for j, n in enumerate(JOINT_NAMES)}
                for kind, g in gains.items()
            },
        }
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_model(model, args.out)

    _print_summary(model, gains, args, transfer)
    print(f"wrote {args.out} ({time.perf_counter() - started:.1f} s)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except (InputError, IdentificationError) as exc:
        print(f"identify: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["MODEL_KINDS", "main", "read_bag", "run"]
