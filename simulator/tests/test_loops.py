import json
import threading
import time
import unittest

import support
from grip_sim import clocks
from grip_sim.commands import CommandGate, Counters
from grip_sim.plant import Plant


class Sink:
    """Records (topic, robot, message), validating each like the Zenoh link;
    a planner callback may answer odometry."""

    MESSAGES = {"odom": "Odometry", "cmd_applied": "Twist", "collision": "Collision"}

    def __init__(self, answer=None):
        self.log = []
        self.answer = answer

    def put(self, topic, robot, message):
        support.PROTO.encode(self.MESSAGES[topic], message)
        self.log.append((topic, robot, json.loads(json.dumps(message))))
        if topic == "odom" and self.answer:
            self.answer(robot, message)


def setup(clock_kind, answer_fn, robots=("r", "s"), duration=0.5, **opts):
    plant = Plant(support.flat(0.9, robots=robots), rate=10)
    counters = Counters()
    clock = time.monotonic if clock_kind == "realtime" else (lambda: plant.time)
    gate = CommandGate(support.PROTO, list(robots), clock, watchdog=0.25, counters=counters)
    sink = Sink()
    st = clocks.Stepper(plant, gate, sink, support.PROTO, counters, clocks.LoopOptions(duration=duration, **opts))
    sink.answer = lambda robot, odom: answer_fn(gate, robot, odom)
    return st, sink


def twist(robot, stamp, linear=1.0, angular=0.0):
    return json.dumps({"schema_version": 1, "robot": robot, "stamp": stamp, "linear": linear, "angular": angular})


def always(gate, robot, odom):
    gate.offer(robot, twist(robot, odom["stamp"]))


def ready(limit, stopped):
    return True


class LockstepTest(unittest.TestCase):
    def test_order_and_stamps(self):
        st, sink = setup("lockstep", always)
        clocks.run_lockstep(st, threading.Event(), ready)
        self.assertEqual(st.plant.steps, 5)
        steps = [sink.log[i : i + 4] for i in range(0, len(sink.log), 4)]
        for k, chunk in enumerate(steps):
            self.assertEqual([(t, r) for t, r, _ in chunk], [("odom", "r"), ("odom", "s"), ("cmd_applied", "r"), ("cmd_applied", "s")])
            for _, _, m in chunk:
                self.assertAlmostEqual(m["stamp"], 0.1 * k, places=9)
            self.assertEqual(chunk[0][2]["seq"], k + 1)
            self.assertEqual(chunk[0][2]["terrain"], "ground")
        # The acceleration limit: 3 m/s^2 over 0.1 s periods.
        self.assertEqual([round(c[2][2]["linear"], 6) for c in steps], [0.3, 0.6, 0.9, 1.0, 1.0])
        c = st.counters.snapshot()
        self.assertEqual((c["lockstep.timeouts"], c["lockstep.resends"], c["odom.published"]), (0, 0, 10))

    def test_late_planner_gets_a_resend(self):
        heard = []

        def deaf_at_first(gate, robot, odom):
            heard.append(odom["seq"])
            if heard.count(1) < 2 and odom["seq"] == 1 and robot == "r":
                return  # the first sample is lost (subscriber not matched yet)
            always(gate, robot, odom)

        st, sink = setup("lockstep", deaf_at_first, resend_after=0.05, lockstep_timeout=5.0, duration=0.3)
        clocks.run_lockstep(st, threading.Event(), ready)
        c = st.counters.snapshot()
        self.assertEqual((c["lockstep.resends"], c["lockstep.timeouts"]), (1, 0))
        odoms = [m for t, r, m in sink.log if t == "odom" and r == "r"]
        self.assertEqual([m["seq"] for m in odoms], [1, 1, 2, 3])  # the same sample again

    def test_silent_robot_times_out_and_the_watchdog_stops_it(self):
        def only_r_after_start(gate, robot, odom):
            if robot == "r" or odom["stamp"] < 0.05:
                always(gate, robot, odom)

        st, sink = setup("lockstep", only_r_after_start, lockstep_timeout=0.03, resend_after=10.0, duration=0.6)
        clocks.run_lockstep(st, threading.Event(), ready)
        c = st.counters.snapshot()
        self.assertEqual(c["lockstep.timeouts"], 5)
        self.assertEqual(c["watchdog.stops"], 1)  # sim-time watchdog: 0.25 s after t=0
        applied_s = [m["linear"] for t, r, m in sink.log if t == "cmd_applied" and r == "s"]
        self.assertEqual(round(applied_s[2], 6), 0.9)  # t=0.2: command from t=0 still fresh
        self.assertLess(applied_s[-1], applied_s[3])  # then it brakes

    def test_rejected_answer_ends_the_wait(self):
        def nan_at_two(gate, robot, odom):
            if odom["seq"] == 2:
                gate.offer(robot, twist(robot, odom["stamp"]).replace("1.0", "NaN"))
            else:
                always(gate, robot, odom)

        st, sink = setup("lockstep", nan_at_two, lockstep_timeout=5.0)
        t0 = time.monotonic()
        clocks.run_lockstep(st, threading.Event(), ready)
        self.assertLess(time.monotonic() - t0, 2.0)
        c = st.counters.snapshot()
        self.assertEqual((c["rejected.non_finite"], c["lockstep.timeouts"]), (2, 0))

    def test_no_planner(self):
        st, _ = setup("lockstep", always)
        with self.assertRaises(TimeoutError):
            clocks.run_lockstep(st, threading.Event(), lambda limit, stopped: False)


class RealtimeTest(unittest.TestCase):
    def test_order_stamps_and_health(self):
        st, sink = setup("realtime", always, robots=("r",), duration=0.3)
        before = time.time()
        clocks.run_realtime(st, threading.Event())
        self.assertEqual([t for t, _, _ in sink.log], ["cmd_applied", "odom"] * 3)
        stamps = [m["stamp"] for _, _, m in sink.log]
        self.assertAlmostEqual(stamps[0], before, delta=0.5)
        self.assertAlmostEqual(stamps[-1] - stamps[0], 0.2, places=6)
        h = clocks.health(st, "sim", "realtime")
        self.assertIsNone(support.PROTO.schema_error("Health", h))
        self.assertEqual(h["counters"]["odom.published"], 3)
        self.assertIn("rejected.out_of_range", h["counters"])

    def test_stop_event(self):
        st, _ = setup("realtime", always, robots=("r",), duration=None)
        stop = threading.Event()
        threading.Timer(0.25, stop.set).start()
        clocks.run_realtime(st, stop)
        self.assertIn(st.plant.steps, (2, 3, 4))


if __name__ == "__main__":
    unittest.main()
