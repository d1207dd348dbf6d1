//! A robot the planner drives over ROS 2: odometry from its odometry topic,
//! goals from its `goal_pose`, commands out as `Twist` or `TwistStamped`
//! on its `cmd_vel`, the nominal plan as `nav_msgs/Path`. Everything ROS is
//! `grip_ros2`'s; this only wires it to a robot's loop.

use anyhow::{anyhow, Result};
use grip_proto::msg::{Goal, Odometry};
use grip_ros2::config::RosRobot;
use grip_ros2::graph::Qos;
use grip_ros2::link::{self, RosNode, RosPublisher, RosSubscriber};
use grip_ros2::{convert, types, Refusal};
use grip_runtime::zenoh::sample::Sample;
use grip_runtime::zenoh::Session;
use std::sync::atomic::{AtomicU64, Ordering};

#[derive(Debug)]
pub(crate) struct RosIo {
    /// The robot's entry in the ROS 2 robots file: topics, frames, command type.
    pub robot: RosRobot,
    node: RosNode,
    cmd: RosPublisher,
    plan: RosPublisher,
    /// Odometry samples without an attachment are numbered here.
    received: AtomicU64,
}

impl RosIo {
    /// Joins the robot's ROS graph as node `grip_planner`, publishing its
    /// commands (reliable, as ROS publishes commands) and plans.
    pub async fn new(session: &Session, robot: RosRobot) -> Result<RosIo> {
        let fail = |e: grip_runtime::zenoh::Error| anyhow!("ROS 2 robot {}: {e}", robot.name);
        let node = RosNode::declare(session, &robot, "grip_planner").await.map_err(fail)?;
        let cmd = node.publisher(&robot.cmd_vel, robot.cmd_type.ros_type(), Qos::DEFAULT).await.map_err(fail)?;
        let plan = node.publisher(&robot.plan, &types::PATH, Qos::DEFAULT).await.map_err(fail)?;
        tracing::info!(robot = robot.name, odom = robot.odom, cmd = cmd.key(), "driving a ROS 2 robot");
        Ok(RosIo { robot, node, cmd, plan, received: AtomicU64::new(0) })
    }

    /// Subscribes to the robot's odometry topic (`nav_msgs/Odometry`,
    /// sensor-data QoS).
    pub async fn subscribe_odometry(&self) -> Result<RosSubscriber> {
        let topic = &self.robot.odom;
        self.node.subscriber(topic, &types::ODOMETRY, Qos::SENSOR_DATA).await.map_err(|e| anyhow!("subscribing to {topic}: {e}"))
    }

    /// Subscribes to the robot's goal topic (`geometry_msgs/PoseStamped`).
    pub async fn subscribe_goals(&self) -> Result<RosSubscriber> {
        let topic = &self.robot.goal;
        self.node.subscriber(topic, &types::POSE_STAMPED, Qos::DEFAULT).await.map_err(|e| anyhow!("subscribing to {topic}: {e}"))
    }

    /// The sample as grip odometry, numbered by its attachment where it has one.
    pub fn odometry(&self, sample: &Sample) -> Result<Odometry, Refusal> {
        let next = || self.received.fetch_add(1, Ordering::Relaxed) + 1;
        link::odometry(&self.robot, sample, next).map(|(odom, _)| odom)
    }

    /// The goal pose sample as a one-waypoint goal reached within
    /// `tolerance` (m); refused if it is not a `PoseStamped` in the robot's
    /// odometry frame.
    pub fn goal(&self, sample: &Sample, tolerance: f64) -> Result<Goal, Refusal> {
        let r = &self.robot;
        r.convention.check_key(sample.key_expr().as_str(), &r.goal, &[&types::POSE_STAMPED])?;
        convert::goal(&r.name, &r.goal, &sample.payload().to_bytes(), &r.odom_frame, tolerance)
    }

    /// Publishes a command (m/s forward, rad/s yaw) on `cmd_vel`, as the
    /// robots file's `Twist` or `TwistStamped` (the latter stamped `stamp`, s).
    pub async fn command(&self, linear: f64, angular: f64, stamp: f64) -> Result<()> {
        let r = &self.robot;
        let cdr = convert::command(r.cmd_type, linear, angular, stamp, &r.base_frame);
        self.cmd.put(cdr).await.map_err(|e| anyhow!("publishing {}: {e}", self.cmd.topic()))
    }

    /// Publishes the nominal path (world x, y per step, m) as `nav_msgs/Path`
    /// in the odometry frame.
    pub async fn path(&self, nominal: &[[f64; 2]], stamp: f64) -> Result<()> {
        let cdr = convert::path(nominal, stamp, &self.robot.odom_frame);
        self.plan.put(cdr).await.map_err(|e| anyhow!("publishing {}: {e}", self.plan.topic()))
    }
}
