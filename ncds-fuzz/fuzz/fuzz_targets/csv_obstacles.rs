#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ncds_fuzz::csv_obstacles(data));
