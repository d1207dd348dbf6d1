//! The ROS graph as rmw_zenoh keeps it: one liveliness token per node and
//! per publisher or subscription, whose key says everything `ros2 node
//! list` and `ros2 topic info -v` print:
//!
//! ```text
//! @ros2_lv/<domain>/<zid>/<node id>/<node id>/NN/%/<namespace>/<node>
//! @ros2_lv/<domain>/<zid>/<node id>/<entity id>/<MP|MS>/%/<namespace>/<node>/<topic>/<dds type>/<hash>/<qos>
//! ```
//!
//! Names are mangled (`/` -> `%`); an empty namespace or enclave is `%`.

use crate::convention::Distro;
use crate::names::mangle;
use crate::types::RosType;

/// The QoS fields rmw_zenoh's tokens carry that grip sets; the rest
/// (deadline, lifespan, liveliness) stay the ROS defaults.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Reliable delivery; `false` is best effort.
    pub reliable: bool,
    /// Transient local durability (late joiners get the kept samples); `false` is volatile.
    pub transient_local: bool,
    /// Keep-last depth.
    pub depth: u32,
}

impl Qos {
    /// ROS's default profile: reliable, volatile, keep last 10. Commands,
    /// goals and paths use it.
    pub const DEFAULT: Qos = Qos { reliable: true, transient_local: false, depth: 10 };
    /// `rclcpp::SensorDataQoS`: best effort, keep last 5. A best-effort
    /// subscription matches reliable and best-effort odometry publishers alike.
    pub const SENSOR_DATA: Qos = Qos { reliable: false, transient_local: false, depth: 5 };

    /// `<reliability>:<durability>:<history>,<depth>:<deadline>:<lifespan>:<liveliness>`
    /// as rmw_zenoh writes it: a field equal to its default (reliable,
    /// volatile, keep last) is left empty; otherwise the RMW enum value
    /// (best effort 2, transient local 1).
    pub fn encode(&self) -> String {
        let reliability = if self.reliable { "" } else { "2" };
        let durability = if self.transient_local { "1" } else { "" };
        format!("{reliability}:{durability}:,{}:,:,:,,", self.depth)
    }
}

/// A publisher (`MP`) or a subscription (`MS`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndpointKind {
    /// A publisher: `MP` in the token.
    Publisher,
    /// A subscription: `MS` in the token.
    Subscription,
}

/// A node as the graph knows it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeInfo {
    /// The node's `ROS_DOMAIN_ID`.
    pub domain: u32,
    /// The robot's ROS 2 release, which decides the type hashes in endpoint tokens.
    pub distro: Distro,
    /// The Zenoh session's id, as Zenoh prints it.
    pub zid: String,
    /// The node's id in its Zenoh session: the `<node id>` of every token it holds.
    pub id: u32,
    /// Normalised (`/` for the root).
    pub namespace: String,
    /// The node name, one token (e.g. `grip_planner`).
    pub name: String,
}

/// The first chunk of every rmw_zenoh graph token.
const GRAPH_SPACE: &str = "@ros2_lv";

/// Every graph token of one ROS domain.
pub fn domain_tokens(domain: u32) -> String {
    format!("{GRAPH_SPACE}/{domain}/**")
}

impl NodeInfo {
    fn prefix(&self, entity: u32, kind: &str) -> String {
        let ns = if self.namespace == "/" { "%".to_owned() } else { mangle(&self.namespace) };
        format!("{GRAPH_SPACE}/{}/{}/{}/{entity}/{kind}/%/{ns}/{}", self.domain, self.zid, self.id, self.name)
    }

    /// The node's own token.
    pub fn token(&self) -> String {
        self.prefix(self.id, "NN")
    }

    /// An endpoint's token; `topic` is fully qualified.
    pub fn endpoint_token(&self, entity: u32, kind: EndpointKind, topic: &str, ty: &RosType, qos: Qos) -> String {
        let kind = match kind {
            EndpointKind::Publisher => "MP",
            EndpointKind::Subscription => "MS",
        };
        format!("{}/{}/{}/{}/{}", self.prefix(entity, kind), mangle(topic), ty.dds_name(), self.distro.type_hash(ty), qos.encode())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::types::TWIST_STAMPED;

    #[test]
    fn tokens_have_rmw_zenohs_layout() {
        let node = NodeInfo {
            domain: 0,
            distro: Distro::Jazzy,
            zid: "9ad20db4c929c8189ca587de2f90c2e2".into(),
            id: 3,
            namespace: "/site_a/bot1".into(),
            name: "grip_planner".into(),
        };
        assert_eq!(node.token(), "@ros2_lv/0/9ad20db4c929c8189ca587de2f90c2e2/3/3/NN/%/%site_a%bot1/grip_planner");
        let t = node.endpoint_token(4, EndpointKind::Publisher, "/site_a/bot1/cmd_vel", &TWIST_STAMPED, Qos::DEFAULT);
        assert_eq!(
            t,
            "@ros2_lv/0/9ad20db4c929c8189ca587de2f90c2e2/3/4/MP/%/%site_a%bot1/grip_planner/%site_a%bot1%cmd_vel/\
             geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64/::,10:,:,:,,"
        );
        let root = NodeInfo { namespace: "/".into(), distro: Distro::Humble, ..node };
        assert!(root.token().ends_with("/NN/%/%/grip_planner"));
        assert!(root
            .endpoint_token(5, EndpointKind::Subscription, "/odom", &TWIST_STAMPED, Qos::SENSOR_DATA)
            .ends_with("/TypeHashNotSupported/2::,5:,:,:,,"));
    }
}
