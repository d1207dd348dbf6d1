//! The test suite's short fuzz run: valid messages, mutated by a seeded
//! generator (byte flips, cuts, splices, digits swapped, nesting), through
//! every network decoder (`grip_proto::fuzzing`, `grip_ros2::fuzzing`). The long, coverage-guided
//! runs are `proto/fuzz` (cargo-fuzz; docs/reliability.md has the command
//! and the figures); crashes they find become seeds here.

use grip_proto::fuzzing;
use grip_ros2::attachment::Attachment;
use grip_ros2::cdr::{self, Ros2Odometry, Ros2Path, Ros2PoseStamped, Ros2Twist, Ros2TwistStamped, Stamp};
use grip_ros2::convention::{Convention, Distro};

/// grip's decoders and the ROS 2 ones.
fn everything(bytes: &[u8]) {
    fuzzing::everything(bytes);
    grip_ros2::fuzzing::cdr_messages(bytes);
}

/// xorshift64*: deterministic, so a failure names its iteration.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn seeds() -> Vec<Vec<u8>> {
    let json = [
        r#"{"schema_version":1,"robot":"robot-a","seq":7,"stamp":12.5,"pose":{"x":1.0,"y":-2.0,"yaw":0.3},"twist":{"vx":0.5,"vy":0.0,"wz":0.1},"terrain":"ice"}"#,
        r#"{"schema_version":1,"robot":"robot-a","stamp":12.5,"linear":0.8,"angular":-0.2}"#,
        r#"{"schema_version":1,"robot":"robot-a","seq":3,"stamp":1.0,"dt":0.1,"state":[0,0,0,1,0,0.1],"control":[1,0.1],"next":[0.1,0,0.01,1,0,0.1],"terrain":null}"#,
        r#"{"schema_version":1,"robot":"robot-a","waypoints":[[1.0,2.0],[3.0,4.0]],"tolerance":0.5}"#,
        r#"{"schema_version":1,"model_id":"0123456789abcdef0123456789abcdef","terrain":"ice","robot":"robot-a","alpha":[1.0,2.0],"covariance":[1.0,0.0,0.0,1.0],"samples":40,"stamp":0.0}"#,
        r#"{"schema_version":1,"model_id":"0123456789abcdef0123456789abcdef","robot":"robot-a","k":2,"phi":[1.0,0.0,0.0,1.0],"y":[0.5,0.5]}"#,
    ];
    let mut out: Vec<Vec<u8>> = json.iter().map(|s| s.as_bytes().to_vec()).collect();
    let odom = Ros2Odometry {
        stamp: Stamp { sec: 12, nanosec: 500_000_000 },
        frame_id: "odom".into(),
        child_frame_id: "base_link".into(),
        position: [1.0, 2.0, 0.0],
        orientation: [0.0, 0.0, 0.1, 0.99],
        pose_covariance: [0.0; 36],
        linear: [0.5, 0.0, 0.0],
        angular: [0.0, 0.0, 0.2],
        twist_covariance: [0.0; 36],
    };
    let twist = Ros2Twist { linear: [0.8, 0.0, 0.0], angular: [0.0, 0.0, -0.2] };
    out.push(cdr::encode_odometry(&odom));
    out.push(cdr::encode_twist(&twist));
    out.push(cdr::encode_twist_stamped(&Ros2TwistStamped { stamp: odom.stamp, frame_id: "base".into(), twist }));
    // Found by cargo-fuzz (cdr_messages): a big-endian Twist of NaNs, which
    // the round-trip check compared with == (NaN != NaN).
    out.push(vec![
        0, 0, 0, 125, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 50, 0, 0, 0, 0,
        0, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 255, 125, 125, 125, 0,
    ]);
    out.push(b"grip/f/registry/contribute/robot-a".to_vec());
    out.push(b"grip/f/robot-a/odom".to_vec());
    let pose = Ros2PoseStamped { stamp: odom.stamp, frame_id: "odom".into(), position: [1.0, 2.0, 0.0], orientation: [0.0, 0.0, 0.0, 1.0] };
    out.push(cdr::encode_pose_stamped(&pose));
    out.push(cdr::encode_path(&Ros2Path { stamp: odom.stamp, frame_id: "odom".into(), poses: vec![pose.clone(), pose] }));
    out.push(cdr::encode_string("wet_turf"));
    out.push(Attachment { sequence_number: 3, source_timestamp_ns: 1, gid: [7; 16] }.encode().to_vec());
    let rmw = Convention::RmwZenoh { domain: 0, distro: Distro::Jazzy };
    out.push(rmw.topic_key("/b/cmd_vel", &grip_ros2::types::TWIST_STAMPED).into_bytes());
    out
}

fn mutate(rng: &mut Rng, seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut v = seeds[rng.below(seeds.len())].clone();
    for _ in 0..1 + rng.below(4) {
        let at = rng.below(v.len() + 1);
        match rng.below(7) {
            0 if !v.is_empty() => {
                let i = rng.below(v.len());
                v[i] ^= 1 << rng.below(8);
            }
            1 => {
                let end = (at + rng.below(16)).min(v.len());
                v.drain(at..end);
            }
            2 => {
                let junk: Vec<u8> = (0..rng.below(8)).map(|_| rng.next() as u8).collect();
                v.splice(at..at, junk);
            }
            3 => {
                // Splice in a slice of another seed (fields of one message in another).
                let other = &seeds[rng.below(seeds.len())];
                let from = rng.below(other.len());
                let to = (from + rng.below(32)).min(other.len());
                v.splice(at..at, other[from..to].iter().copied());
            }
            4 => {
                let digits: &[&[u8]] = &[b"1e308", b"-0", b"1e-320", b"18446744073709551616", b"NaN", b"4294967295", b"-1"];
                let d = digits[rng.below(digits.len())];
                v.splice(at..at, d.iter().copied());
            }
            5 => v.truncate(at),
            _ => {
                let depth = rng.below(2000);
                let mut nested = vec![b'['; depth];
                nested.extend(std::iter::repeat_n(b']', depth));
                v.splice(at..at, nested);
            }
        }
    }
    v
}

#[test]
fn mutated_messages_never_panic_a_decoder() {
    let seeds = seeds();
    // The seeds are valid messages, so mutations start from accepted input.
    use grip_proto::{decode, msg::*};
    assert!(decode::<Odometry>(&seeds[0]).is_ok() && decode::<Twist>(&seeds[1]).is_ok() && decode::<Transition>(&seeds[2]).is_ok());
    assert!(decode::<Goal>(&seeds[3]).is_ok() && decode::<Contribution>(&seeds[4]).is_ok() && decode::<MatchRequest>(&seeds[5]).is_ok());
    assert!(
        cdr::decode_odometry(&seeds[6]).is_ok() && cdr::decode_twist(&seeds[7]).is_ok() && cdr::decode_twist_stamped(&seeds[8]).is_ok()
    );
    for s in &seeds {
        everything(s);
    }
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    for i in 0..300_000 {
        let input = mutate(&mut rng, &seeds);
        let result = std::panic::catch_unwind(|| everything(&input));
        assert!(result.is_ok(), "iteration {i} panicked on {:?}", String::from_utf8_lossy(&input));
    }
}
