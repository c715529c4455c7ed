//! Fuzz target `gt_log`: see `dfc_fuzz::readers::run` for the reader it calls.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = dfc_fuzz::readers::run("gt_log", data, dfc_fuzz::scratch());
});
