#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| hiball_fuzz::recording(data));
