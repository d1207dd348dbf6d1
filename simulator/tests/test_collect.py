import json
import tempfile
import unittest
from pathlib import Path

import support
from mcap.reader import make_reader

from grip_sim.collect import collect, parse_terrains


class CollectTest(unittest.TestCase):
    def test_writes_readable_mcap(self):
        with tempfile.TemporaryDirectory() as d:
            terrains = parse_terrains(["pavement=0.9", "ice=0.08"], support.PROTO)
            paths = collect(support.PROTO, d, terrains, seconds=3.0, rate=10.0, seed=7, progress=lambda _: None)
            self.assertEqual(sorted(p.name for p in Path(d).iterdir()), ["sim-ice.mcap", "sim-pavement.mcap"])  # no .part
            speeds = {}
            for path in paths:
                with open(path, "rb") as f:
                    reader = make_reader(f)
                    self.assertEqual(reader.get_header().profile, "grip")
                    summary = reader.get_summary()
                    channels = {c.topic: c for c in summary.channels.values()}
                    self.assertEqual(set(channels), {"/odom", "/cmd_applied", "/terrain"})
                    for topic, name in (("/odom", "Odometry"), ("/cmd_applied", "Twist"), ("/terrain", "TerrainLabel")):
                        schema = summary.schemas[channels[topic].schema_id]
                        self.assertEqual((schema.name, schema.encoding), (f"grip.{name}", "jsonschema"))
                        self.assertEqual(schema.data.decode(), support.PROTO.schema_text(name))
                        self.assertEqual(channels[topic].message_encoding, "json")
                    self.assertTrue(all(c.compression == "zstd" for c in summary.chunk_indexes))
                    counts = {}
                    last = -1
                    order = []
                    for schema, channel, message in reader.iter_messages(log_time_order=False):
                        m = json.loads(message.data)
                        self.assertIsNone(support.PROTO.schema_error(schema.name.removeprefix("grip."), m))
                        self.assertEqual(message.log_time, round(m["stamp"] * 1e9))
                        self.assertEqual(message.publish_time, message.log_time)
                        self.assertGreaterEqual(message.log_time, last)
                        last = message.log_time
                        counts[channel.topic] = counts.get(channel.topic, 0) + 1
                        order.append(channel.topic)
                        if channel.topic == "/odom":
                            speeds.setdefault(path.name, []).append(m["twist"]["vx"])
                            self.assertEqual(m["robot"], "sim")
                    self.assertEqual(counts, {"/odom": 30, "/cmd_applied": 30, "/terrain": 1})
                    self.assertEqual(order[:3], ["/terrain", "/cmd_applied", "/odom"])
                    meta = {m.name: m.metadata for m in reader.iter_metadata()}
                    rec = meta["grip.recording"]
                    self.assertEqual(rec["source"], "grip-sim collect")
                    self.assertEqual(rec["seed"], "7")
                    self.assertIn(rec["terrain"], ("pavement", "ice"))
                    self.assertTrue(all(isinstance(v, str) for v in rec.values()))
            self.assertNotEqual(speeds["sim-ice.mcap"], speeds["sim-pavement.mcap"])

    def test_bad_terrain_argument(self):
        for bad in ("ice", "Ice=0.1", "ice=0", "ice=3", "ice=abc"):
            with self.subTest(bad=bad), self.assertRaises(ValueError):
                parse_terrains([bad], support.PROTO)


if __name__ == "__main__":
    unittest.main()
