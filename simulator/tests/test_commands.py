import json
import unittest

import support
from grip_sim.commands import CommandGate


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def cmd(robot="r", linear=1.0, angular=0.5, stamp=0.0, **extra) -> bytes:
    m = {"schema_version": 1, "robot": robot, "stamp": stamp, "linear": linear, "angular": angular}
    m.update(extra)
    return json.dumps(m).encode()


class CommandGateTest(unittest.TestCase):
    def setUp(self):
        self.clock = Clock()
        self.gate = CommandGate(support.PROTO, ["r", "s"], self.clock, watchdog=0.5)

    def test_rejections_are_counted_and_keep_the_last_command(self):
        self.assertIsNone(self.gate.offer("r", cmd(linear=1.0, angular=0.5)))
        bad = [
            (b'{"schema_version":1,"robot":"r","stamp":0,"linear":NaN,"angular":0}', "non_finite"),
            (b'{"schema_version":1,"robot":"r","stamp":0,"linear":1e999,"angular":0}', "non_finite"),
            (b'{"schema_version":1,"robot":"r","stamp":0,"linear":Infinity,"angular":0}', "non_finite"),
            (b"\xff\xfe", "decode"),
            (b"{", "decode"),
            (cmd(linear=40.0), "out_of_range"),
            (cmd(angular=-6.5), "out_of_range"),
            (cmd(robot="s"), "wrong_robot"),
            (cmd(linear="fast"), "schema"),
            (cmd(turbo=True), "schema"),
            (cmd(schema_version=2), "schema"),
            (b'{"robot":"r"}', "schema"),
            # Deep enough to exhaust Python's recursion limit (json, _finite or
            # the schema validator): refused, not raised in zenoh's callback.
            (b"[" * 100_000 + b"]" * 100_000, "decode"),
            (b'{"a":' * 5000 + b"1" + b"}" * 5000, "decode"),
            (b" " * (1 << 20) + b"{}", "too_large"),
        ]
        for payload, reason in bad:
            with self.subTest(payload=payload):
                self.assertEqual(self.gate.offer("r", payload), reason)
        counts = self.gate.counters.snapshot()
        self.assertEqual(counts["rejected.non_finite"], 3)
        self.assertEqual(counts["rejected.decode"], 4)
        self.assertEqual(counts["rejected.too_large"], 1)
        self.assertEqual(counts["rejected.out_of_range"], 2)
        self.assertEqual(counts["rejected.wrong_robot"], 1)
        self.assertEqual(counts["rejected.schema"], 4)
        self.assertEqual(counts["cmd.received"], 1 + len(bad))
        self.assertEqual(self.gate.target("r"), (1.0, 0.5))  # the last valid command stands

    def test_watchdog_stops_and_counts_once(self):
        self.assertEqual(self.gate.target("r"), (0.0, 0.0))  # nothing yet: stopped, not counted
        self.gate.offer("r", cmd(linear=1.0))
        self.clock.t = 0.4
        self.gate.offer("r", cmd(linear=float("nan")).replace(b"NaN", b"NaN"))  # rejected: no refresh
        self.assertEqual(self.gate.target("r"), (1.0, 0.5))
        self.clock.t = 0.51
        self.assertEqual(self.gate.target("r"), (0.0, 0.0))
        self.clock.t = 0.7
        self.assertEqual(self.gate.target("r"), (0.0, 0.0))
        self.assertEqual(self.gate.counters.get("watchdog.stops"), 1)
        self.gate.offer("r", cmd(linear=0.2))
        self.assertEqual(self.gate.target("r"), (0.2, 0.5))
        self.clock.t = 2.0
        self.gate.target("r")
        self.assertEqual(self.gate.counters.get("watchdog.stops"), 2)

    def test_lockstep_answers(self):
        self.gate.offer("r", cmd(stamp=0.0))
        self.gate.open_step(0.1)
        self.assertFalse(self.gate.answered("r"))  # an older step's command
        self.gate.offer("r", cmd(stamp=0.1 - 1e-12))
        self.assertTrue(self.gate.answered("r"))
        self.assertEqual(self.gate.wait_step(["r", "s"], 0.01), {"s"})
        self.gate.offer("s", cmd(robot="s", linear=9.0, stamp=0.1))  # rejected, but it was the answer
        self.assertEqual(self.gate.wait_step(["r", "s"], 1.0), set())
        self.gate.open_step(0.2)
        self.gate.offer("s", b"garbage")  # no stamp to tell: ends the wait
        self.assertTrue(self.gate.answered("s"))
        self.gate.open_step(0.3)
        self.gate.offer("s", cmd(robot="s", linear=9.0, stamp=0.2))  # a stale step's reject does not
        self.assertFalse(self.gate.answered("s"))


if __name__ == "__main__":
    unittest.main()
