#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| ncds_fuzz::blob_fields(data));
