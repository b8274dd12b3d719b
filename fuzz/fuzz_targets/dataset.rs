#![no_main]
//! See `latentact::fuzzing::dataset`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| latentact::fuzzing::dataset(data));
