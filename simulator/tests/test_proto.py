import json
import os
import tempfile
import unittest
from pathlib import Path

import support
from grip_sim.proto import Proto, ProtoError, find_proto_dir


class ProtoTest(unittest.TestCase):
    def test_keys_from_templates(self):
        p = support.PROTO
        self.assertEqual(p.robot_key("odom", "demo", "robot-a"), "grip/demo/robot-a/odom")
        self.assertEqual(p.robot_key("cmd", "demo", "robot-a"), "grip/demo/robot-a/cmd")
        self.assertEqual(p.alive_key("demo", "plant", "sim"), "grip/demo/alive/plant/sim")
        self.assertEqual(p.alive_pattern("demo", "planner"), "grip/demo/alive/planner/*")
        self.assertEqual(p.health_key("demo", "plant", "sim"), "grip/demo/health/plant/sim")
        self.assertEqual(p.schema_version, 1)
        for bad in ("Robot", "a/b", "*", "", "x" * 65):
            with self.subTest(bad=bad), self.assertRaises(ProtoError):
                p.robot_key("odom", "demo", bad)
        with self.assertRaises(ProtoError):
            p.alive_key("demo", "teleporter", "sim")

    def test_outgoing_messages_are_validated(self):
        p = support.PROTO
        ok = {"schema_version": 1, "robot": "r", "stamp": 0.0, "linear": 1.0, "angular": 0.0}
        self.assertEqual(json.loads(p.encode("Twist", ok)), ok)
        with self.assertRaises(ProtoError):
            p.encode("Twist", {**ok, "extra": 1})
        with self.assertRaises(ProtoError):
            p.encode("Collision", {"schema_version": 1, "robot": "r", "stamp": 0, "obstacle": -1, "position": [0, 0], "speed": 1})

    def test_the_plant_takes_grips_receive_limit_unless_its_file_sets_one(self):
        from grip_sim.net import configured_rx_limit, make_config

        limit = support.PROTO.link_rx_limit
        self.assertGreater(limit, support.PROTO.keys["limits"]["max_payload"])
        self.assertEqual(configured_rx_limit(make_config(None, None, None, limit)), limit)
        self.assertEqual(configured_rx_limit(make_config(None, None, None)), 1 << 30)
        with tempfile.TemporaryDirectory() as d:
            own = Path(d) / "own.json5"
            own.write_text('{ mode: "client", transport: { link: { rx: { max_message_size: 8388608 } } } }')
            self.assertEqual(configured_rx_limit(make_config(None, None, str(own), limit)), 8 << 20)

    def test_find(self):
        here = Path.cwd()
        try:
            with tempfile.TemporaryDirectory() as d:
                os.chdir(d)
                old = os.environ.pop("GRIP_PROTO", None)
                try:
                    # Not under the cwd, but above the package's own file.
                    self.assertEqual(find_proto_dir().resolve(), support.PROTO.dir.resolve())
                    os.environ["GRIP_PROTO"] = d
                    with self.assertRaises(ProtoError) as ctx:
                        find_proto_dir()
                    self.assertIn("GRIP_PROTO", str(ctx.exception))
                    with self.assertRaises(ProtoError):
                        Proto(d)
                finally:
                    os.environ.pop("GRIP_PROTO", None)
                    if old is not None:
                        os.environ["GRIP_PROTO"] = old
        finally:
            os.chdir(here)


if __name__ == "__main__":
    unittest.main()
