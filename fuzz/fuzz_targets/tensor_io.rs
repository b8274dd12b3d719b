#![no_main]
//! See `latentact::fuzzing::tensor_io`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| latentact::fuzzing::tensor_io(data));
