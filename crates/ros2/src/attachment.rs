//! The attachment rmw_zenoh puts on every sample, in Zenoh's serialization
//! format: the publisher's sequence number (i64, little endian), the source
//! timestamp (i64 ns since the Unix epoch), and the publisher's 16-byte GID
//! as a sequence (a LEB128 length, 16, then the bytes): 33 bytes in all.
//! rmw_zenoh subscribers need it; grip puts it on what it publishes and
//! reads it, when present, on what it receives.

use crate::Refusal;

/// Length in bytes of a publisher's GID (its globally unique id).
pub const GID_LEN: usize = 16;
/// The encoded size.
pub const LEN: usize = 8 + 8 + 1 + GID_LEN;

/// rmw_zenoh's attachment of one sample (layout in the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's sequence number of this sample; grip's publishers count from 1.
    pub sequence_number: i64,
    /// When the publisher sent the sample, in ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID. grip's are the first 16 bytes of SHA-256 over
    /// `<Zenoh session id>/<entity id>`.
    pub gid: [u8; GID_LEN],
}

impl Attachment {
    /// The [`LEN`] bytes rmw_zenoh puts on the sample.
    pub fn encode(&self) -> [u8; LEN] {
        let mut out = [0u8; LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = GID_LEN as u8;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    /// Reads an attachment; refused as `bad_attachment` unless it is [`LEN`]
    /// bytes with a GID length of 16.
    pub fn decode(bytes: &[u8]) -> Result<Attachment, Refusal> {
        if bytes.len() != LEN || usize::from(bytes[16]) != GID_LEN {
            return Err(Refusal::new(
                "bad_attachment",
                format!("attachment of {} bytes; rmw_zenoh's is {LEN} (i64 sequence, i64 time, 16-byte GID)", bytes.len()),
            ));
        }
        let i64_at = |at: usize| {
            let mut b = [0u8; 8];
            b.copy_from_slice(&bytes[at..at + 8]);
            i64::from_le_bytes(b)
        };
        let mut gid = [0u8; GID_LEN];
        gid.copy_from_slice(&bytes[17..]);
        Ok(Attachment { sequence_number: i64_at(0), source_timestamp_ns: i64_at(8), gid })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn layout_is_zenohs_serialization_and_round_trips() {
        let a = Attachment { sequence_number: 7, source_timestamp_ns: 1_700_000_000_123_456_789, gid: [0xab; GID_LEN] };
        let bytes = a.encode();
        assert_eq!(&bytes[..8], &[7, 0, 0, 0, 0, 0, 0, 0]);
        assert_eq!(bytes[16], 16, "the GID is a sequence with its LEB128 length");
        assert_eq!(Attachment::decode(&bytes).unwrap(), a);
        assert_eq!(Attachment::decode(&bytes[..32]).unwrap_err().reason, "bad_attachment");
        let mut wrong_len = bytes;
        wrong_len[16] = 15;
        assert!(Attachment::decode(&wrong_len).is_err());
    }
}
