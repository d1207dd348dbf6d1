//! What the fuzz targets (`proto/fuzz`, cargo-fuzz with libFuzzer) and the
//! test suite's short run (`tests/fuzz_smoke.rs`) feed every input to: each
//! network decoder grip has. None may panic, and what one accepts must
//! survive a round trip (encode, decode again, equal).

use crate::msg::*;
use crate::order::SeqOrder;
use crate::{decode, encode, Keys, Message};

/// Decodes `bytes` as `M`; an accepted message must re-encode to bytes
/// that decode to the same message.
fn round_trip<M: Message + PartialEq + std::fmt::Debug>(bytes: &[u8]) {
    if let Ok(m) = decode::<M>(bytes) {
        let again = decode::<M>(&encode(&m));
        assert_eq!(again.as_ref().ok(), Some(&m), "{} did not survive a round trip", std::any::type_name::<M>());
    }
}

/// Every JSON message decoder on the same bytes.
pub fn json_messages(bytes: &[u8]) {
    round_trip::<Odometry>(bytes);
    round_trip::<Twist>(bytes);
    round_trip::<TerrainLabel>(bytes);
    round_trip::<Collision>(bytes);
    round_trip::<Transition>(bytes);
    round_trip::<CoeffEstimate>(bytes);
    round_trip::<AdaptedWeights>(bytes);
    round_trip::<EstimatorState>(bytes);
    round_trip::<Health>(bytes);
    round_trip::<Contribution>(bytes);
    round_trip::<RegistryEntry>(bytes);
    round_trip::<EntryReports>(bytes);
    round_trip::<ContributionAck>(bytes);
    round_trip::<ContributionRecord>(bytes);
    round_trip::<MatchRequest>(bytes);
    round_trip::<MatchReply>(bytes);
    round_trip::<Goal>(bytes);
    round_trip::<PlanSummary>(bytes);
}

/// The key parsers on a key that arrived from the network (a query's or a
/// sample's key expression), and the stream order on numbers taken from it.
pub fn keys_and_order(bytes: &[u8]) {
    let Ok(text) = std::str::from_utf8(bytes) else { return };
    let keys = Keys::new("f").unwrap_or_else(|e| panic!("fleet name: {e}"));
    if let Some(robot) = keys.robot_of(text) {
        assert!(crate::check_name("robot", robot).is_ok(), "robot_of gave an unusable name {robot:?}");
    }
    if let Some(robot) = keys.contributor_of(text) {
        assert_eq!(keys.registry_contribute(robot).ok().as_deref(), Some(text), "contributor_of must invert registry_contribute");
    }
    let _ = keys.registry_parts(text);
    let _ = crate::check_name("robot", text);
    let mut order = SeqOrder::default();
    for chunk in bytes.chunks(8) {
        let mut b = [0u8; 8];
        b[..chunk.len()].copy_from_slice(chunk);
        let seq = u64::from_le_bytes(b);
        if order.admit(seq).is_ok() {
            order.take(seq);
        }
    }
}

/// All of the above on one input (the ROS 2 decoders: `grip_ros2::fuzzing`).
pub fn everything(bytes: &[u8]) {
    json_messages(bytes);
    keys_and_order(bytes);
}
