//! JSON Schemas of every wire message, generated from the Rust types. The
//! checked-in copies under `proto/schemas/` are what the Python plant and
//! Foxglove read; a test fails when they are stale. Regenerate with
//! `GRIP_BLESS=1 cargo nextest run -p grip-proto`.

use crate::msg::*;
use crate::wire::Message;

fn schema_of<M: Message>() -> (&'static str, String) {
    let schema = schemars::schema_for!(M);
    let mut text = serde_json::to_string_pretty(&schema).unwrap_or_default();
    text.push('\n');
    (M::NAME, text)
}

/// `(message name, schema JSON)` for every message, in a fixed order.
pub fn all() -> Vec<(&'static str, String)> {
    vec![
        schema_of::<Odometry>(),
        schema_of::<Twist>(),
        schema_of::<TerrainLabel>(),
        schema_of::<Collision>(),
        schema_of::<Transition>(),
        schema_of::<CoeffEstimate>(),
        schema_of::<AdaptedWeights>(),
        schema_of::<EstimatorState>(),
        schema_of::<Health>(),
        schema_of::<Contribution>(),
        schema_of::<ContributionAck>(),
        schema_of::<ContributionRecord>(),
        schema_of::<RegistryEntry>(),
        schema_of::<EntryReports>(),
        schema_of::<MatchRequest>(),
        schema_of::<MatchReply>(),
        schema_of::<Goal>(),
        schema_of::<PlanSummary>(),
    ]
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::path::Path;

    #[test]
    fn checked_in_schemas_are_fresh() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas");
        let bless = std::env::var_os("GRIP_BLESS").is_some();
        let mut stale = Vec::new();
        for (name, text) in all() {
            let path = dir.join(format!("{name}.json"));
            if bless {
                std::fs::create_dir_all(&dir).unwrap();
                std::fs::write(&path, &text).unwrap();
            } else if std::fs::read_to_string(&path).ok().as_deref() != Some(text.as_str()) {
                stale.push(name);
            }
        }
        assert!(stale.is_empty(), "stale schemas {stale:?}: run GRIP_BLESS=1 cargo nextest run -p grip-proto");
        let files = std::fs::read_dir(&dir).unwrap().count();
        assert_eq!(files, all().len(), "proto/schemas holds a file for a message that no longer exists");
    }
}
