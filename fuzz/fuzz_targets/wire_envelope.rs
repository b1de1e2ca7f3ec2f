#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| fuzzing::wire_envelope(data));
