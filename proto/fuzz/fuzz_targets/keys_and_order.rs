#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| grip_proto::fuzzing::keys_and_order(data));
