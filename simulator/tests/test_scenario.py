import copy
import json
import shutil
import tempfile
import unittest
from pathlib import Path

import support
from grip_sim.proto import Proto
from grip_sim.scenario import ScenarioError, load_scenario, parse_scenario
from grip_sim.world import TerrainMap

BASE = {
    "name": "t",
    "ground": {"terrain": "pavement", "friction": 0.9},
    "regions": [
        {"terrain": "ice", "friction": 0.08, "min": [0, 0], "max": [10, 10]},
        {"terrain": "turf", "friction": 0.45, "polygon": [[2, 2], [6, 2], [4, 6]]},
        {"terrain": "mud", "friction": 0.3, "min": [5, 5], "max": [20, 20]},
    ],
    "obstacles": [{"center": [1, 1], "radius": 0.5}],
    "robots": [{"name": "robot-a", "start": [0, 0, 0], "waypoints": [[1, 2]]}],
    "friction_changes": [{"at": 5.0, "terrain": "ice", "friction": 0.3}],
}


class ValidationTest(unittest.TestCase):
    def broken(self, change) -> str:
        doc = copy.deepcopy(BASE)
        change(doc)
        with self.assertRaises(ScenarioError) as ctx:
            support.parse(doc, "course.json")
        return str(ctx.exception)

    def test_valid(self):
        s = support.parse(BASE)
        self.assertEqual([r.terrain for r in s.regions], ["ice", "turf", "mud"])
        self.assertEqual(s.friction_changes[0].friction, 0.3)
        doc = copy.deepcopy(BASE)
        doc["ground"]["min"], doc["ground"]["max"] = [0, 0], [1, 1]  # allowed, and the ground is still everywhere
        self.assertTrue(support.parse(doc).ground.contains(50, 50))

    def test_payload_is_optional_and_adds_to_the_chassis(self):
        from grip_sim.world import RobotGeometry, build_mjcf

        self.assertEqual(support.parse(BASE).robots[0].payload, 0.0)
        doc = copy.deepcopy(BASE)
        doc["robots"][0]["payload"] = 20
        s = support.parse(doc)
        self.assertEqual(s.robots[0].payload, 20.0)
        self.assertIn(f'mass="{RobotGeometry().chassis_mass + 20.0}"', build_mjcf(s))

    def test_errors_name_file_and_field(self):
        cases = [
            (lambda d: d["regions"][1].__setitem__("friction", -1), "scenario course.json: regions[1].friction: -1 is outside (0, 2]"),
            (lambda d: d["robots"][0].__setitem__("start", [0, 0]), "robots[0].start: expected 3 numbers"),
            (lambda d: d["robots"][0].__setitem__("speed", 2), "robots[0].speed: unknown field"),
            (lambda d: d["robots"][0].__setitem__("payload", -1), "robots[0].payload: -1 kg is outside [0, 50]"),
            (lambda d: d.__setitem__("extra", 1), "extra: unknown field"),
            (lambda d: d["regions"][0].pop("max"), "regions[0].max: missing field"),
            (lambda d: d["regions"][1].__setitem__("min", [0, 0]), "regions[1]"),
            (lambda d: d["regions"][1].__setitem__("polygon", [[0, 0], [1, 1]]), "regions[1].polygon: expected at least 3"),
            (lambda d: d["regions"][1].__setitem__("polygon", [[0, 0], [2, 2], [2, 0], [0, 3]]), "regions[1].polygon"),
            (lambda d: d["regions"][0].__setitem__("terrain", "Ice!"), "regions[0].terrain"),
            (lambda d: d["ground"].__setitem__("friction", 2.5), "ground.friction: 2.5 is outside (0, 2]"),
            (lambda d: d["obstacles"][0].__setitem__("radius", 0), "obstacles[0].radius"),
            (lambda d: d.__setitem__("robots", []), "robots: expected at least one robot"),
            (lambda d: d["robots"].append(copy.deepcopy(d["robots"][0])), "robots[1].name"),
            (lambda d: d["robots"][0]["waypoints"].append([1, True]), "robots[0].waypoints[1][1]: expected a number"),
            (lambda d: d["robots"][0].__setitem__("name", "a" * 65), "robots[0].name"),
            (lambda d: d["friction_changes"][0].__setitem__("terrain", "lava"), "friction_changes[0].terrain"),
            (lambda d: d["regions"][0].__setitem__("max", [-1, 10]), "regions[0].max"),
            (lambda d: d.__setitem__("name", "Obstacle Course"), "scenario course.json: name:"),
            (lambda d: d["ground"].__setitem__("polygon", [[0, 0], [1, 0]]), "ground.polygon"),
        ]
        for change, expected in cases:
            with self.subTest(expected=expected):
                self.assertIn(expected, self.broken(change))

    def test_file_errors(self):
        with tempfile.TemporaryDirectory() as d:
            for text, expected in [
                ('{"name": "a", "name": "b"}', "duplicate field"),
                ('{"name": "a", "ground": {"terrain": "p", "friction": NaN}}', "NaN"),
                ("{not json", "bad.json"),
            ]:
                p = Path(d) / "bad.json"
                p.write_text(text)
                with self.subTest(text=text), self.assertRaises(ScenarioError) as ctx:
                    load_scenario(p, support.PROTO)
                self.assertIn(expected, str(ctx.exception))
                self.assertIn("bad.json", str(ctx.exception))

    def test_shipped_scenarios_load(self):
        files = sorted(support.SCENARIOS.glob("*.json"))
        self.assertEqual({f.name for f in files}, {"obstacle-course.json", "ice-rink.json", "fleet-ice.json", "ice-gate.json"})
        for f in files:
            s = load_scenario(f, support.PROTO)
            self.assertTrue(s.robots)
        fleet = load_scenario(support.SCENARIOS / "fleet-ice.json", support.PROTO)
        self.assertEqual([r.name for r in fleet.robots], ["robot-a", "robot-b"])
        self.assertGreater(fleet.robots[1].start_delay, 5.0)


class SchemaTest(unittest.TestCase):
    """proto/scenario.schema.json is generated from grip_world::Scenario; the
    plant checks every scenario against it after its own parse."""

    def test_the_schema_alone_refuses_what_the_rust_type_refuses(self):
        self.assertIsNone(support.PROTO.scenario_error(BASE))
        for f in sorted(support.SCENARIOS.glob("*.json")):
            with self.subTest(scenario=f.name):
                self.assertIsNone(support.PROTO.scenario_error(json.loads(f.read_text())))
        cases = [
            (lambda d: d["regions"][1].__setitem__("friction", -1), "regions/1/friction"),
            (lambda d: d["ground"].__setitem__("friction", 2.5), "ground/friction"),
            (lambda d: d["robots"][0].__setitem__("start", [0, 0]), "robots/0/start"),
            (lambda d: d["robots"][0].__setitem__("speed", 2), "robots/0"),
            (lambda d: d["robots"][0].__setitem__("payload", 51), "robots/0/payload"),
            (lambda d: d["robots"][0].__setitem__("start_delay", -1), "robots/0/start_delay"),
            (lambda d: d.__setitem__("extra", 1), "(root)"),
            (lambda d: d["regions"][0].pop("max"), "regions/0"),
            (lambda d: d["regions"][1].__setitem__("polygon", [[0, 0], [1, 1]]), "regions/1/polygon"),
            (lambda d: d["regions"][0].__setitem__("terrain", "Ice!"), "regions/0/terrain"),
            (lambda d: d["obstacles"][0].__setitem__("radius", 0), "obstacles/0/radius"),
            (lambda d: d.__setitem__("robots", []), "robots"),
            (lambda d: d["robots"][0].__setitem__("name", "a" * 65), "robots/0/name"),
            (lambda d: d["friction_changes"][0].__setitem__("at", -1), "friction_changes/0/at"),
            (lambda d: d.pop("ground"), "(root)"),
        ]
        for change, where in cases:
            doc = copy.deepcopy(BASE)
            change(doc)
            with self.subTest(where=where):
                why = support.PROTO.scenario_error(doc)
                self.assertIsNotNone(why)
                self.assertTrue(why.startswith(where + ":"), why)

    def test_a_scenario_the_schema_refuses_is_refused_even_if_the_parser_takes_it(self):
        with tempfile.TemporaryDirectory() as d:
            proto = Path(d) / "proto"
            shutil.copytree(support.PROTO.dir, proto)
            schema = json.loads((proto / "scenario.schema.json").read_text())
            schema["properties"]["obstacles"]["maxItems"] = 0  # stricter than the parser
            (proto / "scenario.schema.json").write_text(json.dumps(schema))
            with self.assertRaises(ScenarioError) as ctx:
                parse_scenario(copy.deepcopy(BASE), Proto(proto), "course.json")
            message = str(ctx.exception)
            self.assertIn("scenario course.json: obstacles:", message)
            self.assertIn("scenario.schema.json", message)

class TerrainLookupTest(unittest.TestCase):
    def setUp(self):
        self.map = TerrainMap(support.parse(BASE))

    def test_lookup(self):
        self.assertEqual(self.map.at(-5, -5), ("pavement", 0.9))  # ground
        self.assertEqual(self.map.at(1, 8), ("ice", 0.08))  # rectangle
        self.assertEqual(self.map.at(4, 3), ("turf", 0.45))  # polygon inside the rectangle: listed later
        self.assertEqual(self.map.at(2.2, 5), ("ice", 0.08))  # in the triangle's bounding box, outside it
        self.assertEqual(self.map.at(5.5, 5.5), ("mud", 0.3))  # last listed wins over ice
        self.assertEqual(self.map.at(15, 15), ("mud", 0.3))

    def test_friction_change_in_place(self):
        self.map.change("ice", 0.3)
        self.assertEqual(self.map.at(1, 8), ("ice", 0.3))
        self.assertEqual(self.map.at(4, 3), ("turf", 0.45))


if __name__ == "__main__":
    unittest.main()
