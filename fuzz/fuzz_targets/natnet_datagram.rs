#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzzing::natnet_datagram(data));
