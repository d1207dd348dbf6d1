"""Command line: run, check, collect, bench."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import sys
import threading
import time

from grip_sim.proto import Proto, ProtoError
from grip_sim.scenario import ScenarioError, load_scenario

log = logging.getLogger("grip_sim")


def _positive(kind: str):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (v > 0 and v < float("inf")):
            raise argparse.ArgumentTypeError(f"{kind} must be > 0, got {text}")
        return v

    return parse


def _robot_counts(text: str) -> list[int]:
    try:
        counts = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected counts like 1,4") from None
    if not counts or any(c < 1 or c > 64 for c in counts):
        raise argparse.ArgumentTypeError(f"{text!r}: counts must be 1..64")
    return counts


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grip-sim", description="MuJoCo plant for grip (skid-steer robots on terrain patches).")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)

    def proto_arg(sp):
        sp.add_argument("--proto", metavar="DIR", help="proto/ directory (default: $GRIP_PROTO, else found upward)")

    r = sub.add_parser("run", help="run the plant on Zenoh")
    r.add_argument("--scenario", required=True, metavar="FILE")
    r.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime")
    r.add_argument("--rate", type=_positive("--rate"), default=10.0, help="control rate (Hz)")
    r.add_argument("--fleet", default="demo")
    r.add_argument("--instance", default="sim")
    r.add_argument("--connect", action="append", metavar="ENDPOINT", help="zenoh endpoint to connect to (repeatable; default tcp/127.0.0.1:7447)")
    r.add_argument("--listen", action="append", metavar="ENDPOINT", help="zenoh endpoint to listen on (repeatable)")
    r.add_argument("--zenoh-config", metavar="FILE", help="zenoh config (JSON5) replacing the loopback default")
    r.add_argument("--watchdog", type=_positive("--watchdog"), default=0.5, help="stop when the last valid command is older (s)")
    r.add_argument("--lockstep-timeout", type=_positive("--lockstep-timeout"), default=2.0, help="wall s to wait for the planner per step")
    r.add_argument("--duration", type=_positive("--duration"), metavar="SIM_SECONDS")
    r.add_argument("--no-terrain-labels", action="store_true", help="odometry carries terrain: null")
    r.add_argument("--trace", metavar="FILE.csv", help="per-step CSV trace")
    r.add_argument("--robot", action="append", metavar="NAME",
                   help="simulate only this robot of the scenario (repeatable; default: all of them)")  # fmt: skip
    r.add_argument("--ros2-robots", metavar="FILE",
                   help="be ROS 2 robots instead of grip's JSON plant: odometry, terrain and commands on each robot's "
                        "ROS topics from this robots file (the one ingest and the planner read; docs/ros2.md)")  # fmt: skip
    proto_arg(r)

    c = sub.add_parser("check", help="validate scenario files")
    c.add_argument("files", nargs="+", metavar="FILE")
    proto_arg(c)

    k = sub.add_parser("collect", help="write one MCAP dataset per terrain (no network)")
    k.add_argument("--out", required=True, metavar="DIR")
    k.add_argument("--terrain", action="append", metavar="NAME=MU", help="repeatable; default: 8 terrains, mu 0.06..1.0")
    k.add_argument("--seconds", type=_positive("--seconds"), default=120.0)
    k.add_argument("--rate", type=_positive("--rate"), default=10.0)
    k.add_argument("--seed", type=int, default=0)
    proto_arg(k)

    b = sub.add_parser("bench", help="real-time factor of the plant alone")
    b.add_argument("--robots", type=_robot_counts, default=[1, 4], metavar="N,N")
    b.add_argument("--seconds", type=_positive("--seconds"), default=20.0)
    b.add_argument("--repeat", type=int, default=3, help="runs per robot count; the median is reported")
    b.add_argument("--json", action="store_true")
    return p


def cmd_check(args) -> int:
    proto = Proto(args.proto)
    bad = 0
    for f in args.files:
        try:
            print(f"ok {f}: {load_scenario(f, proto).summary()}")
        except ScenarioError as e:
            print(f"error {e}")
            bad += 1
    return 1 if bad else 0


def only_robots(scenario, names: list[str]):
    """The scenario with just these robots (one plant per robot, as in the
    compose fleet, where each robot is its own machine)."""
    known = [r.name for r in scenario.robots]
    unknown = [n for n in names if n not in known]
    if unknown:
        raise SystemExit(f"error: --robot {', '.join(unknown)}: not in scenario {scenario.name!r} (robots: {', '.join(known)})")
    return dataclasses.replace(scenario, robots=[r for r in scenario.robots if r.name in names])


def cmd_run(args) -> int:
    from grip_sim import clocks
    from grip_sim.commands import CommandGate, Counters
    from grip_sim.net import ZenohLink, make_config
    from grip_sim.plant import Plant
    from grip_sim.trace import TraceWriter

    proto = Proto(args.proto)
    for what, name in (("--fleet", args.fleet), ("--instance", args.instance)):
        proto.check_name(what, name)
    scenario = load_scenario(args.scenario, proto)
    if args.robot:
        scenario = only_robots(scenario, args.robot)
    plant = Plant(scenario, rate=args.rate)
    counters = Counters()
    clock = time.monotonic if args.clock == "realtime" else (lambda: plant.time)
    gate = CommandGate(proto, [r.name for r in scenario.robots], clock, watchdog=args.watchdog, counters=counters)
    config = make_config(args.connect, args.listen, args.zenoh_config, proto.link_rx_limit)
    if args.ros2_robots:
        from grip_sim import ros2
        from grip_sim.net import RosLink

        contract = ros2.Ros2Contract(proto.dir)
        link = RosLink(proto, config, args.fleet, gate.robots, args.instance, contract,
                       ros2.load_robots(contract, args.ros2_robots))  # fmt: skip
    else:
        link = ZenohLink(proto, config, args.fleet, gate.robots, args.instance)
    trace = TraceWriter(args.trace) if args.trace else None
    opts = clocks.LoopOptions(args.duration, not args.no_terrain_labels, args.lockstep_timeout)
    st = clocks.Stepper(plant, gate, link, proto, counters, opts, trace)
    stop = threading.Event()

    def on_signal(signum, _frame):
        log.info("%s: stopping", signal.Signals(signum).name)
        stop.set()
        gate.wake()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    ok = False
    try:
        link.subscribe_commands(gate)
        link.serve_health(lambda: clocks.health(st, args.instance, args.clock))
        log.info("%s: %d robot(s) on fleet %r, %s clock at %g Hz", scenario.name, len(gate.robots), args.fleet,
                 args.clock, args.rate)  # fmt: skip
        if args.clock == "realtime":
            clocks.run_realtime(st, stop)
        else:
            clocks.run_lockstep(st, stop, link.wait_for_planner)
        ok = True
    finally:
        link.close()
        if trace is not None:
            if ok or trace.rows:
                trace.finish()
                log.info("trace: %d rows -> %s", trace.rows, trace.path)
            else:
                trace.abandon()
        print(st.summary(), flush=True)
    return 0


def cmd_collect(args) -> int:
    from grip_sim.collect import collect, parse_terrains

    proto = Proto(args.proto)
    collect(proto, args.out, parse_terrains(args.terrain, proto), args.seconds, args.rate, args.seed,
            progress=lambda line: print(line, flush=True))  # fmt: skip
    return 0


def cmd_bench(args) -> int:
    from grip_sim.bench import bench

    if args.repeat < 1:
        raise ValueError("--repeat must be >= 1")
    bench(args.robots, args.seconds, args.repeat, args.json)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="grip-sim %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    commands = {"run": cmd_run, "check": cmd_check, "collect": cmd_collect, "bench": cmd_bench}
    try:
        return commands[args.command](args)
    except (ProtoError, ScenarioError, ValueError, TimeoutError, OSError) as e:
        print(f"grip-sim: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
