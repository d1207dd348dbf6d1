//! ROS 2 CDR (XCDR1, little or big endian) for the messages grip reads and
//! writes: `nav_msgs/msg/Odometry`, `geometry_msgs/msg/Twist`,
//! `TwistStamped` and `PoseStamped`, `nav_msgs/msg/Path` and
//! `std_msgs/msg/String`. Keys and attachments are [`crate::convention`]'s
//! and [`crate::attachment`]'s.
//!
//! Layout: a 4-byte encapsulation header (`00 01 00 00` = CDR little endian,
//! `00 00 ..` = big endian), then the fields; each primitive is aligned to
//! its size relative to the byte after the header; a string is a u32 length
//! counting its NUL, the bytes, and the NUL.
//!
//! One file: one wire format; the six messages' decoders and encoders share
//! the private bounded `Reader`, the `Writer` and one error type, and about
//! 110 of the lines are tests: round trips, hand-computed offsets and bad
//! input.

use thiserror::Error;

/// Longest string field grip reads (frame ids, terrain labels): a frame id
/// of a megabyte is an attack or a bug, not a frame.
pub const MAX_STRING_LEN: usize = 1024;

/// Why a CDR payload was not decoded, naming the message type and, where
/// known, the field (the conversions count it as `bad_cdr`).
#[derive(Debug, Error, PartialEq, Eq)]
pub enum CdrError {
    /// The payload ended before a field was complete.
    #[error("{message}: payload ends at byte {len} while reading {field} (needs {need} more bytes)")]
    Truncated {
        /// The ROS type being decoded (`package/msg/Name`).
        message: &'static str,
        /// The field being read (e.g. `header.frame_id`).
        field: &'static str,
        /// Length of the payload in bytes, encapsulation header included.
        len: usize,
        /// Bytes missing for the field.
        need: usize,
    },
    /// The encapsulation header is neither CDR little endian (`00 01`) nor big endian (`00 00`).
    #[error("{message}: unsupported encapsulation {0:02x}{1:02x} (expected CDR_LE 0001 or CDR_BE 0000)", .kind[0], .kind[1])]
    Encapsulation {
        /// The ROS type being decoded (`package/msg/Name`).
        message: &'static str,
        /// The header's first two bytes as received.
        kind: [u8; 2],
    },
    /// A field was read but its value is refused: a string of length 0, without
    /// its NUL, not UTF-8 or over [`MAX_STRING_LEN`]; `nanosec` >= 1e9; a pose
    /// count the payload cannot hold.
    #[error("{message}.{field}: {why}")]
    Invalid {
        /// The ROS type being decoded (`package/msg/Name`).
        message: &'static str,
        /// The field whose value is refused.
        field: &'static str,
        /// What is wrong with the value.
        why: String,
    },
    /// Four or more bytes remain after the last field (more than alignment
    /// padding): the sender's type is not the one expected.
    #[error("{message}: {extra} bytes left after the last field")]
    Trailing {
        /// The ROS type being decoded (`package/msg/Name`).
        message: &'static str,
        /// Bytes left over.
        extra: usize,
    },
    /// The payload is over grip's wire limit (`grip_proto::wire::MAX_PAYLOAD`);
    /// nothing of it was read.
    #[error("{message}: payload of {len} bytes exceeds the {}-byte limit", grip_proto::wire::MAX_PAYLOAD)]
    TooLarge {
        /// The ROS type being decoded (`package/msg/Name`).
        message: &'static str,
        /// Length of the payload in bytes.
        len: usize,
    },
}

/// `builtin_interfaces/Time` as seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamp {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds past `sec`, in [0, 1e9) (the decoder refuses more).
    pub nanosec: u32,
}

impl Stamp {
    /// The time in seconds, `sec + nanosec * 1e-9`.
    pub fn seconds(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
    /// The stamp of `t` seconds: `sec` its floor, the rest rounded to whole
    /// nanoseconds (at most 999 999 999).
    pub fn from_seconds(t: f64) -> Stamp {
        let sec = t.floor();
        Stamp { sec: sec as i32, nanosec: (((t - sec) * 1e9).round() as u32).min(999_999_999) }
    }
}

/// `geometry_msgs/msg/Twist`: a velocity in free space, for `cmd_vel` in the
/// robot's body frame (REP 103: x forward, y left, z up).
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Twist {
    /// Linear velocity (x, y, z) in m/s; grip commands set x only.
    pub linear: [f64; 3],
    /// Angular velocity about (x, y, z) in rad/s; grip commands set z (yaw rate) only.
    pub angular: [f64; 3],
}

/// `geometry_msgs/msg/TwistStamped`: a [`Ros2Twist`] with a header.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2TwistStamped {
    /// Header stamp: when the command was issued.
    pub stamp: Stamp,
    /// Header frame the twist is in (grip writes the robot's `base_frame`, by
    /// default `base_link`).
    pub frame_id: String,
    /// The velocities.
    pub twist: Ros2Twist,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2PoseStamped {
    /// Header stamp: the time of the pose.
    pub stamp: Stamp,
    /// Header frame the pose is in (for goals and plans, the robot's odometry
    /// frame, by default `odom`).
    pub frame_id: String,
    /// Position (x, y, z) in `frame_id`, in m.
    pub position: [f64; 3],
    /// x, y, z, w.
    pub orientation: [f64; 4],
}

impl Ros2PoseStamped {
    /// Heading from the orientation quaternion.
    pub fn yaw(&self) -> f64 {
        yaw_of(self.orientation)
    }
}

/// `nav_msgs/msg/Path`.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Path {
    /// Header stamp of the path.
    pub stamp: Stamp,
    /// Header frame of the path; each pose carries its own header too.
    pub frame_id: String,
    /// The poses in path order.
    pub poses: Vec<Ros2PoseStamped>,
}

/// The quaternion (x, y, z, w) of a rotation by `yaw` about z.
pub fn yaw_quaternion(yaw: f64) -> [f64; 4] {
    [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()]
}

fn yaw_of([x, y, z, w]: [f64; 4]) -> f64 {
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// `nav_msgs/msg/Odometry`: the pose of `child_frame_id` in `frame_id` and its
/// twist in `child_frame_id`, with covariances.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Odometry {
    /// Header stamp: the time of the estimate.
    pub stamp: Stamp,
    /// Header frame of the pose (REP 105: usually `odom`).
    pub frame_id: String,
    /// The body frame the twist is in (usually `base_link`).
    pub child_frame_id: String,
    /// Position (x, y, z) of the body in `frame_id`, in m.
    pub position: [f64; 3],
    /// x, y, z, w.
    pub orientation: [f64; 4],
    /// Row-major 6 x 6 covariance of (x, y, z, roll, pitch, yaw), in m and
    /// rad; carried through, unused by grip's conversion.
    pub pose_covariance: [f64; 36],
    /// In `child_frame_id` (the body frame), as REP 105 says.
    pub linear: [f64; 3],
    /// Angular velocity about (x, y, z) in `child_frame_id`, in rad/s; grip
    /// uses z (the yaw rate).
    pub angular: [f64; 3],
    /// Row-major 6 x 6 covariance of the twist (linear then angular), in m/s
    /// and rad/s; carried through, unused by grip's conversion.
    pub twist_covariance: [f64; 36],
}

impl Ros2Odometry {
    /// Heading from the orientation quaternion.
    pub fn yaw(&self) -> f64 {
        yaw_of(self.orientation)
    }
}

struct Reader<'a> {
    message: &'static str,
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Reader<'a> {
    fn new(message: &'static str, bytes: &'a [u8]) -> Result<Self, CdrError> {
        // The JSON decoder's cap: no CDR message grip reads comes near it.
        if bytes.len() > grip_proto::wire::MAX_PAYLOAD {
            return Err(CdrError::TooLarge { message, len: bytes.len() });
        }
        if bytes.len() < 4 {
            return Err(CdrError::Truncated { message, field: "encapsulation header", len: bytes.len(), need: 4 - bytes.len() });
        }
        let little = match [bytes[0], bytes[1]] {
            [0, 1] => true,
            [0, 0] => false,
            kind => return Err(CdrError::Encapsulation { message, kind }),
        };
        Ok(Reader { message, body: &bytes[4..], pos: 0, little })
    }

    fn take<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        let start = self.pos.next_multiple_of(N.min(8));
        let end = start + N;
        if end > self.body.len() {
            return Err(CdrError::Truncated { message: self.message, field, len: self.body.len() + 4, need: end - self.body.len() });
        }
        self.pos = end;
        let mut out = [0u8; N];
        out.copy_from_slice(&self.body[start..end]);
        if !self.little {
            out.reverse();
        }
        Ok(out)
    }

    fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        self.take::<4>(field).map(u32::from_le_bytes)
    }
    fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        self.take::<4>(field).map(i32::from_le_bytes)
    }
    fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        self.take::<8>(field).map(f64::from_le_bytes)
    }
    fn f64s<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let n = self.u32(field)? as usize;
        let message = self.message;
        if n == 0 {
            return Err(CdrError::Invalid { message, field, why: "string length 0 (must count its NUL)".into() });
        }
        if n > MAX_STRING_LEN + 1 {
            return Err(CdrError::Invalid { message, field, why: format!("string of {} bytes (at most {MAX_STRING_LEN})", n - 1) });
        }
        if self.pos + n > self.body.len() {
            return Err(CdrError::Truncated { message, field, len: self.body.len() + 4, need: self.pos + n - self.body.len() });
        }
        let raw = &self.body[self.pos..self.pos + n];
        self.pos += n;
        if raw[n - 1] != 0 {
            return Err(CdrError::Invalid { message, field, why: "string is not NUL-terminated".into() });
        }
        String::from_utf8(raw[..n - 1].to_vec()).map_err(|_| CdrError::Invalid { message, field, why: "string is not UTF-8".into() })
    }

    fn stamp(&mut self) -> Result<Stamp, CdrError> {
        let sec = self.i32("header.stamp.sec")?;
        let nanosec = self.u32("header.stamp.nanosec")?;
        if nanosec >= 1_000_000_000 {
            return Err(CdrError::Invalid { message: self.message, field: "header.stamp.nanosec", why: format!("{nanosec} >= 1e9") });
        }
        Ok(Stamp { sec, nanosec })
    }

    fn twist(&mut self) -> Result<Ros2Twist, CdrError> {
        Ok(Ros2Twist { linear: self.f64s("twist.linear")?, angular: self.f64s("twist.angular")? })
    }

    fn pose_stamped(&mut self) -> Result<Ros2PoseStamped, CdrError> {
        let stamp = self.stamp()?;
        let frame_id = self.string("header.frame_id")?;
        Ok(Ros2PoseStamped { stamp, frame_id, position: self.f64s("pose.position")?, orientation: self.f64s("pose.orientation")? })
    }

    /// Trailing bytes beyond alignment padding mean the sender's type differs from ours.
    fn finish(self) -> Result<(), CdrError> {
        let extra = self.body.len() - self.pos;
        if extra >= 4 {
            return Err(CdrError::Trailing { message: self.message, extra });
        }
        Ok(())
    }
}

#[derive(Default)]
struct Writer {
    body: Vec<u8>,
}

impl Writer {
    fn put<const N: usize>(&mut self, bytes: [u8; N]) {
        let start = self.body.len().next_multiple_of(N.min(8));
        self.body.resize(start, 0);
        self.body.extend_from_slice(&bytes);
    }
    fn f64s(&mut self, v: &[f64]) {
        v.iter().for_each(|x| self.put(x.to_le_bytes()));
    }
    fn string(&mut self, s: &str) {
        self.put((s.len() as u32 + 1).to_le_bytes());
        self.body.extend_from_slice(s.as_bytes());
        self.body.push(0);
    }
    fn stamp(&mut self, s: Stamp) {
        self.put(s.sec.to_le_bytes());
        self.put(s.nanosec.to_le_bytes());
    }
    fn twist(&mut self, t: &Ros2Twist) {
        self.f64s(&t.linear);
        self.f64s(&t.angular);
    }
    fn pose_stamped(&mut self, p: &Ros2PoseStamped) {
        self.stamp(p.stamp);
        self.string(&p.frame_id);
        self.f64s(&p.position);
        self.f64s(&p.orientation);
    }
    fn finish(self) -> Vec<u8> {
        let mut out = vec![0, 1, 0, 0];
        out.extend_from_slice(&self.body);
        out
    }
}

/// Decodes a `geometry_msgs/msg/Twist` payload (encapsulation header included).
pub fn decode_twist(bytes: &[u8]) -> Result<Ros2Twist, CdrError> {
    let mut r = Reader::new("geometry_msgs/msg/Twist", bytes)?;
    let t = r.twist()?;
    r.finish()?;
    Ok(t)
}

/// Encodes a `geometry_msgs/msg/Twist` payload, CDR little endian, header included.
pub fn encode_twist(t: &Ros2Twist) -> Vec<u8> {
    let mut w = Writer::default();
    w.twist(t);
    w.finish()
}

/// Decodes a `geometry_msgs/msg/TwistStamped` payload.
pub fn decode_twist_stamped(bytes: &[u8]) -> Result<Ros2TwistStamped, CdrError> {
    let mut r = Reader::new("geometry_msgs/msg/TwistStamped", bytes)?;
    let stamp = r.stamp()?;
    let frame_id = r.string("header.frame_id")?;
    let twist = r.twist()?;
    r.finish()?;
    Ok(Ros2TwistStamped { stamp, frame_id, twist })
}

/// Encodes a `geometry_msgs/msg/TwistStamped` payload, CDR little endian.
pub fn encode_twist_stamped(t: &Ros2TwistStamped) -> Vec<u8> {
    let mut w = Writer::default();
    w.stamp(t.stamp);
    w.string(&t.frame_id);
    w.twist(&t.twist);
    w.finish()
}

/// Decodes a `nav_msgs/msg/Odometry` payload.
pub fn decode_odometry(bytes: &[u8]) -> Result<Ros2Odometry, CdrError> {
    let mut r = Reader::new("nav_msgs/msg/Odometry", bytes)?;
    let stamp = r.stamp()?;
    let frame_id = r.string("header.frame_id")?;
    let child_frame_id = r.string("child_frame_id")?;
    let position = r.f64s("pose.pose.position")?;
    let orientation = r.f64s("pose.pose.orientation")?;
    let pose_covariance = r.f64s("pose.covariance")?;
    let linear = r.f64s("twist.twist.linear")?;
    let angular = r.f64s("twist.twist.angular")?;
    let twist_covariance = r.f64s("twist.covariance")?;
    r.finish()?;
    Ok(Ros2Odometry { stamp, frame_id, child_frame_id, position, orientation, pose_covariance, linear, angular, twist_covariance })
}

/// Encodes a `nav_msgs/msg/Odometry` payload, CDR little endian.
pub fn encode_odometry(o: &Ros2Odometry) -> Vec<u8> {
    let mut w = Writer::default();
    w.stamp(o.stamp);
    w.string(&o.frame_id);
    w.string(&o.child_frame_id);
    w.f64s(&o.position);
    w.f64s(&o.orientation);
    w.f64s(&o.pose_covariance);
    w.f64s(&o.linear);
    w.f64s(&o.angular);
    w.f64s(&o.twist_covariance);
    w.finish()
}

/// Decodes a `geometry_msgs/msg/PoseStamped` payload.
pub fn decode_pose_stamped(bytes: &[u8]) -> Result<Ros2PoseStamped, CdrError> {
    let mut r = Reader::new("geometry_msgs/msg/PoseStamped", bytes)?;
    let p = r.pose_stamped()?;
    r.finish()?;
    Ok(p)
}

/// Encodes a `geometry_msgs/msg/PoseStamped` payload, CDR little endian.
pub fn encode_pose_stamped(p: &Ros2PoseStamped) -> Vec<u8> {
    let mut w = Writer::default();
    w.pose_stamped(p);
    w.finish()
}

/// The smallest PoseStamped in a sequence: stamp, an empty frame id, 7 doubles.
const MIN_POSE_STAMPED: usize = 8 + 5 + 56;

/// Decodes a `nav_msgs/msg/Path` payload; a pose count the payload cannot
/// hold is refused before anything is allocated.
pub fn decode_path(bytes: &[u8]) -> Result<Ros2Path, CdrError> {
    let mut r = Reader::new("nav_msgs/msg/Path", bytes)?;
    let stamp = r.stamp()?;
    let frame_id = r.string("header.frame_id")?;
    let n = r.u32("poses")? as usize;
    // Checked before allocating: a forged count cannot reserve more than the payload holds.
    if n > (r.body.len() - r.pos) / MIN_POSE_STAMPED {
        return Err(CdrError::Invalid {
            message: r.message,
            field: "poses",
            why: format!("{n} poses cannot fit in {} bytes", bytes.len()),
        });
    }
    let poses = (0..n).map(|_| r.pose_stamped()).collect::<Result<Vec<_>, _>>()?;
    r.finish()?;
    Ok(Ros2Path { stamp, frame_id, poses })
}

/// Encodes a `nav_msgs/msg/Path` payload, CDR little endian.
pub fn encode_path(p: &Ros2Path) -> Vec<u8> {
    let mut w = Writer::default();
    w.stamp(p.stamp);
    w.string(&p.frame_id);
    w.put((p.poses.len() as u32).to_le_bytes());
    for pose in &p.poses {
        w.pose_stamped(pose);
    }
    w.finish()
}

/// `std_msgs/msg/String`.
pub fn decode_string(bytes: &[u8]) -> Result<String, CdrError> {
    let mut r = Reader::new("std_msgs/msg/String", bytes)?;
    let s = r.string("data")?;
    r.finish()?;
    Ok(s)
}

/// Encodes `s` as a `std_msgs/msg/String` payload, CDR little endian.
pub fn encode_string(s: &str) -> Vec<u8> {
    let mut w = Writer::default();
    w.string(s);
    w.finish()
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn odom() -> Ros2Odometry {
        let yaw: f64 = 0.7;
        Ros2Odometry {
            stamp: Stamp { sec: 12, nanosec: 500_000_000 },
            frame_id: "odom".into(),
            child_frame_id: "base_link".into(),
            position: [1.0, -2.0, 0.0],
            orientation: [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()],
            pose_covariance: [0.0; 36],
            linear: [0.8, 0.01, 0.0],
            angular: [0.0, 0.0, 0.3],
            twist_covariance: [0.0; 36],
        }
    }

    #[test]
    fn twist_has_the_ros2_size_and_round_trips() {
        let t = Ros2Twist { linear: [1.0, 0.0, 0.0], angular: [0.0, 0.0, -0.5] };
        let bytes = encode_twist(&t);
        assert_eq!(bytes.len(), 4 + 6 * 8);
        assert_eq!(&bytes[..4], &[0, 1, 0, 0]);
        assert_eq!(decode_twist(&bytes).unwrap(), t);
    }

    #[test]
    fn odometry_layout_matches_hand_computed_offsets() {
        let o = odom();
        let bytes = encode_odometry(&o);
        // header: 8 stamp + (4 + 5 "odom\0") = 17, pad to 20, child (4 + 10) = 34,
        // pad to 40, then 7 + 36 + 6 + 36 doubles.
        assert_eq!(bytes.len(), 4 + 40 + 85 * 8);
        assert_eq!(&bytes[4 + 12..4 + 17], b"odom\0");
        assert_eq!(f64::from_le_bytes(bytes[44..52].try_into().unwrap()), 1.0);
        let back = decode_odometry(&bytes).unwrap();
        assert_eq!(back, o);
        assert!((back.yaw() - 0.7).abs() < 1e-12);
        assert!((back.stamp.seconds() - 12.5).abs() < 1e-12);
    }

    #[test]
    fn big_endian_is_read_too() {
        let t = Ros2Twist { linear: [1.5, 0.0, 0.0], angular: [0.0, 0.0, 2.0] };
        let mut bytes = vec![0u8, 0, 0, 0];
        for v in t.linear.iter().chain(&t.angular) {
            bytes.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(decode_twist(&bytes).unwrap(), t);
    }

    #[test]
    fn wrong_lengths_and_garbage_name_the_field() {
        let bytes = encode_odometry(&odom());
        let err = decode_odometry(&bytes[..bytes.len() - 8]).unwrap_err();
        assert!(err.to_string().contains("twist.covariance"), "{err}");
        let mut longer = bytes.clone();
        longer.extend_from_slice(&[0; 8]);
        assert!(matches!(decode_odometry(&longer), Err(CdrError::Trailing { .. })));
        assert!(matches!(decode_odometry(&[1, 2, 3, 4, 5]), Err(CdrError::Encapsulation { .. })));
        assert!(matches!(decode_twist(&[0, 1]), Err(CdrError::Truncated { .. })));
        let mut huge = bytes.clone();
        huge.resize(grip_proto::wire::MAX_PAYLOAD + 1, 0);
        assert!(matches!(decode_odometry(&huge), Err(CdrError::TooLarge { .. })), "checked before any field");
        // A TwistStamped sent where a Twist is expected is refused, not misread.
        let stamped = Ros2TwistStamped {
            stamp: Stamp { sec: 1, nanosec: 0 },
            frame_id: "base".into(),
            twist: decode_twist(&encode_twist(&Ros2Twist { linear: [1.0; 3], angular: [0.0; 3] })).unwrap(),
        };
        assert!(decode_twist(&encode_twist_stamped(&stamped)).is_err());
        assert_eq!(decode_twist_stamped(&encode_twist_stamped(&stamped)).unwrap(), stamped);
        // A string length running past the end.
        let mut bad = bytes.clone();
        bad[4 + 8..4 + 12].copy_from_slice(&1000u32.to_le_bytes());
        let err = decode_odometry(&bad).unwrap_err();
        assert!(err.to_string().contains("header.frame_id"), "{err}");
        // A frame id of 100 kB is refused by name.
        let mut long = odom();
        long.frame_id = "x".repeat(100_000);
        let err = decode_odometry(&encode_odometry(&long)).unwrap_err();
        assert!(err.to_string().contains("header.frame_id") && err.to_string().contains("at most"), "{err}");
    }

    #[test]
    fn poses_paths_and_strings_round_trip() {
        let pose = Ros2PoseStamped {
            stamp: Stamp { sec: 3, nanosec: 1 },
            frame_id: "odom".into(),
            position: [1.0, 2.0, 0.0],
            orientation: yaw_quaternion(0.5),
        };
        let bytes = encode_pose_stamped(&pose);
        // stamp 8, frame (4 + 5) = 17, pad to 24, 7 doubles.
        assert_eq!(bytes.len(), 4 + 24 + 56);
        assert_eq!(decode_pose_stamped(&bytes).unwrap(), pose);
        assert!((pose.yaw() - 0.5).abs() < 1e-12);
        let path = Ros2Path { stamp: pose.stamp, frame_id: "odom".into(), poses: vec![pose.clone(), pose.clone(), pose] };
        assert_eq!(decode_path(&encode_path(&path)).unwrap(), path);
        let empty = Ros2Path { poses: vec![], ..path.clone() };
        assert_eq!(decode_path(&encode_path(&empty)).unwrap(), empty);
        let mut forged = encode_path(&path);
        forged[4 + 20..4 + 24].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_path(&forged).unwrap_err().to_string().contains("cannot fit"));
        assert_eq!(decode_string(&encode_string("wet_turf")).unwrap(), "wet_turf");
        assert!(decode_string(&encode_string(&"y".repeat(5000))).is_err());
    }
}
