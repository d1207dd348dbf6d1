//! Contributions the registry has not answered, kept to be sent again when
//! it can be reached: a robot cut off from the fleet keeps what it learnt
//! and hands it over when it rejoins. Per (robot, terrain, segment) only
//! the newest is kept, since a segment's estimate carries everything its
//! earlier ones did. No I/O: the service sends, this remembers.

use grip_proto::msg::Contribution;
use std::collections::BTreeMap;

type Key = (String, String, u64);

/// Which send a result belongs to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ticket {
    key: Key,
    id: u64,
}

/// Contributions waiting to be sent again: per (robot, terrain, segment)
/// the newest unanswered one, at most `capacity` in all.
#[derive(Debug)]
pub struct Outbox {
    pending: BTreeMap<Key, (u64, Contribution)>,
    next: u64,
    capacity: usize,
}

/// A contribution to send again, with the segment it came from.
pub type Resend = (u64, Contribution);

impl Outbox {
    /// An empty outbox that keeps at most `capacity` contributions (at least 1).
    pub fn new(capacity: usize) -> Self {
        Outbox { pending: BTreeMap::new(), next: 0, capacity: capacity.max(1) }
    }

    /// A contribution about to be sent; it supersedes what is pending for
    /// its segment.
    pub fn send(&mut self, segment: u64, c: &Contribution) -> Ticket {
        let key = (c.robot.clone(), c.terrain.clone(), segment);
        self.pending.remove(&key);
        self.next += 1;
        Ticket { key, id: self.next }
    }

    /// The registry answered (acknowledged or refused): nothing of that
    /// segment up to this send needs sending again.
    pub fn answered(&mut self, t: &Ticket) {
        if self.pending.get(&t.key).is_some_and(|(id, _)| *id <= t.id) {
            self.pending.remove(&t.key);
        }
    }

    /// No answer: keep it, unless something newer of its segment is
    /// already kept. Returns true when the outbox was full and dropped
    /// its oldest contribution to make room.
    pub fn unanswered(&mut self, t: Ticket, c: Contribution) -> bool {
        if self.pending.get(&t.key).is_some_and(|(id, _)| *id > t.id) {
            return false;
        }
        self.pending.insert(t.key, (t.id, c));
        if self.pending.len() > self.capacity {
            let oldest = self.pending.iter().min_by_key(|(_, (id, _))| *id).map(|(k, _)| k.clone());
            if let Some(k) = oldest {
                self.pending.remove(&k);
            }
            return true;
        }
        false
    }

    /// Everything pending, oldest first, to send again (each send takes a
    /// new ticket; what fails again comes back).
    pub fn take_all(&mut self) -> Vec<Resend> {
        let mut all: Vec<(u64, Key, Contribution)> = std::mem::take(&mut self.pending).into_iter().map(|(k, (id, c))| (id, k, c)).collect();
        all.sort_by_key(|(id, _, _)| *id);
        all.into_iter().map(|(_, k, c)| (k.2, c)).collect()
    }

    /// How many contributions are kept to send again.
    pub fn len(&self) -> usize {
        self.pending.len()
    }

    /// Whether no contribution is kept to send again.
    pub fn is_empty(&self) -> bool {
        self.pending.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use grip_proto::{ModelId, SCHEMA_VERSION};

    fn c(robot: &str, terrain: &str, samples: u64) -> Contribution {
        Contribution {
            schema_version: SCHEMA_VERSION,
            model_id: ModelId::from_digest(&[7; 32]),
            terrain: terrain.into(),
            robot: robot.into(),
            alpha: vec![0.0],
            covariance: vec![1.0],
            samples,
            stamp: 0.0,
            fit: None,
        }
    }

    #[test]
    fn an_unanswered_contribution_is_kept_until_a_newer_one_of_its_segment_is_answered() {
        let mut o = Outbox::new(8);
        let t1 = o.send(1, &c("r", "ice", 30));
        assert!(!o.unanswered(t1, c("r", "ice", 30)));
        assert_eq!(o.len(), 1);
        let t2 = o.send(1, &c("r", "ice", 60)); // supersedes the pending one
        assert!(o.is_empty());
        o.answered(&t2);
        assert!(o.is_empty());
        // Another segment on the same terrain is other evidence: kept apart.
        let t3 = o.send(2, &c("r", "ice", 30));
        let t4 = o.send(3, &c("r", "ice", 30));
        o.unanswered(t3, c("r", "ice", 30));
        o.unanswered(t4, c("r", "ice", 31));
        let again = o.take_all();
        assert_eq!(again.iter().map(|(s, c)| (*s, c.samples)).collect::<Vec<_>>(), vec![(2, 30), (3, 31)]);
        assert!(o.is_empty());
    }

    #[test]
    fn results_arriving_out_of_order_keep_the_newest() {
        let mut o = Outbox::new(8);
        let old = o.send(1, &c("r", "ice", 30));
        let new = o.send(1, &c("r", "ice", 60));
        o.unanswered(new.clone(), c("r", "ice", 60));
        o.unanswered(old.clone(), c("r", "ice", 30)); // late failure of the older send
        assert_eq!(o.take_all()[0].1.samples, 60);
        // A late answer to an older send does not clear a newer failure.
        let old = o.send(1, &c("r", "ice", 90));
        let new = o.send(1, &c("r", "ice", 120));
        o.unanswered(new, c("r", "ice", 120));
        o.answered(&old);
        assert_eq!(o.len(), 1);
    }

    #[test]
    fn a_full_outbox_drops_its_oldest() {
        let mut o = Outbox::new(2);
        for (seg, terrain) in [(1, "a"), (2, "b"), (3, "c")] {
            let t = o.send(seg, &c("r", terrain, 30));
            let dropped = o.unanswered(t, c("r", terrain, 30));
            assert_eq!(dropped, seg == 3);
        }
        let kept: Vec<String> = o.take_all().into_iter().map(|(_, c)| c.terrain).collect();
        assert_eq!(kept, vec!["b", "c"]);
    }
}
