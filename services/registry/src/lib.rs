//! The fleet registry: what robots have learned about each terrain, kept
//! per (model id, terrain) as the mean `(alpha, P)` of the robots' reports,
//! so that a robot arriving on a terrain can start from what others
//! learned there.
//!
//! A robot reports a terrain segment by sending a [`Contribution`] (the
//! segment's fit `alpha` of length `k` and its covariance `P`, `k x k`).
//! The registry then, in one durable transaction ([`Store::apply`]):
//!
//! 1. refuses it if its robot sends faster than its rate limit ([`limit`];
//!    checked first, nothing is read or stored), it names another robot
//!    than the key it came on, its model is not served, it rests on too
//!    few samples, its `k` differs from the model's entries, or `P` is not
//!    positive definite or implausible;
//! 2. creates the entry if there is none;
//! 3. otherwise gates it against the mean of the entry's *other* reports
//!    `(a_o, P_o)`: with `d = a - a_o`, it is *inconsistent* and refused
//!    (kept as evidence of a new version) when
//!    `d^T (P_o + P + s I)^-1 d > chi2_quantile(p, k)` (default
//!    `p = 0.999`, `s` the spread between reports);
//! 4. otherwise adds it to the entry's reports (replacing the same robot's
//!    report of the same segment) and makes the entry their random-effects
//!    mean ([`policy`], [`fusion::random_effects_mean`]).
//!
//! Every contribution, refused or not, is kept in the entry's history, and
//! the acknowledgement ([`ContributionAck`]) is sent only after the commit
//! is on disk.
//!
//! # On the bus ([`run`])
//!
//! ```text
//! grip/<fleet>/registry/entry/<model>/<terrain>    get: RegistryEntry (wildcards: one reply per entry)
//! grip/<fleet>/registry/history/<model>/<terrain>  get: one ContributionRecord reply each, oldest first
//! grip/<fleet>/registry/contribute/<robot>         get with Contribution -> ContributionAck
//! grip/<fleet>/registry/match                      get with MatchRequest -> MatchReply
//! ```
//!
//! History queries must switch Zenoh's consolidation off (as
//! [`grip_runtime::get_all`] does): its default keeps one reply per key.
//! Refused queries are answered with an error reply `"<reason>: <detail>"`.
//! Health counters: `contributions.{received,created,fused}`,
//! `contributions.rejected.<reason>` (decode reasons such as `bad_json`,
//! `too_large`, `missing_payload`, and the store's `unknown_model`,
//! `too_few_samples`, `dimension_mismatch`, `not_positive_definite`,
//! `implausible_covariance`, `inconsistent`, `wrong_robot`,
//! `rate_limited`), `match.rejected.<reason>`, `rejected.<reason>` (every
//! refusal, as in every grip service), `queries.{get,history,match}`,
//! `queries.ignored_wildcard`, `errors.store`, `store.unreadable`, `replies.failed`; gauge
//! `store.last_call_ms`. Health turns `degraded` while the store fails.
//!
//! [`Contribution`]: grip_proto::msg::Contribution
//! [`ContributionAck`]: grip_proto::msg::ContributionAck

#![warn(missing_docs)]

pub mod fusion;
pub mod limit;
pub mod policy;
pub mod service;
pub mod store;

pub use fusion::{consistency_gate, random_effects_mean, Estimate, FusionError};
pub use policy::{Policy, Rejection};
pub use service::{run, RegistryOptions};
pub use store::{Store, StoreError};
