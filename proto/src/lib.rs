//! Everything that crosses a process boundary in grip: the identity every
//! coefficient vector carries (alpha means nothing under another basis),
//! wire messages with validation, key expressions and JSON Schemas. One
//! definition of each; no I/O. ROS 2 (CDR, rmw_zenoh keys) is `grip-ros2`.

#![warn(missing_docs)]

#[doc(hidden)]
pub mod fuzzing;
pub mod keys;
pub mod msg;
pub mod names;
pub mod order;
pub mod schema;
pub mod shard;
pub mod wire;

pub use keys::Keys;
pub use names::check_name;
pub use shard::Shard;
pub use wire::{decode, encode, DecodeError, Message, MAX_CONTRIBUTORS};

use serde::{Deserialize, Serialize};
use std::fmt;
use thiserror::Error;

/// Version stamped on every message and manifest of this crate's formats.
/// History: 1 — first format (model manifest, fleet messages).
pub const SCHEMA_VERSION: u32 = 1;

/// A trained model's identity: the first 16 bytes of SHA-256 over its
/// weights and manifest, as 32 lowercase hex digits (safe in Zenoh keys).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(try_from = "String", into = "String")]
pub struct ModelId(String);
/// Why a string is not a [`ModelId`]: an id is exactly [`ModelId::HEX_LEN`]
/// lowercase hex digits.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("model id must be {len} lowercase hex digits, got {got:?}")]
pub struct ModelIdError {
    len: usize,
    got: String,
}

impl ModelId {
    /// Length of an id in hex digits: the first 16 bytes of the digest.
    pub const HEX_LEN: usize = 32;

    /// The id of `digest` (the SHA-256 over the model's weights and manifest):
    /// its first 16 bytes as lowercase hex. A digest shorter than 16 bytes
    /// gives a shorter id, which deserialising would refuse.
    pub fn from_digest(digest: &[u8]) -> Self {
        let hex: String = digest.iter().take(Self::HEX_LEN / 2).map(|b| format!("{b:02x}")).collect();
        ModelId(hex)
    }

    /// The id's lowercase hex digits, as they appear in keys, manifests and
    /// messages.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl TryFrom<String> for ModelId {
    type Error = ModelIdError;
    fn try_from(s: String) -> Result<Self, Self::Error> {
        let ok = s.len() == Self::HEX_LEN && s.bytes().all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
        if ok {
            Ok(ModelId(s))
        } else {
            Err(ModelIdError { len: Self::HEX_LEN, got: s })
        }
    }
}

impl From<ModelId> for String {
    fn from(id: ModelId) -> String {
        id.0
    }
}

impl fmt::Display for ModelId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn model_id_round_trips_and_rejects_garbage() {
        let id = ModelId::from_digest(&[0xab; 32]);
        assert_eq!(id.as_str().len(), 32);
        let json = serde_json::to_string(&id).unwrap();
        assert_eq!(serde_json::from_str::<ModelId>(&json).unwrap(), id);
        assert!(serde_json::from_str::<ModelId>("\"ABC\"").is_err());
        assert!(ModelId::try_from("g".repeat(32)).is_err());
    }
}
