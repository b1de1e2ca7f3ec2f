#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzzing::bebop_datagram(data));
