#![no_main]
//! See `latentact::fuzzing::mano_asset`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| latentact::fuzzing::mano_asset(data));
