import contextlib
import io
import json
import tempfile
import unittest
from pathlib import Path

import support
from grip_sim.cli import main


def run(*argv) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    return rc, out.getvalue(), err.getvalue()


class CliTest(unittest.TestCase):
    def test_check(self):
        good = str(support.SCENARIOS / "obstacle-course.json")
        proto = str(support.PROTO.dir)
        rc, out, _ = run("check", "--proto", proto, good)
        self.assertEqual(rc, 0)
        self.assertRegex(out, r"^ok .*obstacle-course.json: obstacle-course: 1 robot\(s\)")
        with tempfile.TemporaryDirectory() as d:
            bad = Path(d) / "bad.json"
            doc = json.loads(Path(good).read_text())
            doc["regions"][0]["friction"] = -1
            bad.write_text(json.dumps(doc))
            rc, out, _ = run("check", "--proto", proto, good, str(bad))
        self.assertEqual(rc, 1)
        self.assertEqual(len(out.splitlines()), 2)
        self.assertIn("regions[0].friction: -1 is outside (0, 2]", out)

    def test_missing_proto_is_a_clear_error(self):
        with tempfile.TemporaryDirectory() as d:
            rc, _, err = run("check", "--proto", d, "x.json")
        self.assertEqual(rc, 1)
        self.assertIn("no keys.json", err)

    def test_bench_json(self):
        rc, out, _ = run("bench", "--robots", "1", "--seconds", "1", "--repeat", "1", "--json")
        self.assertEqual(rc, 0)
        rows = json.loads(out)
        self.assertEqual(rows[0]["robots"], 1)
        self.assertGreater(rows[0]["rtf_median"], 1.0)


if __name__ == "__main__":
    unittest.main()


class OnlyRobotsTest(unittest.TestCase):
    def test_one_robot_of_a_fleet_scenario(self):
        from grip_sim.cli import only_robots
        from grip_sim.scenario import load_scenario

        scenario = load_scenario(str(support.SCENARIOS / "fleet-ice.json"), support.PROTO)
        one = only_robots(scenario, ["robot-b"])
        self.assertEqual([r.name for r in one.robots], ["robot-b"])
        self.assertEqual(one.regions, scenario.regions)
        with self.assertRaises(SystemExit) as e:
            only_robots(scenario, ["robot-z"])
        self.assertIn("robot-z: not in scenario 'fleet-ice' (robots: robot-a, robot-b)", str(e.exception))
