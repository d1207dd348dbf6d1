import unittest

import support
from grip_sim.plant import Plant
from grip_sim.scenario import Obstacle


def drive(plant: Plant, target, seconds: float, each=None):
    for _ in range(int(round(seconds / plant.period))):
        plant.begin_tick()
        plant.apply(0, target)
        events = plant.step()
        if each:
            each(plant, events)
    return plant.odometry(0)


class PhysicsTest(unittest.TestCase):
    def test_high_friction_tracks_speed_without_hop(self):
        p = Plant(support.flat(0.9))
        z = []
        o = drive(p, (1.0, 0.0), 3.0, lambda p, _: z.append(p.odometry(0).z))
        self.assertAlmostEqual(o.vx, 1.0, delta=0.03)
        self.assertAlmostEqual(o.x, 2.83, delta=0.1)  # 1/3 s ramp at 3 m/s^2, then 1 m/s
        self.assertLess(abs(o.vy) + abs(o.wz) + abs(o.y), 0.01)
        self.assertLess(max(z) - min(z), 0.003, "chassis height moved: wheels hop")

    def test_ice_turns_late_and_drifts(self):
        """A hard turn at speed: on pavement the yaw rate is there at once
        (below the 2 rad/s asked: a skid steer scrubs); on ice it lags, and
        the robot cannot hold its speed in the turn but slides sideways."""
        got = {}
        for mu in (0.9, 0.08):
            p = Plant(support.flat(mu))
            drive(p, (1.0, 0.0), 2.0)
            wz = []
            o = drive(p, (1.0, 2.0), 3.0, lambda p, _: wz.append(p.odometry(0).wz))
            reach = next((k + 1) * p.period for k, w in enumerate(wz) if w >= 1.2)
            got[mu] = (reach, wz[4], o.vx, o.vy)
        pave, ice = got[0.9], got[0.08]
        self.assertLessEqual(pave[0], 0.45)  # the command ramps to 2 rad/s in 1/3 s
        self.assertGreaterEqual(ice[0], pave[0] + 0.2)
        self.assertLess(ice[1], 0.65 * pave[1])  # yaw rate after 0.5 s
        self.assertGreater(pave[2], 0.9)
        self.assertLess(ice[2], 0.5)
        self.assertGreater(abs(ice[3]), 0.2)

    def test_ice_accelerates_at_mu_g(self):
        p = Plant(support.flat(0.08))
        o = drive(p, (2.0, 0.0), 1.0)
        self.assertLess(o.vx, 0.08 * 9.81 * 1.0 + 0.05)
        self.assertGreater(o.vx, 0.5)

    def test_wheels_stay_down_while_sliding(self):
        for mu in (0.9, 0.08):
            p = Plant(support.flat(mu))
            z, contacts = [], set()

            def watch(p, _):
                z.append(p.odometry(0).z)
                contacts.add(int(p.world.data.ncon))

            drive(p, (1.5, 2.5), 4.0, watch)
            drive(p, (-0.5, -2.5), 2.0, watch)
            with self.subTest(mu=mu):
                self.assertLess(max(z) - min(z), 0.003)
                self.assertEqual(contacts, {4})  # every wheel on the ground at every tick

    def test_friction_change_applies_at_its_time(self):
        s = support.flat(0.9, terrain="pavement")
        from grip_sim.scenario import FrictionChange

        s.friction_changes = [FrictionChange(1.0, "pavement", 0.1)]
        p = Plant(s)
        drive(p, (0.0, 0.0), 0.9)
        self.assertEqual(p.terrain_at_robot(0), ("pavement", 0.9))
        drive(p, (0.0, 0.0), 0.2)
        self.assertEqual(p.terrain_at_robot(0), ("pavement", 0.1))
        self.assertEqual(float(p.world.model.geom_friction[p.world.wheel_geoms[0][0], 0]), 0.1)

    def test_collision_fires_once(self):
        p = Plant(support.flat(0.9, obstacles=[Obstacle((2.0, 0.0), 0.3)]))
        events = []
        drive(p, (1.0, 0.0), 4.0, lambda p, ev: events.extend(ev))
        self.assertEqual(len(events), 1, events)
        e = events[0]
        self.assertEqual((e.robot, e.obstacle), (0, 0))
        self.assertAlmostEqual(e.position[0], 1.7, delta=0.1)  # the cylinder's near face
        self.assertGreater(e.speed, 0.8)
        self.assertEqual(p.collisions, [1])
        self.assertLess(p.odometry(0).x, 1.5)  # stopped by it, pushing


if __name__ == "__main__":
    unittest.main()
