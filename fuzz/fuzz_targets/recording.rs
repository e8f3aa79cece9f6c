#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| drow_fuzz::recording(data));
