//! Receiving a numbered stream whose publisher may restart.
//!
//! A receiver refuses a number at or below the last one it took (a replay,
//! a late duplicate). Refusing alone wedges it: a restarted publisher counts
//! from 1 again, and one message numbered `u64::MAX` would make every later
//! one stale for good. So a refused number is remembered, and the next
//! number that continues it (a little above it, still at or below the last)
//! is taken as the same stream restarted: the receiver follows the new
//! numbering from there. One message is lost per restart, a replayed
//! duplicate or a lone outlier changes nothing, and no epoch field is
//! needed, so publishers grip did not write (ROS 2 drivers, other clients)
//! recover the same way.

/// How far above a refused number the next one may be and still confirm
/// that the stream restarted (messages lost on the way in between).
pub const RESTART_CONFIRM_STEP: u64 = 16;

/// A number at or below the last one taken, not confirming a restart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stale {
    /// The refused number.
    pub got: u64,
    /// The last number taken.
    pub last: u64,
}

/// What taking a number would mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InOrder {
    /// Above the last one (or the first).
    Next,
    /// Continues a refused number: the publisher restarted its numbering.
    Restarted {
        /// The last number taken under the old numbering.
        last: u64,
    },
}

/// The order of one stream's numbers.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SeqOrder {
    last: Option<u64>,
    refused: Option<u64>,
}

impl SeqOrder {
    /// The last number taken.
    pub fn last(&self) -> Option<u64> {
        self.last
    }

    /// Whether `seq` may be taken. On refusal it is remembered (the only
    /// change) so that its successor can confirm a restart; nothing is taken
    /// until [`SeqOrder::take`], so a message refused later for another
    /// reason leaves the order as it was.
    pub fn admit(&mut self, seq: u64) -> Result<InOrder, Stale> {
        let Some(last) = self.last else { return Ok(InOrder::Next) };
        if seq > last {
            return Ok(InOrder::Next);
        }
        // A duplicate of the last one never confirms anything.
        if seq < last && self.refused.is_some_and(|r| r < seq && seq - r <= RESTART_CONFIRM_STEP) {
            return Ok(InOrder::Restarted { last });
        }
        self.refused = Some(seq);
        Err(Stale { got: seq, last })
    }

    /// Takes `seq` as the last number (after [`SeqOrder::admit`] said yes).
    pub fn take(&mut self, seq: u64) {
        self.last = Some(seq);
        self.refused = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(order: &mut SeqOrder, seqs: &[u64]) -> Vec<Result<InOrder, Stale>> {
        seqs.iter()
            .map(|&s| {
                let r = order.admit(s);
                if r.is_ok() {
                    order.take(s);
                }
                r
            })
            .collect()
    }

    #[test]
    fn a_restarted_publisher_is_followed_after_one_message() {
        let mut o = SeqOrder::default();
        feed(&mut o, &[1, 2, 3, 500]);
        let r = feed(&mut o, &[1, 2, 3]);
        assert_eq!(r, vec![Err(Stale { got: 1, last: 500 }), Ok(InOrder::Restarted { last: 500 }), Ok(InOrder::Next)]);
        assert_eq!(o.last(), Some(3));
    }

    #[test]
    fn the_end_of_the_range_does_not_wedge_the_stream() {
        let mut o = SeqOrder::default();
        feed(&mut o, &[10, 11, u64::MAX]);
        let r = feed(&mut o, &[12, 13, 14]);
        assert_eq!(r[0], Err(Stale { got: 12, last: u64::MAX }));
        assert_eq!((r[1], r[2]), (Ok(InOrder::Restarted { last: u64::MAX }), Ok(InOrder::Next)));
    }

    #[test]
    fn replays_and_lone_outliers_are_refused_and_change_nothing() {
        let mut o = SeqOrder::default();
        feed(&mut o, &[100, 101, 102]);
        // A replayed window: each refused number is not followed by its
        // successor within the step, or the successor is itself old.
        assert!(feed(&mut o, &[101]).iter().all(Result::is_err));
        assert_eq!(feed(&mut o, &[103]), vec![Ok(InOrder::Next)], "the live stream goes on");
        assert!(feed(&mut o, &[50, 90]).iter().all(Result::is_err), "40 above a refused number is not its successor");
        assert!(feed(&mut o, &[103]).iter().all(Result::is_err), "a duplicate of the last is refused");
        assert_eq!(o.last(), Some(103));
    }

    #[test]
    fn admitting_without_taking_keeps_the_order() {
        let mut o = SeqOrder::default();
        feed(&mut o, &[5]);
        assert_eq!(o.admit(6), Ok(InOrder::Next));
        assert_eq!(o.last(), Some(5), "admit alone takes nothing");
        assert_eq!(o.admit(6), Ok(InOrder::Next));
    }
}
