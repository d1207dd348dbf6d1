//! Decoding with validation: every sample a service receives goes through
//! [`decode`], which refuses it with a reason that becomes a counter label,
//! before any state is touched.

use crate::msg::*;
use crate::names::check_name;
use crate::SCHEMA_VERSION;
use schemars::JsonSchema;
use serde::de::DeserializeOwned;
use serde::Serialize;
use thiserror::Error;

/// Largest payload any grip message may have. A transition is ~300 B, the
/// largest legitimate message (a match request) a few tens of KiB.
pub const MAX_PAYLOAD: usize = 1 << 20;

/// Zenoh's receive limit on every link of a grip process: a fragmented
/// message larger than this is dropped while it is reassembled, before it
/// is copied or decoded (Zenoh's own default is 1 GiB). The room above
/// [`MAX_PAYLOAD`] is for the key expression, attachment and framing.
pub const LINK_RX_LIMIT: usize = MAX_PAYLOAD + (64 << 10);

/// Largest coefficient count a message may carry (covariance is k x k).
pub const MAX_COEFFS: usize = 64;
/// Robots a registry entry names as its contributors (the oldest are dropped beyond it).
pub const MAX_CONTRIBUTORS: usize = 64;

/// Largest weight count an `AdaptedWeights` may carry: as JSON, ~12 bytes
/// a value, it must stay under [`MAX_PAYLOAD`].
pub const MAX_PARAMS: usize = 65_536;

/// Why a sample was refused. [`DecodeError::reason`] is a stable label for counters.
#[derive(Debug, Error, PartialEq)]
pub enum DecodeError {
    /// The payload (of this many bytes) exceeds [`MAX_PAYLOAD`]; reason
    /// `too_large`.
    #[error("payload of {0} bytes exceeds the {MAX_PAYLOAD}-byte limit")]
    TooLarge(usize),
    /// Not valid JSON, or not this message type's (a missing, unknown or
    /// mistyped field, `null` for a number); reason `bad_json`.
    #[error("not valid JSON for {message}: {detail}")]
    Json {
        /// The message type expected ([`Message::NAME`]).
        message: &'static str,
        /// serde_json's account of what is wrong, with line and column.
        detail: String,
    },
    /// Parsed, but with a `schema_version` this build does not speak
    /// ([`crate::SCHEMA_VERSION`]); reason `schema_version`.
    #[error("{message} has schema_version {got}, this build speaks {SCHEMA_VERSION}")]
    SchemaVersion {
        /// The message type ([`Message::NAME`]).
        message: &'static str,
        /// The `schema_version` the message carried.
        got: u32,
    },
    /// Parsed, but a field failed the message's [`Message::validate`] check;
    /// reason `invalid_field`.
    #[error("{message}.{field}: {why}")]
    Invalid {
        /// The message type ([`Message::NAME`]).
        message: &'static str,
        /// The field that failed (`state`, `covariance`, `reports.robot`...).
        field: &'static str,
        /// What is wrong with it.
        why: String,
    },
}

impl DecodeError {
    /// A stable snake_case label for counters and logs: `too_large`,
    /// `bad_json`, `schema_version` or `invalid_field`.
    pub fn reason(&self) -> &'static str {
        match self {
            DecodeError::TooLarge(_) => "too_large",
            DecodeError::Json { .. } => "bad_json",
            DecodeError::SchemaVersion { .. } => "schema_version",
            DecodeError::Invalid { .. } => "invalid_field",
        }
    }
}

/// A wire message: serde, a JSON Schema, and a validity check.
pub trait Message: Serialize + DeserializeOwned + JsonSchema {
    /// Name of the message and of its schema file.
    const NAME: &'static str;
    /// The message's `schema_version` field, which [`check`] compares with
    /// [`crate::SCHEMA_VERSION`].
    fn schema_version(&self) -> u32;
    /// Field-level checks beyond what the types say (finite numbers, sizes, names).
    fn validate(&self) -> Result<(), (&'static str, String)>;
}

/// Parses, checks the schema version and validates.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    if bytes.len() > MAX_PAYLOAD {
        return Err(DecodeError::TooLarge(bytes.len()));
    }
    let msg: M = serde_json::from_slice(bytes).map_err(|e| DecodeError::Json { message: M::NAME, detail: e.to_string() })?;
    check(msg)
}

/// What [`decode`] checks after parsing: the schema version and the
/// message's own validation (for messages parsed some other way, such as
/// a line of a registry snapshot).
pub fn check<M: Message>(msg: M) -> Result<M, DecodeError> {
    if msg.schema_version() != SCHEMA_VERSION {
        return Err(DecodeError::SchemaVersion { message: M::NAME, got: msg.schema_version() });
    }
    msg.validate().map_err(|(field, why)| DecodeError::Invalid { message: M::NAME, field, why })?;
    Ok(msg)
}

/// Serialises a message. Our types always serialise; non-finite floats
/// (which JSON cannot carry) come out as `null` and fail [`decode`].
pub fn encode<M: Message>(msg: &M) -> Vec<u8> {
    serde_json::to_vec(msg).unwrap_or_default()
}

type Check = Result<(), (&'static str, String)>;

fn finite(field: &'static str, v: f64) -> Check {
    if v.is_finite() {
        Ok(())
    } else {
        Err((field, format!("{v} is not finite")))
    }
}

fn all_finite(field: &'static str, v: &[f64]) -> Check {
    match v.iter().position(|x| !x.is_finite()) {
        None => Ok(()),
        Some(i) => Err((field, format!("element {i} is {} (not finite)", v[i]))),
    }
}

fn len(field: &'static str, v: &[f64], want: usize) -> Check {
    if v.len() == want {
        Ok(())
    } else {
        Err((field, format!("has {} elements, expected {want}", v.len())))
    }
}

fn name(field: &'static str, v: &str) -> Check {
    check_name(field, v).map_err(|e| (field, e.to_string()))
}

fn opt_name(field: &'static str, v: &Option<String>) -> Check {
    v.as_deref().map_or(Ok(()), |v| name(field, v))
}

/// alpha of k in 1..=MAX_COEFFS and a k x k symmetric covariance with a
/// positive diagonal.
fn coefficients(alpha: &[f64], covariance: &[f64]) -> Check {
    let k = alpha.len();
    if k == 0 || k > MAX_COEFFS {
        return Err(("alpha", format!("has {k} coefficients, expected 1..={MAX_COEFFS}")));
    }
    all_finite("alpha", alpha)?;
    len("covariance", covariance, k * k)?;
    all_finite("covariance", covariance)?;
    for i in 0..k {
        if covariance[i * k + i] <= 0.0 {
            return Err(("covariance", format!("diagonal element {i} is {} (must be > 0)", covariance[i * k + i])));
        }
        for j in 0..i {
            let (a, b) = (covariance[i * k + j], covariance[j * k + i]);
            if (a - b).abs() > 1e-9 * (1.0 + a.abs().max(b.abs())) {
                return Err(("covariance", format!("not symmetric at ({i},{j}): {a} vs {b}")));
            }
        }
    }
    Ok(())
}

macro_rules! message {
    ($t:ty, $name:literal, |$m:ident| $body:block) => {
        impl Message for $t {
            const NAME: &'static str = $name;
            fn schema_version(&self) -> u32 {
                self.schema_version
            }
            fn validate(&self) -> Check {
                let $m = self;
                $body
            }
        }
    };
}

message!(Odometry, "Odometry", |m| {
    name("robot", &m.robot)?;
    finite("stamp", m.stamp)?;
    all_finite("pose", &[m.pose.x, m.pose.y, m.pose.yaw])?;
    all_finite("twist", &[m.twist.vx, m.twist.vy, m.twist.wz])?;
    opt_name("terrain", &m.terrain)
});

message!(Twist, "Twist", |m| {
    name("robot", &m.robot)?;
    finite("stamp", m.stamp)?;
    all_finite("linear/angular", &[m.linear, m.angular])
});

message!(TerrainLabel, "TerrainLabel", |m| {
    name("robot", &m.robot)?;
    finite("stamp", m.stamp)?;
    name("terrain", &m.terrain)
});

message!(Collision, "Collision", |m| {
    name("robot", &m.robot)?;
    all_finite("stamp/position/speed", &[m.stamp, m.position[0], m.position[1], m.speed])
});

message!(Transition, "Transition", |m| {
    name("robot", &m.robot)?;
    finite("stamp", m.stamp)?;
    if !(m.dt > 0.0 && m.dt <= 10.0) {
        return Err(("dt", format!("{} is outside (0, 10] s", m.dt)));
    }
    len("state", &m.state, STATE_DIM)?;
    len("control", &m.control, CONTROL_DIM)?;
    len("next", &m.next, STATE_DIM)?;
    all_finite("state", &m.state)?;
    all_finite("control", &m.control)?;
    all_finite("next", &m.next)?;
    opt_name("terrain", &m.terrain)
});

message!(CoeffEstimate, "CoeffEstimate", |m| {
    name("robot", &m.robot)?;
    opt_name("terrain", &m.terrain)?;
    coefficients(&m.alpha, &m.covariance)?;
    all_finite("stamp/prediction_error/nis", &[m.stamp, m.prediction_error, m.nis])
});

message!(AdaptedWeights, "AdaptedWeights", |m| {
    name("robot", &m.robot)?;
    all_finite("stamp/prediction_error", &[m.stamp, m.prediction_error])?;
    if m.params.is_empty() || m.params.len() > MAX_PARAMS {
        return Err(("params", format!("{} values; expected 1 to {MAX_PARAMS}", m.params.len())));
    }
    match m.params.iter().position(|p| !p.is_finite()) {
        Some(i) => Err(("params", format!("params[{i}] is not finite"))),
        None => Ok(()),
    }
});

message!(EstimatorState, "EstimatorState", |m| {
    name("robot", &m.robot)?;
    coefficients(&m.alpha, &m.covariance)
});

message!(Health, "Health", |m| {
    name("service", &m.service)?;
    name("instance", &m.instance)
});

message!(Contribution, "Contribution", |m| {
    name("robot", &m.robot)?;
    name("terrain", &m.terrain)?;
    finite("stamp", m.stamp)?;
    coefficients(&m.alpha, &m.covariance)
});

message!(RegistryEntry, "RegistryEntry", |m| {
    name("terrain", &m.terrain)?;
    if m.version == 0 {
        return Err(("version", "versions count from 1".into()));
    }
    if !(m.drift.is_finite() && m.drift >= 0.0) {
        return Err(("drift", format!("{} is not a finite variance rate >= 0", m.drift)));
    }
    if !(m.spread.is_finite() && m.spread >= 0.0) {
        return Err(("spread", format!("{} is not a finite variance >= 0", m.spread)));
    }
    coefficients(&m.alpha, &m.covariance)
});

message!(EntryReports, "EntryReports", |m| {
    name("terrain", &m.terrain)?;
    if m.version == 0 {
        return Err(("version", "versions count from 1".into()));
    }
    if m.reports.len() > MAX_CONTRIBUTORS {
        return Err(("reports", format!("{} reports, at most {MAX_CONTRIBUTORS}", m.reports.len())));
    }
    let k = m.reports.first().map_or(0, |r| r.alpha.len());
    for r in &m.reports {
        name("reports.robot", &r.robot)?;
        finite("reports.received", r.received)?;
        if r.alpha.len() != k {
            return Err(("reports.alpha", format!("{} coefficients, the first report has {k}", r.alpha.len())));
        }
        coefficients(&r.alpha, &r.covariance)?;
    }
    Ok(())
});

message!(ContributionAck, "ContributionAck", |m| { m.entry.as_ref().map_or(Ok(()), |e| e.validate()) });

message!(ContributionRecord, "ContributionRecord", |m| { m.contribution.validate() });

message!(MatchRequest, "MatchRequest", |m| {
    name("robot", &m.robot)?;
    let k = m.k as usize;
    if k == 0 || k > MAX_COEFFS {
        return Err(("k", format!("{k} is outside 1..={MAX_COEFFS}")));
    }
    len("phi", &m.phi, m.y.len() * k)?;
    if m.y.is_empty() {
        return Err(("y", "is empty".into()));
    }
    all_finite("phi", &m.phi)?;
    all_finite("y", &m.y)
});

message!(MatchReply, "MatchReply", |m| {
    m.scores.iter().try_for_each(|s| name("terrain", &s.terrain).and_then(|_| finite("mse", s.mse)))
});

message!(Goal, "Goal", |m| {
    name("robot", &m.robot)?;
    if m.waypoints.is_empty() || m.waypoints.len() > 1000 {
        return Err(("waypoints", format!("has {} points, expected 1..=1000", m.waypoints.len())));
    }
    for w in &m.waypoints {
        all_finite("waypoints", w)?;
    }
    if !(m.tolerance > 0.0 && m.tolerance.is_finite()) {
        return Err(("tolerance", format!("{} must be > 0", m.tolerance)));
    }
    Ok(())
});

message!(PlanSummary, "PlanSummary", |m| {
    name("robot", &m.robot)?;
    all_finite("command", &m.command)?;
    if let Some(u) = &m.uncertainty {
        all_finite("uncertainty", &[u.trace_covariance, u.cost_spread, u.speed_limit])?;
    }
    Ok(())
});

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn transition() -> Transition {
        Transition {
            schema_version: SCHEMA_VERSION,
            robot: "a".into(),
            seq: 1,
            stamp: 0.0,
            dt: 0.1,
            state: vec![0.0; 6],
            control: vec![0.5, 0.0],
            next: vec![0.05, 0.0, 0.0, 0.5, 0.0, 0.0],
            terrain: None,
        }
    }

    #[test]
    fn good_message_round_trips() {
        let t = transition();
        assert_eq!(decode::<Transition>(&encode(&t)).unwrap(), t);
    }

    #[test]
    fn each_kind_of_bad_input_gets_its_reason() {
        let reason = |b: &[u8]| decode::<Transition>(b).unwrap_err().reason();
        assert_eq!(reason(&vec![b' '; MAX_PAYLOAD + 1]), "too_large");
        assert_eq!(reason(b"\xff\x00garbage"), "bad_json");
        assert_eq!(reason(b"{\"robot\": 3}"), "bad_json");
        let mut t = transition();
        t.schema_version = 99;
        assert_eq!(reason(&encode(&t)), "schema_version");
        let mut t = transition();
        t.next[3] = f64::NAN; // serialises as null: refused as JSON
        assert_eq!(reason(&encode(&t)), "bad_json");
        let json = String::from_utf8(encode(&transition())).unwrap().replace("\"dt\":0.1", "\"dt\":1e999");
        assert_eq!(reason(json.as_bytes()), "bad_json");
        let mut t = transition();
        t.state.pop();
        let err = decode::<Transition>(&encode(&t)).unwrap_err();
        assert_eq!(err.reason(), "invalid_field");
        assert!(err.to_string().contains("Transition.state"), "{err}");
        let mut t = transition();
        t.robot = "a/*".into();
        assert_eq!(reason(&encode(&t)), "invalid_field");
        let mut t = transition();
        t.dt = -0.1;
        assert_eq!(reason(&encode(&t)), "invalid_field");
    }

    #[test]
    fn adapted_weights_need_a_bounded_finite_parameter_vector() {
        let w = AdaptedWeights {
            schema_version: SCHEMA_VERSION,
            robot: "a".into(),
            model_id: crate::ModelId::from_digest(&[1; 32]),
            seq: 3,
            stamp: 0.3,
            prediction_error: 0.01,
            samples: 3,
            steps: 5,
            params: vec![0.5, -1.25, 3.0e-7],
        };
        assert_eq!(decode::<AdaptedWeights>(&encode(&w)).unwrap(), w);
        let refused = |w: &AdaptedWeights| decode::<AdaptedWeights>(&encode(w)).unwrap_err().to_string();
        assert!(refused(&AdaptedWeights { params: vec![], ..w.clone() }).contains("AdaptedWeights.params"));
        assert!(refused(&AdaptedWeights { params: vec![0.0; MAX_PARAMS + 1], ..w.clone() }).contains("params"));
        // f32 overflow: valid f64 JSON that is infinite as f32 is refused too.
        let json = String::from_utf8(encode(&w)).unwrap().replace("-1.25", "1e300");
        assert!(decode::<AdaptedWeights>(json.as_bytes()).is_err());
    }

    #[test]
    fn covariance_must_be_square_symmetric_and_positive() {
        assert!(coefficients(&[1.0, 2.0], &[1.0, 0.0, 0.0, 1.0]).is_ok());
        assert!(coefficients(&[1.0, 2.0], &[1.0, 0.0, 0.0]).is_err());
        assert!(coefficients(&[1.0, 2.0], &[1.0, 0.5, 0.0, 1.0]).is_err());
        assert!(coefficients(&[1.0, 2.0], &[1.0, 0.0, 0.0, -1.0]).is_err());
        assert!(coefficients(&[], &[]).is_err());
    }
}
