#![no_main]
//! See `latentact::fuzzing::kernel_attrs`.

libfuzzer_sys::fuzz_target!(|data: &[u8]| latentact::fuzzing::kernel_attrs(data));
