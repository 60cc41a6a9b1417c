#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ncds_fuzz::can_bus(data));
