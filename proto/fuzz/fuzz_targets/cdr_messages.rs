#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| grip_ros2::fuzzing::cdr_messages(data));
