//! Fuzz target `correspondences`: see `dfc_fuzz::readers::run` for the reader it calls.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = dfc_fuzz::readers::run("correspondences", data, dfc_fuzz::scratch());
});
