//! Fuzz target `kitti_bin`: see `dfc_fuzz::readers::run` for the reader it calls.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = dfc_fuzz::readers::run("kitti_bin", data, dfc_fuzz::scratch());
});
