#![no_main]
//! See `latentact::fuzzing::checkpoint`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| latentact::fuzzing::checkpoint(data));
