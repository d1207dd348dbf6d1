//! What the CDR fuzz target (`proto/fuzz`, `cdr_messages`) and the suite's
//! short run (`proto/tests/fuzz_smoke.rs`) feed every input to: each ROS 2
//! decoder. None may panic, and what one accepts must survive a round trip.
//! CDR carries raw doubles, NaN included (the conversions refuse the
//! non-finite fields they use), so "the same" is compared as printed: NaN
//! is not equal to itself.

use crate::attachment::Attachment;
use crate::cdr::{self, CdrError};
use crate::convention::{Convention, Distro};
use crate::types::{ODOMETRY, TWIST, TWIST_STAMPED};

fn same<T: std::fmt::Debug>(again: Result<T, CdrError>, first: &T) {
    assert_eq!(again.map(|a| format!("{a:?}")).ok(), Some(format!("{first:?}")), "CDR did not survive a round trip");
}

/// Every CDR decoder, the attachment and the key check on the same bytes.
pub fn cdr_messages(bytes: &[u8]) {
    if let Ok(o) = cdr::decode_odometry(bytes) {
        same(cdr::decode_odometry(&cdr::encode_odometry(&o)), &o);
    }
    if let Ok(t) = cdr::decode_twist(bytes) {
        same(cdr::decode_twist(&cdr::encode_twist(&t)), &t);
    }
    if let Ok(t) = cdr::decode_twist_stamped(bytes) {
        same(cdr::decode_twist_stamped(&cdr::encode_twist_stamped(&t)), &t);
    }
    if let Ok(p) = cdr::decode_pose_stamped(bytes) {
        same(cdr::decode_pose_stamped(&cdr::encode_pose_stamped(&p)), &p);
    }
    if let Ok(p) = cdr::decode_path(bytes) {
        same(cdr::decode_path(&cdr::encode_path(&p)), &p);
    }
    if let Ok(s) = cdr::decode_string(bytes) {
        same(cdr::decode_string(&cdr::encode_string(&s)), &s);
    }
    if let Ok(a) = Attachment::decode(bytes) {
        assert_eq!(Attachment::decode(&a.encode()).ok(), Some(a), "attachment did not survive a round trip");
    }
    if let Ok(key) = std::str::from_utf8(bytes) {
        let c = Convention::RmwZenoh { domain: 0, distro: Distro::Jazzy };
        if let Ok(ty) = c.check_key(key, "/b/cmd_vel", &[&TWIST_STAMPED, &TWIST, &ODOMETRY]) {
            assert_eq!(c.topic_key("/b/cmd_vel", ty), key, "an accepted key must be the one grip would build");
        }
    }
}
