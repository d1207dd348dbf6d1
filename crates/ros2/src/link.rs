//! The Zenoh side of a ROS 2 robot: a node of grip's in the robot's ROS
//! graph, its publishers (each sample with rmw_zenoh's attachment) and
//! subscriptions. With the bridge convention there is no graph to join
//! (zenoh-bridge-ros2dds announces the DDS side itself) and no attachment.

use crate::attachment::{Attachment, GID_LEN};
use crate::config::RosRobot;
use crate::convention::Convention;
use crate::graph::{EndpointKind, NodeInfo, Qos};
use crate::types::RosType;
use crate::Refusal;
use grip_proto::msg::Odometry;
use sha2::{Digest, Sha256};
use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::sample::Sample;
use zenoh::Session;

/// Node and endpoint ids, unique in this process (and so per Zenoh session).
static NEXT_ENTITY: AtomicU32 = AtomicU32::new(0);

fn next_entity() -> u32 {
    NEXT_ENTITY.fetch_add(1, Ordering::Relaxed)
}

/// One of grip's nodes in one robot's ROS graph.
#[derive(Debug)]
pub struct RosNode {
    session: Session,
    convention: Convention,
    /// None with the bridge convention.
    info: Option<NodeInfo>,
    _token: Option<LivelinessToken>,
}

impl RosNode {
    /// Declares node `name` in `robot`'s namespace (and, with rmw_zenoh,
    /// its liveliness token).
    pub async fn declare(session: &Session, robot: &RosRobot, name: &str) -> zenoh::Result<RosNode> {
        crate::names::node_name(name).map_err(|e| e.detail)?;
        let info = match robot.convention {
            Convention::RmwZenoh { domain, distro } => Some(NodeInfo {
                domain,
                distro,
                zid: session.zid().to_string(),
                id: next_entity(),
                namespace: robot.namespace.clone(),
                name: name.to_owned(),
            }),
            Convention::Bridge { .. } => None,
        };
        let token = match &info {
            Some(info) => Some(session.liveliness().declare_token(info.token()).await?),
            None => None,
        };
        Ok(RosNode { session: session.clone(), convention: robot.convention.clone(), info, _token: token })
    }

    async fn endpoint_token(
        &self,
        entity: u32,
        kind: EndpointKind,
        topic: &str,
        ty: &RosType,
        qos: Qos,
    ) -> zenoh::Result<Option<LivelinessToken>> {
        match &self.info {
            Some(info) => Ok(Some(self.session.liveliness().declare_token(info.endpoint_token(entity, kind, topic, ty, qos)).await?)),
            None => Ok(None),
        }
    }

    /// A publisher of `ty` on `topic` (fully qualified).
    pub async fn publisher(&self, topic: &str, ty: &'static RosType, qos: Qos) -> zenoh::Result<RosPublisher> {
        let key = self.convention.topic_key(topic, ty);
        let entity = next_entity();
        let token = self.endpoint_token(entity, EndpointKind::Publisher, topic, ty, qos).await?;
        let publisher = self.session.declare_publisher(key.clone()).await?;
        let mut gid = [0u8; GID_LEN];
        let digest = Sha256::digest(format!("{}/{entity}", self.session.zid()));
        gid.copy_from_slice(&digest[..GID_LEN]);
        let attach = self.info.is_some();
        Ok(RosPublisher { publisher, key, topic: topic.to_owned(), gid, attach, seq: AtomicI64::new(0), _token: token })
    }

    /// A subscription of `topic`, announced in the graph as of type `ty`.
    /// With rmw_zenoh it takes any type and hash, for
    /// [`Convention::check_key`] to judge.
    pub async fn subscriber(&self, topic: &str, ty: &'static RosType, qos: Qos) -> zenoh::Result<RosSubscriber> {
        // Subscribed before it is announced: whoever sees the subscription
        // in the graph may publish to it and be heard.
        let subscriber = self.session.declare_subscriber(self.convention.subscription(topic)).await?;
        let token = self.endpoint_token(next_entity(), EndpointKind::Subscription, topic, ty, qos).await?;
        Ok(RosSubscriber { subscriber, topic: topic.to_owned(), convention: self.convention.clone(), _token: token })
    }
}

/// Publishes CDR on one topic.
#[derive(Debug)]
pub struct RosPublisher {
    publisher: Publisher<'static>,
    key: String,
    topic: String,
    gid: [u8; GID_LEN],
    attach: bool,
    seq: AtomicI64,
    _token: Option<LivelinessToken>,
}

impl RosPublisher {
    /// The Zenoh key every sample is put on.
    pub fn key(&self) -> &str {
        &self.key
    }
    /// The fully qualified ROS topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Puts one CDR sample, with rmw_zenoh's attachment (sequence numbers from 1).
    pub async fn put(&self, cdr: Vec<u8>) -> zenoh::Result<()> {
        let put = self.publisher.put(cdr);
        if !self.attach {
            return put.await;
        }
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        let a = Attachment {
            sequence_number: self.seq.fetch_add(1, Ordering::Relaxed) + 1,
            source_timestamp_ns: i64::try_from(now.as_nanos()).unwrap_or(i64::MAX),
            gid: self.gid,
        };
        put.attachment(a.encode().to_vec()).await
    }
}

/// Receives samples of one topic. Its graph token lives as long as it
/// does: keep the whole value (the fields are private so that a closure
/// cannot capture the subscriber alone and drop the token).
#[derive(Debug)]
pub struct RosSubscriber {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    topic: String,
    convention: Convention,
    _token: Option<LivelinessToken>,
}

impl RosSubscriber {
    /// The Zenoh subscriber itself, borrowed: its graph token lives as long as this value does.
    pub fn subscriber(&self) -> &Subscriber<FifoChannelHandler<Sample>> {
        &self.subscriber
    }

    /// The next sample; None once the session is closed.
    pub async fn recv(&self) -> Option<Sample> {
        self.subscriber.recv_async().await.ok()
    }

    /// The fully qualified ROS topic.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Which of `accepted` the sample is ([`Convention::check_key`]).
    pub fn type_of(&self, sample: &Sample, accepted: &[&'static RosType]) -> Result<&'static RosType, Refusal> {
        self.convention.check_key(sample.key_expr().as_str(), &self.topic, accepted)
    }
}

/// The sample's rmw_zenoh attachment: None when it has none (a bridge, a
/// plain Zenoh client), an error when it has one that is not rmw_zenoh's.
pub fn attachment_of(sample: &Sample) -> Option<Result<Attachment, Refusal>> {
    sample.attachment().map(|a| Attachment::decode(&a.to_bytes()))
}

/// A sample of `robot`'s odometry topic as grip odometry, what ingest and
/// the planner both take: the key checked, then numbered by its rmw_zenoh
/// attachment or, without a usable one, by `next()` (the receiver's own
/// count, taken only for samples past the key check). An attachment that is
/// not rmw_zenoh's comes back beside the odometry: the sample is still used.
pub fn odometry(robot: &RosRobot, sample: &Sample, next: impl FnOnce() -> u64) -> Result<(Odometry, Option<Refusal>), Refusal> {
    robot.convention.check_key(sample.key_expr().as_str(), &robot.odom, &[&crate::types::ODOMETRY])?;
    let (attached, bad_attachment) = match attachment_of(sample) {
        Some(Ok(a)) => (u64::try_from(a.sequence_number).ok(), None),
        Some(Err(e)) => (None, Some(e)),
        None => (None, None),
    };
    let seq = attached.unwrap_or_else(next);
    let odom = crate::convert::odometry(&robot.name, &robot.odom, &sample.payload().to_bytes(), seq)?;
    Ok((odom, bad_attachment))
}
